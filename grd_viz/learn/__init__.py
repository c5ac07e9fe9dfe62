"""Learning: GRD's generative model and the policy it trains, and Algorithm 1 that joins them.

- ``causal``          phi_cau: mask logits, straight-through samples, greedy masks, c^{s->pi}.
- ``networks``        phi_rew, phi_dyn (MDN), SAC's actor and twin critics.
- ``losses``          every loss as a small pure function returning (loss, metrics).
- ``redistribution``  the reward-redistribution methods (GRD, RRD, IRCR, SAC on delayed or dense reward).
- ``sac``             SAC on the redistributed reward and the compact state.
- ``agent``           a redistributor and SAC, and the one update that joins them.
- ``buffer``          the trajectory replay buffer.
- ``evaluation``      deterministic episodes and how well r~ tracks r (shared with the viewers).
- ``trainer``         Algorithm 1, top to bottom: ``train(cfg)``.
- ``cores``           runs on one machine share its cores.
"""
