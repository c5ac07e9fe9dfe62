"""The reference forms of GRD's parts, through autograd. :mod:`grd_viz.fast` computes the same
gradients faster; :mod:`grd_viz.learn` trains with both.

- ``causal``    phi_cau: mask logits, straight-through samples, greedy masks (and which edges they
                keep), c^{s->pi}, F1 against a known graph.
- ``networks``  phi_rew, phi_dyn (MDN), SAC's actor and twin critics.
- ``losses``    every loss as a small pure function returning (loss, metrics).
"""
