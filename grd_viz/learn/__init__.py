"""Learning: the methods, the policy they train, a run's state and Algorithm 1 that joins them.

- ``redistribution``  the reward-redistribution methods (GRD, RRD, IRCR, SAC on delayed or dense reward).
- ``sac``             SAC on the redistributed reward and the compact state.
- ``agent``           a redistributor and SAC, and the one update that joins them.
- ``adam``            optimizers built at their first step.
- ``buffer``          the trajectory replay buffer.
- ``evaluation``      deterministic episodes and how well r~ tracks r (shared with the viewers).
- ``evidence``        the test of every reward edge on the buffer's episodes, and each edge's state.
- ``dml``             its statistics: the score test, its interval, Holm's correction, the distributions.
- ``design``          its data: the episodes as arrays, the step design, the placebos.
- ``groups``          its groups: inputs clustered by how alike their episodes are, tested from the top.
- ``edges``           the reward edges as rows, one owner for "kept" and for their evidence.
- ``runstate``        a run's state and its checkpoint, saved and loaded side by side.
- ``trainer``         Algorithm 1, top to bottom: ``train(cfg)``.
- ``cores``           runs on one machine share its cores.

GRD's parts in their reference forms (the masks, the networks, the losses) are :mod:`grd_viz.model`.
"""
