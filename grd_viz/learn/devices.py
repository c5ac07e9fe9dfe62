"""Where a run's tensors live (``--device``), and what a checkpoint keeps of the device.

The networks are built on the CPU, so one seed gives the same first weights on any device, and then
moved; the replay buffer stays in host memory and each sampled batch moves to the device; a
checkpoint holds every tensor on the CPU, so a run written on a GPU loads on a machine without one
and resumes on either. The replay, the dashboard and every loader read on the CPU.
"""

from __future__ import annotations

import os
from typing import Any

import torch

from grd_viz.errors import GrdVizError

CPU = torch.device("cpu")


def resolve(name: str) -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (a GPU when torch sees one) as a torch device; ``cuda`` where
    torch sees none is refused in one line."""
    if name == "cpu":
        return CPU
    if torch.cuda.is_available():
        # cuBLAS is deterministic only with a fixed workspace (torch.use_deterministic_algorithms)
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        return torch.device("cuda", torch.cuda.current_device())
    if name == "cuda":
        raise GrdVizError("--device cuda: torch sees no GPU on this machine (torch.cuda.is_available() is "
                          "False): pass --device cpu, or auto to take a GPU where there is one")
    return CPU


def to_cpu(tree: Any) -> Any:
    """A state dict, optimizer state or any nest of dicts, lists and tuples, its tensors on the CPU."""
    if torch.is_tensor(tree):
        return tree.detach().cpu() if tree.device.type != "cpu" else tree
    if isinstance(tree, dict):
        return {k: to_cpu(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(to_cpu(v) for v in tree)
    return tree


def rng_state(device: torch.device) -> dict[str, torch.Tensor]:
    """The device's own generator state, beside the CPU's (none for the CPU)."""
    return {"cuda": torch.cuda.get_rng_state(device)} if device.type == "cuda" else {}


def restore_rng(rng: dict[str, Any], device: torch.device) -> None:
    """The device generator as a checkpoint of the same device kind left it; a run that moves
    from the CPU to a GPU starts the GPU's generator from the run's seed (``torch.manual_seed``)."""
    if device.type == "cuda" and torch.is_tensor(rng.get("cuda")):
        torch.cuda.set_rng_state(rng["cuda"], device)
