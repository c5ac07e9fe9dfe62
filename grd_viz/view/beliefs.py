"""What the learned model believes: phi_dyn's predictions of the next state, imagined rollouts,
and interventions on the model's inputs and on the causal graph.

No rerun, no streamlit: ``grd_viz.view.replay`` streams what this computes, the dashboard draws it.

- :class:`LearnedModel`: a GRD checkpoint's reward model and dynamics model under its greedy masks,
  optionally edited (:class:`Edits`: edges cut or added, inputs set to a value).
- :meth:`LearnedModel.predict`: the MDN's next-state distribution per dimension (mixture mean and
  standard deviation), :func:`dynamics_summary` its fit to what happened (NLL, error, the share of
  actual values inside mean +- 2 std).
- :func:`imagine`: H steps under the learned dynamics (the mixture mean) and the policy, from a
  real state, with r~ along the way.
- :func:`parse_edge`, :func:`parse_setting`: the ``--cut`` / ``--add`` / ``--set`` syntax, by label
  or index.

A cut edge is a greedy mask entry set to 0, an added one set to 1: for the reward model that is
exactly zeroing (or passing) that input through the mask, since phi_rew reads ``c * s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from grd_viz.errors import GrdVizError
from grd_viz.model.causal import MASK_NAMES

BAND = 2.0
"""The prediction band is the mixture mean +- BAND standard deviations."""

EDGE_SYNTAX = ('s2r:STATE, a2r:ACTION, s2s:STATE->STATE or a2s:ACTION->STATE, each by label or '
               'index (s2r:"rootx velocity", s2s:3->0)')


@dataclass(frozen=True)
class Edge:
    """One possible edge of the learned graph: ``mask`` in s2r, a2r, s2s, a2s; ``source`` a state
    (s2r, s2s) or action (a2r, a2s) index; ``target`` the next-state index (s2s, a2s) or None."""

    mask: str
    source: int
    target: int | None = None

    def index(self) -> tuple[int, ...]:
        return (self.source,) if self.target is None else (self.source, self.target)

    def label(self, obs_labels: list[str], act_labels: list[str]) -> str:
        src = (obs_labels if self.mask in ("s2r", "s2s") else act_labels)[self.source]
        if self.target is None:
            return f"{self.mask}:{src}"
        return f"{self.mask}:{src}->{obs_labels[self.target]}"


def _lookup(name: str, labels: list[str], what: str, flag: str) -> int:
    text = name.strip().strip('"').strip("'")
    if text in labels:
        return labels.index(text)
    lowered = [l.lower() for l in labels]
    if text.lower() in lowered:
        return lowered.index(text.lower())
    if text.lstrip("-").isdigit():
        i = int(text)
        if 0 <= i < len(labels):
            return i
        raise GrdVizError(f"{flag}: {what} index {i} is out of range: 0..{len(labels) - 1}")
    raise GrdVizError(f"{flag}: no {what} named {text!r}; the {what}s are: " + ", ".join(labels))


def parse_edge(text: str, obs_labels: list[str], act_labels: list[str], flag: str = "--cut") -> Edge:
    """``s2r:LABEL``, ``a2r:LABEL``, ``s2s:SRC->TGT``, ``a2s:SRC->TGT`` (labels or indices) -> Edge.
    A bad one is a GrdVizError naming the valid masks or labels."""
    mask, sep, rest = text.partition(":")
    mask = mask.strip().lower()
    if not sep or mask not in MASK_NAMES:
        raise GrdVizError(f"{flag} {text!r}: write {EDGE_SYNTAX}")
    source_labels = obs_labels if mask in ("s2r", "s2s") else act_labels
    source_what = "state dim" if mask in ("s2r", "s2s") else "action"
    if mask in ("s2r", "a2r"):
        if "->" in rest:
            raise GrdVizError(f"{flag} {text!r}: a {mask} edge has no target (the reward): write {mask}:LABEL")
        return Edge(mask, _lookup(rest, source_labels, source_what, flag))
    src, arrow, tgt = rest.partition("->")
    if not arrow:
        raise GrdVizError(f"{flag} {text!r}: a {mask} edge needs a target: write {mask}:SOURCE->TARGET")
    return Edge(mask, _lookup(src, source_labels, source_what, flag), _lookup(tgt, obs_labels, "state dim", flag))


@dataclass(frozen=True)
class Setting:
    """An input of the model held at a value: ``kind`` 'state' or 'action', its index, the value."""

    kind: str
    index: int
    value: float


def parse_setting(text: str, obs_labels: list[str], act_labels: list[str], flag: str = "--set") -> Setting:
    """``LABEL=VALUE`` (a state or action label, or ``s:INDEX`` / ``a:INDEX``) -> Setting."""
    name, eq, value = text.rpartition("=")
    if not eq or not name.strip():
        raise GrdVizError(f"{flag} {text!r}: write LABEL=VALUE, for example {flag} \"{obs_labels[0]}=0.5\"")
    try:
        v = float(value)
    except ValueError:
        raise GrdVizError(f"{flag} {text!r}: {value.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise GrdVizError(f"{flag} {text!r}: the value must be finite")
    name = name.strip().strip('"').strip("'")
    prefix, colon, rest = name.partition(":")
    if colon and prefix.lower() in ("s", "state"):
        return Setting("state", _lookup(rest, obs_labels, "state dim", flag), v)
    if colon and prefix.lower() in ("a", "action"):
        return Setting("action", _lookup(rest, act_labels, "action", flag), v)
    in_obs = [l.lower() for l in obs_labels]
    in_act = [l.lower() for l in act_labels]
    if name.lower() in in_obs and name.lower() in in_act:
        raise GrdVizError(f"{flag} {text!r}: {name!r} names a state dim and an action: write s:{name} or a:{name}")
    if name.lower() in in_obs:
        return Setting("state", in_obs.index(name.lower()), v)
    if name.lower() in in_act:
        return Setting("action", in_act.index(name.lower()), v)
    raise GrdVizError(f"{flag} {text!r}: no state dim or action named {name!r}; the state dims are: "
                      + ", ".join(obs_labels) + "; the actions: " + ", ".join(act_labels))


@dataclass
class Edits:
    """Interventions on the learned model: edges cut or added, inputs held at a value (at step
    ``at`` of an episode only, or at every step when ``at`` is None)."""

    cut: list[Edge] = field(default_factory=list)
    add: list[Edge] = field(default_factory=list)
    settings: list[Setting] = field(default_factory=list)
    at: int | None = None

    def __bool__(self) -> bool:
        return bool(self.cut or self.add or self.settings)

    def describe(self, obs_labels: list[str], act_labels: list[str]) -> str:
        parts = [f"cut {e.label(obs_labels, act_labels)}" for e in self.cut]
        parts += [f"add {e.label(obs_labels, act_labels)}" for e in self.add]
        for s in self.settings:
            name = (obs_labels if s.kind == "state" else act_labels)[s.index]
            parts.append(f"{name} = {s.value:g}" + ("" if self.at is None else f" at step {self.at}"))
        return "; ".join(parts) or "no edit"

    def apply_inputs(self, obs: np.ndarray, act: np.ndarray, t0: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The inputs (T, d) with the settings applied (rows are steps t0, t0+1, ...)."""
        if not self.settings:
            return obs, act
        obs, act = np.array(obs, np.float32, copy=True), np.array(act, np.float32, copy=True)
        if self.at is None:
            rows = slice(None)
        elif 0 <= self.at - t0 < len(obs):
            rows = [self.at - t0]
        else:  # the step held at lies outside these rows
            return obs, act
        for s in self.settings:
            (obs if s.kind == "state" else act)[rows, s.index] = s.value
        return obs, act


@dataclass
class Prediction:
    """phi_dyn's distribution of s_{t+1} per step and dimension, each (T, d_s): the mixture's mean
    and standard deviation; ``weights``, ``means``, ``stds`` the components' (T, d_s, K)."""

    mean: np.ndarray
    std: np.ndarray
    weights: np.ndarray
    means: np.ndarray
    stds: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return self.mean - BAND * self.std

    @property
    def upper(self) -> np.ndarray:
        return self.mean + BAND * self.std

    def nll(self, actual) -> np.ndarray:
        """-log p(actual) per step and dimension under the mixture (T, d_s)."""
        x = np.asarray(actual, np.float64)[..., None]
        z = (x - self.means) / self.stds
        comp = np.log(self.weights) - 0.5 * z * z - np.log(self.stds) - 0.5 * math.log(2 * math.pi)
        top = comp.max(-1, keepdims=True)
        return -(top[..., 0] + np.log(np.exp(comp - top).sum(-1)))


class LearnedModel:
    """A GRD checkpoint's phi_rew and phi_dyn under its greedy masks, with ``edits`` applied.

    Built from a checkpoint (or its agent). A method without learned masks and a dynamics model
    (every baseline) is a GrdVizError saying so."""

    def __init__(self, agent, method: str, edits: Edits | None = None):
        red = agent.redistributor
        if not hasattr(red, "dynamics") or not hasattr(red, "causal"):
            raise GrdVizError(f"method {method!r} learns no causal graph nor dynamics model: the model's predictions "
                              f"and interventions need a GRD checkpoint")
        self.agent, self.red = agent, red
        self.edits = edits or Edits()
        self.masks = {k: v.clone() for k, v in red.causal.greedy().items()}
        for value, edges in ((0.0, self.edits.cut), (1.0, self.edits.add)):
            for e in edges:
                self.masks[e.mask][e.index()] = value

    @classmethod
    def of(cls, ckpt, edits: Edits | None = None, agent=None) -> LearnedModel:
        return cls(agent or ckpt.agent(), ckpt.method, edits)

    def edited(self, edits: Edits) -> LearnedModel:
        """The same networks with other edits."""
        return LearnedModel(self.agent, "grd", edits)

    @staticmethod
    def _t(x) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, np.float32))

    @torch.no_grad()
    def reward(self, obs, act, t0: int = 0) -> np.ndarray:
        """r~ per step for inputs (T, d_s), (T, d_a) whose first row is step ``t0``."""
        obs, act = self.edits.apply_inputs(np.atleast_2d(obs), np.atleast_2d(act), t0)
        m = self.masks
        return self.red.reward_model(self._t(obs), self._t(act), m["s2r"], m["a2r"]).numpy().astype(np.float64)

    @torch.no_grad()
    def predict(self, obs, act, t0: int = 0) -> Prediction:
        """phi_dyn's next-state distribution for inputs (T, d_s), (T, d_a) (first row: step ``t0``)."""
        obs, act = self.edits.apply_inputs(np.atleast_2d(obs), np.atleast_2d(act), t0)
        m = self.masks
        logit_pi, means, log_std = self.red.dynamics(self._t(obs), self._t(act), m["s2s"], m["a2s"])
        w = F.softmax(logit_pi, dim=-1).double()
        mu, sd = means.double(), log_std.double().exp()
        mean = (w * mu).sum(-1)
        var = (w * (sd * sd + mu * mu)).sum(-1) - mean * mean  # the law of total variance
        return Prediction(mean.numpy(), var.clamp(min=0).sqrt().numpy(), w.numpy(), mu.numpy(), sd.numpy())


def dynamics_summary(model: LearnedModel, obs, act, next_obs, labels: list[str]) -> list[dict]:
    """Per state dimension over an episode: mean NLL of the actual s_{t+1}, RMSE and mean absolute
    error of the mixture mean, the share of actual values inside mean +- 2 std, and the actual
    values' standard deviation (the scale the errors compare with)."""
    pred = model.predict(obs, act)
    actual = np.asarray(next_obs, np.float64)
    nll = pred.nll(actual)
    err = pred.mean - actual
    inside = (actual >= pred.lower) & (actual <= pred.upper)
    return [{"dim": labels[j], "nll": float(nll[:, j].mean()), "rmse": float(np.sqrt(np.mean(err[:, j] ** 2))),
             "mae": float(np.mean(np.abs(err[:, j]))), "inside_band": float(inside[:, j].mean()),
             "actual_std": float(actual[:, j].std())} for j in range(actual.shape[1])]


@dataclass
class Imagined:
    """An H-step rollout under the learned dynamics from a real state: ``obs`` (H+1, d_s) starting
    at the real state, ``action`` (H, d_a) the policy's, ``reward`` (H,) r~ along the way."""

    start: int
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray


@torch.no_grad()
def imagine(model: LearnedModel, obs0, horizon: int, start: int = 0) -> Imagined:
    """H steps of the deterministic policy on the learned dynamics' mixture mean from ``obs0``;
    r~ of each imagined (s, a). With ``horizon=1``: one model step."""
    if horizon < 1:
        raise GrdVizError(f"the imagined horizon must be >= 1 (got {horizon})")
    d_s = np.asarray(obs0).shape[-1]
    states = np.zeros((horizon + 1, d_s), np.float32)
    states[0] = obs0
    actions = []
    for h in range(horizon):
        a = model.agent.act(states[h], deterministic=True)
        actions.append(a)
        states[h + 1] = model.predict(states[h][None], a[None], t0=start + h).mean[0]
    actions = np.array(actions, np.float32)
    return Imagined(start, states, actions, model.reward(states[:-1], actions, t0=start))


def imagined_segments(model: LearnedModel, obs: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """An episode's real states re-imagined in segments: from each real state s_{kH}, H imagined
    steps. Returns (T, d_s) imagined s_{t+1} for every step t, and (T,) r~ of the imagined (s_t, a_t)
    (each segment starts from the real s_{kH})."""
    T = len(obs)
    nxt = np.zeros((T, obs.shape[1]), np.float64)
    rew = np.zeros(T, np.float64)
    for start in range(0, T, horizon):
        h = min(horizon, T - start)
        im = imagine(model, obs[start], h, start)
        nxt[start:start + h] = im.obs[1:]
        rew[start:start + h] = im.reward
    return nxt, rew
