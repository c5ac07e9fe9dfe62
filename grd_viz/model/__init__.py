"""The reference forms of GRD's parts: the causal masks (phi_cau), the networks (phi_rew, phi_dyn,
SAC's actor and critics) and every loss, through autograd. grd_viz.fast computes the same
gradients faster; grd_viz.learn trains with both."""
