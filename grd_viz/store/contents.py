"""The checks of a checkpoint's content as plain data, before anything is built from it: every
section's structure, types, shapes (against the env's dims and the config's networks) and
finiteness. A failure is :class:`Invalid`, saying what is wrong; the loaders prefix the file."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from grd_viz.config import TrainConfig
from grd_viz.envs.make import EnvSpec
from grd_viz.errors import GrdVizError
from grd_viz.model.causal import MASK_NAMES, mask_shapes


class Invalid(Exception):
    """What is wrong with a checkpoint's content (the loaders prefix the file's name)."""


def _need(ok: bool, msg: str) -> None:
    if not ok:
        raise Invalid(msg)


def _dict(d: Any, what: str, keys: tuple[str, ...] = ()) -> dict:
    _need(isinstance(d, dict), f"{what} must be a dict, got {type(d).__name__}")
    missing = [k for k in keys if k not in d]
    _need(not missing, f"{what} is missing {', '.join(missing)}")
    return d


def _int(x: Any, what: str, lo: int = 0) -> int:
    _need(type(x) is int and x >= lo, f"{what} must be an integer >= {lo}, got {x!r:.40}")
    return x


def _number(x: Any, what: str, optional: bool = False) -> None:
    if optional and x is None:
        return
    _need(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
          f"{what} must be a finite number{' or null' if optional else ''}, got {x!r:.40}")


def _tensor(t: Any, what: str, shape: tuple[int, ...] | None = None, finite: bool = True) -> torch.Tensor:
    _need(torch.is_tensor(t), f"{what} must be a tensor, got {type(t).__name__}")
    if shape is not None:
        _need(tuple(t.shape) == tuple(shape), f"{what} has shape {tuple(t.shape)}, its config needs {tuple(shape)}")
    if finite and t.is_floating_point():
        _need(bool(torch.isfinite(t).all()), f"{what} holds NaN or infinite values")
    return t


def check_state_dict(stored: Any, ref: dict[str, torch.Tensor], what: str) -> None:
    """A state dict with exactly ``ref``'s keys, shapes and dtypes, all finite."""
    _dict(stored, what)
    extra, missing = set(stored) - set(ref), set(ref) - set(stored)
    _need(not missing and not extra, f"its weights do not match its config ({what}: missing {sorted(missing)[:3]}, "
                                     f"unexpected {sorted(extra)[:3]})")
    for k, r in ref.items():
        t = _tensor(stored[k], f"{what}.{k}")
        _need(tuple(t.shape) == tuple(r.shape) and t.dtype == r.dtype,
              f"its weights do not match its config ({what}.{k} is {t.dtype} {tuple(t.shape)}, the config "
              f"needs {r.dtype} {tuple(r.shape)})")


def check_optimizer_state(stored: Any, groups: list[list[torch.Tensor]], what: str) -> None:
    """An Adam state dict for exactly these parameter groups (numbered in order, as torch's
    state dicts number them), its moments of each parameter's shape, all finite."""
    _dict(stored, what, ("state", "param_groups"))
    stored_groups = stored["param_groups"]
    _need(isinstance(stored_groups, list) and len(stored_groups) == len(groups),
          f"{what} has other parameter groups than its config")
    params, start = [], 0
    for g, want in zip(stored_groups, groups):
        _dict(g, f"{what}.param_groups", ("params", "lr"))
        _need(g["params"] == list(range(start, start + len(want))), f"{what} holds other parameters than its config")
        _number(g["lr"], f"{what} learning rate")
        params += want
        start += len(want)
    state = _dict(stored["state"], f"{what}.state")
    for i, st in state.items():
        _need(type(i) is int and 0 <= i < len(params), f"{what}.state has an unknown parameter {i!r:.20}")
        _dict(st, f"{what}.state[{i}]")
        for k, t in st.items():
            _tensor(t, f"{what}.state[{i}].{k}", () if k == "step" else tuple(params[i].shape))


def validate(data: dict[str, Any]) -> tuple[TrainConfig, EnvSpec]:
    """Every section's structure, types, shapes and finiteness (of a file
    :func:`grd_viz.store.checkpoint.migrate` has brought to this version's shape); returns the
    config and env. Anything wrong is :class:`Invalid`, saying what."""
    versions = _dict(data["versions"], "versions")
    _need(all(isinstance(k, str) and isinstance(v, str) for k, v in versions.items()),
          "versions must map names to strings")
    _need(data["created"] is None or isinstance(data["created"], str), "created must be a time string")
    try:
        config = TrainConfig.from_dict(_dict(data["config"], "config"))
    except GrdVizError as e:
        raise Invalid(f"has an invalid config: {e}") from None
    env = _env_spec(_dict(data["env"], "env"))
    _need(data["method"] == config.method, f"method {data['method']!r:.30} differs from its config's {config.method!r}")
    _need(env.id == config.env, f"env {env.id!r:.60} differs from its config's {config.env!r}")
    _counters_and_eval(data)
    _dict(data["models"], "models", ("redistributor", "sac"))
    _dict(data["optimizers"], "optimizers")
    _masks(data["masks"], env)
    _history(data["history"], env, data["masks"] is not None)
    _evidence(data["evidence"], env)
    rng = _dict(data["rng"], "rng", ("torch", "numpy"))
    try:
        torch.Generator().set_state(rng["torch"])
        np.random.default_rng().bit_generator.state = rng["numpy"]
    except (TypeError, ValueError, RuntimeError, KeyError):
        raise Invalid("has random generator states that cannot be restored") from None
    return config, env


def _counters_and_eval(data: dict[str, Any]) -> None:
    c = _dict(data["counters"], "counters", ("step", "episodes", "updates", "update_credit"))
    for k in ("step", "episodes", "updates"):
        _int(c[k], f"counters.{k}")
    _number(c["update_credit"], "counters.update_credit")
    _need(0 <= c["update_credit"] < 1, f"counters.update_credit must be in [0, 1), got {c['update_credit']}")
    ev = _dict(data["eval"], "eval", ("last_return", "best_return"))
    _number(ev["last_return"], "eval.last_return", optional=True)
    _number(ev["best_return"], "eval.best_return", optional=True)


def _masks(masks: Any, env: EnvSpec) -> None:
    """The four masks' logits, P(edge) and greedy values (in [0, 1]) and c^{s->pi}, or None."""
    if masks is None:
        return
    shapes = mask_shapes(env.obs_dim, env.act_dim)
    _dict(masks, "masks", ("logits", "probs", "greedy"))
    for kind in ("logits", "probs", "greedy"):
        _dict(masks[kind], f"masks.{kind}", MASK_NAMES)
        for name in MASK_NAMES:
            t = _tensor(masks[kind][name], f"mask {kind}/{name}", shapes[name] + ((2,) if kind == "logits" else ()))
            if kind != "logits":
                _need(bool(((t >= 0) & (t <= 1)).all()), f"mask {kind}/{name} must lie in [0, 1]")
    if masks["compact"] is not None:
        _tensor(masks["compact"], "mask compact", (env.obs_dim,))


#: The per-edge and per-evaluation entries of the history's evidence.
HISTORY_EVIDENCE_EDGES = ("state", "effect", "low", "high", "p")
HISTORY_EVIDENCE_RUN = ("floor", "placebo", "episodes", "test")


def _history(h: Any, env: EnvSpec, has_masks: bool) -> None:
    """One entry per evaluation in every series, each of its shape."""
    shapes = mask_shapes(env.obs_dim, env.act_dim)
    h = _dict(h, "history", ("step", "eval_return", "eval_return_std", "reward_corr", "reward_mse", "probs"))
    n = len(_tensor(h["step"], "history.step"))
    _tensor(h["step"], "history.step", (n,))
    _need(not h["step"].is_floating_point() and h["step"].dtype != torch.bool, "history.step must hold integers")
    for k in ("eval_return", "eval_return_std"):
        _tensor(h[k], f"history.{k}", (n,))
    for k in ("reward_corr", "reward_mse"):  # NaN: undefined (no reward model, or a constant r~)
        _tensor(h[k], f"history.{k}", (n,), finite=False)
    for k, t in _dict(h["probs"], "history.probs").items():
        _need(has_masks and k in shapes, f"history.probs has an unknown mask {k!r:.20}")
        _tensor(t, f"history.probs.{k}", (n, *shapes[k]) if n else None)
    for k, t in _dict(h["greedy"], "history.greedy").items():
        _need(has_masks and k in shapes, f"history.greedy has an unknown mask {k!r:.20}")
        _tensor(t, f"history.greedy.{k}", (n, *shapes[k]))
    if len(_tensor(h["compact"], "history.compact")):
        _tensor(h["compact"], "history.compact", (n, env.obs_dim))
    edges = env.obs_dim + env.act_dim
    for k, t in _dict(h["evidence"], "history.evidence").items():
        _need(k in HISTORY_EVIDENCE_EDGES + HISTORY_EVIDENCE_RUN, f"history.evidence has an unknown entry {k!r:.20}")
        _tensor(t, f"history.evidence.{k}", (n, edges) if k in HISTORY_EVIDENCE_EDGES else (n,), finite=False)


def _evidence(e: Any, env: EnvSpec) -> None:
    """The last evidence's edges, one per reward edge (its meaning is grd_viz.learn.evidence's)."""
    if e is None:
        return
    edges = env.obs_dim + env.act_dim
    e = _dict(e, "evidence", ("step", "episodes", "floor", "edges", "placebo_p"))
    _need(isinstance(e["edges"], list) and len(e["edges"]) == edges, f"evidence must list {edges} reward edges")
    for x in e["edges"]:
        _dict(x, "evidence.edges", ("kind", "index", "label", "state", "effect", "low", "high", "p"))


def _env_spec(d: dict[str, Any]) -> EnvSpec:
    try:
        env = EnvSpec(**d)
    except TypeError as e:
        raise Invalid(f"has an invalid env section: {e}") from None
    _need(isinstance(env.id, str) and env.id != "", "env.id must be an env id")
    _need(isinstance(env.kwargs, dict), "env.kwargs must be a dict")
    _int(env.max_episode_steps, "env.max_episode_steps")
    _int(env.obs_dim, "env.obs_dim", 1)
    _int(env.act_dim, "env.act_dim", 1)
    _need(env.obs_dim <= 100_000 and env.act_dim <= 100_000, "env has more than 100000 dims")
    for k in ("action_low", "action_high"):
        v = getattr(env, k)
        _need(isinstance(v, list) and len(v) == env.act_dim, f"env.{k} must list {env.act_dim} bounds")
        for x in v:
            _number(x, f"env.{k}")
    for k, dim in (("obs_labels", env.obs_dim), ("act_labels", env.act_dim)):
        v = getattr(env, k)
        _need(isinstance(v, list) and len(v) == dim and all(isinstance(x, str) for x in v),
              "has labels that do not match its dimensions")
    if env.true_masks is not None:
        _dict(env.true_masks, "env.true_masks")
        shapes = mask_shapes(env.obs_dim, env.act_dim)
        for k, v in env.true_masks.items():
            _need(k in shapes, f"env.true_masks has an unknown mask {k!r:.20}")
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise Invalid(f"env.true_masks.{k} must be a 0/1 array") from None
            _need(a.shape == tuple(shapes[k]), f"env.true_masks.{k} has shape {a.shape}, the env needs {shapes[k]}")
    return env
