"""grd-viz: train, inspect and replay GRD (Generative Return Decomposition) models.

The data's path, as the packages lie (a newcomer's map):

Each layer imports only the ones above it in this list (tests/test_layers.py holds it):

- ``grd_viz.errors``, ``grd_viz.config``, ``grd_viz.envs``, ``grd_viz.process``  the base: errors,
  the one typed training config, env construction and labels, child processes.
- ``grd_viz.model``   the reference forms of GRD's parts: the causal masks, networks, losses.
- ``grd_viz.fast``    their faster gradients: hand-written, through ``torch.compile``, fused Adam.
- ``grd_viz.store``   files: the checkpoint format, run folders, metrics files, atomic writes.
- ``grd_viz.learn``   learning: redistribution methods, SAC, the buffer, the agent, a run's state
  (``runstate``: a checkpoint saved and loaded), the evidence of the reward edges, Algorithm 1.
- ``grd_viz.view``    viewing: graphs, figures, curves, rollouts, reports, videos, Rerun, TensorBoard.
- ``grd_viz.sweep``   sweeps on Ray.
- ``grd_viz.cli``     the ``grd-viz`` command; the Streamlit app is the repository's ``app/``.

``grd_viz.load_checkpoint(path)`` is :func:`grd_viz.learn.runstate.load_checkpoint`.
"""

import os as _os

# Numbers that do not depend on the thread count: MKL's strict conditional numerical
# reproducibility makes its GEMMs bit-identical at any number of threads (AUTO keeps this CPU's
# fastest kernels). It is read when MKL starts, so it is set before anything here imports torch;
# the compiled updates' reductions are kept off parallel splits for the same reason
# (grd_viz.fast.compiling). A run then resumes exactly whatever share of the cores it gets.
_os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

__version__ = "0.1.0"


def __getattr__(name: str):
    if name == "load_checkpoint":  # imported on use: `import grd_viz` stays free of torch
        from grd_viz.learn.runstate import load_checkpoint

        return load_checkpoint
    raise AttributeError(f"module 'grd_viz' has no attribute {name!r}")
