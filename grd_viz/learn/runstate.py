"""A run's state and the checkpoint that holds it, saved and loaded side by side.

:func:`capture` turns a run into a checkpoint payload; :func:`load_checkpoint` turns a file back
into a typed :class:`Checkpoint` (and :meth:`Checkpoint.agent` into an agent); :meth:`Checkpoint.restore`
puts a run's state back for ``--resume``. The trainer, the CLI and the views read its typed fields.
:mod:`grd_viz.store.checkpoint` owns the file (format, digest, safe reading, plain-data checks).

What a checkpoint stores (format 2), key by key:

==================  ==========================================================================
``format``          "grd-viz-checkpoint"
``format_version``  2 (1 is read too)
``digest``          sha256 of everything else, checked before the file is read further
``versions``        grd_viz, torch, gymnasium, mujoco, numpy and python versions that wrote it
``created``         ISO time of writing
``config``          :class:`~grd_viz.config.TrainConfig` as a dict (everything to rebuild the run)
``method``          the redistribution method ("grd", "rrd", ...), the config's
``env``             :class:`~grd_viz.envs.make.EnvSpec`: id, kwargs, episode limit, dims, action bounds,
                    labels, true masks (synthetic envs, MuJoCo v5 tasks)
``counters``        step, episodes, updates, update_credit (the fraction of an update owed)
``models``          state dicts: ``redistributor`` (phi_cau, phi_rew, phi_dyn; a baseline's model), ``sac``
``optimizers``      Adam state dicts by name (``model``, ``actor``, ``critic``, ``alpha``)
``masks``           per mask (s2r, a2r, s2s, a2s): ``logits``, ``probs`` (P(edge)), ``greedy``; and
                    ``compact`` (c^{s->pi} as SAC is fed it); None for a method without masks
``history``         per evaluation: step, eval return (mean, std), corr and MSE of r~ against r,
                    P(edge) of every mask (s2s and a2s as float16), the greedy masks and c^{s->pi}
``eval``            last and best eval return (None before the first evaluation)
``rng``             torch's and numpy's generator states
==================  ==========================================================================
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grd_viz.config import TrainConfig
from grd_viz.envs.make import EnvSpec
from grd_viz.learn import devices
from grd_viz.learn.edges import RewardEdge, parents, reward_edges
from grd_viz.model.causal import greedy_of_probs, kept
from grd_viz.store import checkpoint as fmt
from grd_viz.store.contents import Invalid, check_optimizer_state, check_state_dict


@dataclass
class Counters:
    step: int = 0
    episodes: int = 0      # episodes begun (the next one's seed offset)
    updates: int = 0
    update_credit: float = 0.0  # updates owed (updates_per_step < 1 carries a fraction)

    def to_payload(self) -> dict[str, Any]:
        return {"step": self.step, "episodes": self.episodes, "updates": self.updates,
                "update_credit": self.update_credit}


#: P(edge) of the dynamics masks is stored as float16 (it would dwarf the rest of the history)
_HALF = ("s2s", "a2s")


@dataclass
class History:
    """One entry per evaluation, as tensors of a leading evaluation axis (what the views draw).
    Beside P(edge) it keeps the greedy masks of that moment and the policy mask SAC was fed then,
    so the graph "as it was" is exact (float16 P(edge) rounds many dynamics edges to 0.5).
    ``greedy`` and ``compact`` are empty for a checkpoint written before they were recorded."""

    step: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.int64))
    eval_return: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.float64))
    eval_return_std: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.float64))
    reward_corr: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.float64))
    reward_mse: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.float64))
    probs: dict[str, torch.Tensor] = field(default_factory=dict)
    greedy: dict[str, torch.Tensor] = field(default_factory=dict)
    compact: torch.Tensor | None = None
    # the evidence of each reward edge (state dims, then actions) at each evaluation
    # (grd_viz.learn.evidence); a row of an evaluation without it: state -1, the numbers NaN
    evidence: dict[str, torch.Tensor] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.step)

    def add_evidence(self, ev, n_edges: int) -> None:
        """The evidence of the evaluation just appended (``ev`` None: none was taken)."""
        from grd_viz.learn.evidence import NO_EVIDENCE, STATES

        nan = float("nan")
        row = {"state": [NO_EVIDENCE] * n_edges if ev is None else [STATES.index(e.state) for e in ev.edges],
               "effect": [nan] * n_edges if ev is None else [e.effect for e in ev.edges],
               "low": [nan] * n_edges if ev is None else [e.low for e in ev.edges],
               "high": [nan] * n_edges if ev is None else [e.high for e in ev.edges],
               "p": [nan] * n_edges if ev is None else [e.p for e in ev.edges],
               "floor": nan if ev is None else ev.floor, "placebo": nan if ev is None else ev.placebo_rate(),
               "episodes": 0 if ev is None else ev.episodes, "test": 0 if ev is None else 1}
        missing = len(self) - 1 - (len(self.evidence["floor"]) if self.evidence else 0)
        for k, v in row.items():
            dtype = torch.int8 if k in ("state", "test") else torch.int64 if k == "episodes" else torch.float32
            t = torch.tensor([v], dtype=dtype)
            old = self.evidence.get(k)
            if old is None:  # evaluations before the first entry: none taken
                blank = NO_EVIDENCE if k == "state" else 0 if k in ("episodes", "test") else nan
                fill = torch.full((missing, *t.shape[1:]), blank, dtype=dtype)
                old = fill
            self.evidence[k] = torch.cat([old, t])

    def evidence_at(self, i: int, obs_labels: list[str], act_labels: list[str]):
        """The evidence of every reward edge at evaluation ``i`` (None where none was taken)."""
        from grd_viz.learn.evidence import STATES, EdgeEvidence

        h = self.evidence
        if not h or int(h["state"][i][0]) < 0:
            return None
        labels = [("state", j, label) for j, label in enumerate(obs_labels)] + \
                 [("action", j, label) for j, label in enumerate(act_labels)]
        return [EdgeEvidence(kind, j, label, STATES[int(h["state"][i][n])], float(h["effect"][i][n]),
                             float(h["low"][i][n]), float(h["high"][i][n]), float(h["p"][i][n]))
                for n, (kind, j, label) in enumerate(labels)]

    def append(self, step: int, ev: dict[str, float], masks: dict[str, Any] | None = None) -> None:
        """One evaluation; ``masks`` is ``Redistributor.masks()`` with ``compact`` set (None: no masks)."""
        def cat(t: torch.Tensor, x) -> torch.Tensor:
            return torch.cat([t, torch.as_tensor([x], dtype=t.dtype)])

        self.step = cat(self.step, int(step))
        for name in ("eval_return", "eval_return_std", "reward_corr", "reward_mse"):
            setattr(self, name, cat(getattr(self, name), float(ev[name])))
        if masks is None:
            return

        def stack(old: torch.Tensor | None, row: torch.Tensor, dtype) -> torch.Tensor:
            row = row.detach().to(dtype)[None]
            return row if old is None or not len(old) else torch.cat([old, row])

        for k, v in masks["probs"].items():
            self.probs[k] = stack(self.probs.get(k), v, torch.float16 if k in _HALF else torch.float32)
        for k, v in masks["greedy"].items():
            self.greedy[k] = stack(self.greedy.get(k), v, torch.uint8)
        self.compact = stack(self.compact, masks["compact"], torch.uint8)

    def to_payload(self) -> dict[str, Any]:
        return {"step": self.step, "eval_return": self.eval_return, "eval_return_std": self.eval_return_std,
                "reward_corr": self.reward_corr, "reward_mse": self.reward_mse, "probs": dict(self.probs),
                "greedy": dict(self.greedy),
                "compact": self.compact if self.compact is not None else torch.zeros(0, dtype=torch.uint8),
                "evidence": dict(self.evidence)}

    @classmethod
    def from_payload(cls, d: dict[str, Any]) -> History:
        compact = d["compact"]
        return cls(step=d["step"].to(torch.int64), eval_return=d["eval_return"].double(),
                   eval_return_std=d["eval_return_std"].double(), reward_corr=d["reward_corr"].double(),
                   reward_mse=d["reward_mse"].double(), probs=dict(d["probs"]), greedy=dict(d["greedy"]),
                   compact=compact if len(compact) else None, evidence=dict(d["evidence"]))


def policy_mask_used(agent, obs_dim: int) -> torch.Tensor:
    """c^{s->pi} as SAC is fed it: all ones when the policy sees the whole state."""
    return agent.policy_mask.clone() if agent.policy_mask is not None else torch.ones(obs_dim)


def masks_of(agent, obs_dim: int) -> dict[str, Any] | None:
    """The agent's masks as a checkpoint and a history entry store them (with c^{s->pi})."""
    masks = agent.redistributor.masks()
    if masks is not None:
        masks["compact"] = policy_mask_used(agent, obs_dim)
    return devices.to_cpu(masks)


def capture(cfg: TrainConfig, spec: EnvSpec, agent, counters: Counters, history: History, best_return: float | None,
            rng: np.random.Generator, evidence=None) -> dict[str, Any]:
    """A run as a checkpoint payload (plain data; :func:`grd_viz.store.checkpoint.save_atomic`
    seals and writes it, :func:`load_checkpoint` reads it back)."""
    evaluated = len(history) > 0
    return {
        "format": fmt.FORMAT, "format_version": fmt.FORMAT_VERSION, "versions": fmt.library_versions(),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "config": cfg.to_dict(), "method": cfg.method, "env": spec.to_dict(), "counters": counters.to_payload(),
        "models": agent.model_state(), "optimizers": agent.optimizer_state(), "masks": masks_of(agent, spec.obs_dim),
        "history": history.to_payload(),
        "eval": {"last_return": float(history.eval_return[-1]) if evaluated else None,
                 "best_return": best_return if evaluated and best_return is not None and math.isfinite(best_return)
                 else None},
        "rng": {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state, **devices.rng_state(agent.device)},
        "evidence": None if evidence is None else evidence.to_payload(),
    }


@dataclass
class Checkpoint:
    """A loaded, validated checkpoint, section by section as typed fields."""

    path: Path
    format_version: int
    config: TrainConfig
    env: EnvSpec
    counters: Counters
    history: History
    last_return: float | None
    best_return: float | None
    masks: dict[str, Any] | None
    models: dict[str, dict]
    optimizers: dict[str, dict]
    rng: dict[str, Any]
    versions: dict[str, str]
    created: str | None
    evidence: Any = None  # grd_viz.learn.evidence.Evidence of the last taking, or None
    _agent: Any = field(default=None, repr=False, compare=False)  # built on load: the weights' strict check

    @property
    def step(self) -> int:
        return self.counters.step

    @property
    def method(self) -> str:
        return self.config.method

    @property
    def obs_labels(self) -> list[str]:
        return self.env.obs_labels

    @property
    def act_labels(self) -> list[str]:
        return self.env.act_labels

    def reward_edges(self, history_index: int | None = None, evidence=None) -> list[RewardEdge]:
        """Every reward edge as one row (:mod:`grd_viz.learn.edges`): P(edge), kept, and its
        evidence, as the checkpoint left them (or with ``evidence`` just taken) or, with
        ``history_index``, as they were at that evaluation. Empty for a method without masks."""
        if self.masks is None:
            return []
        if history_index is None:
            probs, greedy = self.masks["probs"], self.masks["greedy"]
            ev = evidence if evidence is not None else self.evidence
        else:
            h = self.history
            probs = {k: h.probs[k][history_index].float() for k in ("s2r", "a2r")}
            greedy = ({k: h.greedy[k][history_index] for k in ("s2r", "a2r")} if "s2r" in h.greedy
                      else {k: greedy_of_probs(v) for k, v in probs.items()})
            ev = h.evidence_at(history_index, self.obs_labels, self.act_labels)
        return reward_edges(self.obs_labels, self.act_labels, probs, greedy, ev)

    def reward_parent_indices(self) -> tuple[list[int], list[int]]:
        """The state and action dims the greedy masks keep as parents of r_t."""
        rows = self.reward_edges()
        return [e.index for e in parents(rows, "state")], [e.index for e in parents(rows, "action")]

    def reward_parents(self) -> tuple[list[str], list[str]]:
        """Their labels."""
        rows = self.reward_edges()
        return [e.label for e in parents(rows, "state")], [e.label for e in parents(rows, "action")]

    def policy_state(self) -> list[str] | None:
        """The labels of c^{s->pi}, the state dims SAC is fed (None: no masks)."""
        c = None if self.masks is None else self.masks["compact"]
        return None if c is None else [label for label, m in zip(self.obs_labels, kept(c)) if m]

    def agent(self, with_optimizers: bool = False):
        """The agent, rebuilt from the stored config alone and loaded with the stored weights: the
        one :func:`load_checkpoint` built, or with ``with_optimizers`` a new one that has them too."""
        from grd_viz.learn.agent import Agent

        if self._agent is not None and not with_optimizers:
            return self._agent
        agent = Agent(self.config, self.env)
        agent.load_state(self.models, self.optimizers if with_optimizers else None)
        if self.config.reward_edges == "evidence" and self.evidence is not None:
            agent.use_evidence(self.evidence)
        if not with_optimizers:
            self._agent = agent
        return agent

    def restore(self, agent, rng: np.random.Generator) -> tuple[Counters, History, float]:
        """Put a run back as this checkpoint left it (``--resume``): the agent's weights and
        optimizers, torch's and numpy's generators; returns its counters, history and best return."""
        agent.load_state(self.models, self.optimizers)
        torch.set_rng_state(self.rng["torch"])
        devices.restore_rng(self.rng, agent.device)
        rng.bit_generator.state = self.rng["numpy"]
        best = self.best_return if self.best_return is not None else -math.inf
        return Counters(**vars(self.counters)), History.from_payload(self.history.to_payload()), best


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Load and validate a checkpoint; any problem is a one-line CheckpointError naming the file.

    :func:`grd_viz.store.checkpoint.read_checkpoint` reads the file safely and checks it as data;
    here the weights and optimizer states are checked against the networks the config builds (on
    torch's meta device, so a huge config costs nothing), then loaded strictly."""
    read = fmt.read_checkpoint(path)
    d = read.data
    try:
        _check_models(d, read.config, read.env)
    except Invalid as e:
        raise fmt.refuse(read.path, str(e)) from None
    c = d["counters"]
    evidence, history = _evidence(read.path, d["evidence"]), History.from_payload(d["history"])
    if evidence is _UNKNOWN_STATES or (history.evidence and "test" not in history.evidence):
        evidence, history.evidence = (None if evidence is _UNKNOWN_STATES else evidence), {}  # re-taken, not guessed
    ckpt = Checkpoint(path=read.path, format_version=read.version, config=read.config, env=read.env,
                      counters=Counters(c["step"], c["episodes"], c["updates"], float(c["update_credit"])),
                      history=history, last_return=d["eval"]["last_return"],
                      best_return=d["eval"]["best_return"], masks=d["masks"], models=d["models"],
                      optimizers=d["optimizers"], rng=d["rng"], versions=d["versions"], created=d["created"],
                      evidence=evidence)
    try:  # the shapes matched on the meta device; this is the real, strict load of the models
        ckpt.agent()
    except (RuntimeError, KeyError, ValueError, TypeError, IndexError) as e:
        first = str(e).strip().splitlines() or [type(e).__name__]
        raise fmt.refuse(read.path, f"its weights do not match its config "
                                    f"({first[1].strip() if len(first) > 1 else first[0]})") from None
    return ckpt


def store_evidence(path: str | os.PathLike, evidence) -> None:
    """Rewrite the checkpoint at ``path`` with this evidence as its last one (its weights, history
    and counters as they are), under its run's lock: what ``grd-viz evidence --save`` does, so
    a checkpoint without its buffer still shows the evidence. A history of evidence of another
    test is dropped (it would be read as this one's)."""
    from grd_viz.store import runfolder

    path = Path(path)
    with runfolder.RunLock(path.parent):
        data = dict(fmt.read_checkpoint(path).data)
        data["evidence"] = evidence.to_payload()
        if data["history"]["evidence"] and "test" not in data["history"]["evidence"]:
            data["history"] = {**data["history"], "evidence": {}}
        fmt.save_atomic(data, path)


_UNKNOWN_STATES = object()


def _evidence(path: Path, d: Any):
    """The stored evidence as its dataclass (its shape checked), or None; evidence in states this
    version does not name (a checkpoint of an earlier grd-viz) is set aside with a warning that
    says how to take it again (``_UNKNOWN_STATES``), since the run's weights are still good."""
    if d is None:
        return None
    from grd_viz.learn.evidence import Evidence, UnknownState

    try:
        return Evidence.from_payload(d)
    except UnknownState as e:
        warnings.warn(f"{path}: its stored evidence is set aside ({e}): take it again with "
                      f"grd-viz evidence {path.parent} --save", stacklevel=3)
        return _UNKNOWN_STATES
    except (TypeError, KeyError, ValueError) as e:
        raise fmt.refuse(path, f"has an evidence section that cannot be read ({type(e).__name__})") from None


def _check_models(d: dict[str, Any], config: TrainConfig, env: EnvSpec) -> None:
    """The stored weights and optimizer states have exactly the keys, shapes and dtypes of the
    config's networks, all finite; a method without masks stores none."""
    from grd_viz.learn.redistribution import make_redistributor
    from grd_viz.learn.sac import SAC

    # the config's networks, shapes only (no memory, whatever the config says), and no arithmetic
    # on them: an op on meta tensors runs torch's Python reference, which imports its compiler
    with torch.device("meta"):
        parts = {"redistributor": make_redistributor(config.method, env.obs_dim, env.act_dim, config),
                 "sac": SAC(env.obs_dim, env.act_dim, env.action_low, env.action_high, config)}
    for name, part in parts.items():
        check_state_dict(d["models"].get(name), part.state_dict(), f"models.{name}")
        for opt, adam in part.adams.items():
            if opt not in d["optimizers"]:
                raise Invalid(f"optimizers is missing {opt}")
            check_optimizer_state(d["optimizers"][opt], adam.param_groups(), f"optimizers.{opt}")
    learns_masks = hasattr(parts["redistributor"], "causal")
    if not learns_masks and d["masks"] is not None:
        raise Invalid(f"masks must be null for method {config.method!r}")
    if learns_masks and d["masks"] is None:
        raise Invalid(f"masks are missing for method {config.method!r}")
