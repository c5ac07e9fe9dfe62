"""Adam optimizers made at their first use.

Building a ``torch.optim.Adam`` imports torch's compiler stack, about a second per command. A
checkpoint that is only looked at (``grd-viz info``, a graph, a replay) never steps an optimizer,
and its stored optimizer states are checked against the parameter groups alone, which are known
without building one."""

from __future__ import annotations

import torch


class LazyAdam:
    def __init__(self, groups: list[dict], lr: float):
        self.groups, self.lr = groups, lr
        self._opt: torch.optim.Adam | None = None

    def get(self) -> torch.optim.Adam:
        if self._opt is None:
            self._opt = torch.optim.Adam(self.groups, lr=self.lr, fused=True)
        return self._opt

    def param_groups(self) -> list[list[torch.Tensor]]:
        """Each group's parameters, in the order a state dict numbers them."""
        return [list(g["params"]) for g in self.groups]
