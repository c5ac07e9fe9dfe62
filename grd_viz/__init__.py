"""grd-viz: train, inspect and replay GRD (Generative Return Decomposition) models.

The data's path, as the packages lie (a newcomer's map):

- ``grd_viz.config``  the one typed training config (:class:`~grd_viz.config.TrainConfig`).
- ``grd_viz.envs``    env construction, the episodic-return wrapper, labels, the synthetic env.
- ``grd_viz.learn``   learning: the causal model, losses, redistribution methods, SAC, buffer, Algorithm 1.
- ``grd_viz.fast``    the optional speed layer: hand-written gradients, ``torch.compile``, fused Adam.
- ``grd_viz.store``   checkpoints, run folders, metrics files, folders of runs, the shipped models.
- ``grd_viz.view``    viewing: graphs, figures, rollouts, Rerun replay and live plots.
- ``grd_viz.cli``     the ``grd-viz`` command; the Streamlit app is the repository's ``app/``.
"""

import os as _os

# Numbers that do not depend on the thread count: MKL's strict conditional numerical
# reproducibility makes its GEMMs bit-identical at any number of threads (AUTO keeps this CPU's
# fastest kernels). It is read when MKL starts, so it is set before anything here imports torch;
# the compiled updates' reductions are kept off parallel splits for the same reason
# (grd_viz.fast.compiling). A run then resumes exactly whatever share of the cores it gets.
_os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

__version__ = "0.1.0"
