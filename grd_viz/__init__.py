"""grd-viz: train, inspect and replay GRD (Generative Return Decomposition) models.

Layers (a newcomer's map):
- ``grd_viz.config``        the one typed training config (:class:`TrainConfig`).
- ``grd_viz.envs``          env construction, the episodic-return wrapper, labels, the synthetic env.
- ``grd_viz.causal``        phi_cau: mask logits, Gumbel straight-through, greedy masks, c^{s->pi}.
- ``grd_viz.networks``      phi_rew, phi_dyn (MDN), SAC actor and critics.
- ``grd_viz.losses``        every loss as a small pure function returning (loss, metrics).
- ``grd_viz.redistribution`` the pluggable reward-redistribution step (GRD; baselines slot in here).
- ``grd_viz.sac``           the SAC learner on redistributed reward and compact state.
- ``grd_viz.sac_grads``     SAC's update with hand-written gradients (what ``SAC.update`` runs).
- ``grd_viz.grd_grads``     GRD's model step with hand-written gradients (what a compiled ``GRD.update`` runs).
- ``grd_viz.compiling``     torch.compile for those two, with a one-line fallback to eager.
- ``grd_viz.optim``         one fused Adam step for several torch Adam optimizers.
- ``grd_viz.buffer``        the trajectory replay buffer.
- ``grd_viz.trainer``       Algorithm 1, top to bottom.
- ``grd_viz.checkpoint``    the checkpoint format: atomic save, safe load, validation.
- ``grd_viz.cli``           the ``grd-viz`` command.
"""

__version__ = "0.1.0"
