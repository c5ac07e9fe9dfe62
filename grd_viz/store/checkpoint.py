"""The checkpoint file: one ``.pt`` of plain data, written atomically, read safely.

A checkpoint is a dict of plain types only (str, int, float, bool, None, list, dict, tensors), so
it loads with ``torch.load(weights_only=True)``: nothing in a file can run code. This module owns
the file: its format and version, the digest of its content, the guards a file passes before it is
read (a zip that declares more than it holds, a pickle), and the checks of its content as data.
What the sections mean, and how a run becomes one and comes back from one, is
:mod:`grd_viz.learn.runstate`'s. The replay buffer is not in the checkpoint: it is saved beside it
as ``buffer-<step>.npz`` (:mod:`grd_viz.store.runfolder`).

Format versions: 2 has a ``digest`` (sha256 of every other key, :func:`content_digest`), checked
before anything is read from the file; 1 has none. Every file is brought to the one shape this
version writes by :func:`migrate`, right after it is read, so no reader sees another.
"""

from __future__ import annotations

import math
import os
import pickle
import platform
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grd_viz import __version__
from grd_viz.config import TrainConfig
from grd_viz.envs.make import EnvSpec
from grd_viz.errors import CheckpointError, GrdVizError
from grd_viz.model.causal import MASK_NAMES, mask_shapes
from grd_viz.store.atomic import open_atomic

FORMAT = "grd-viz-checkpoint"
#: 2: a ``digest`` of the content, checked on load. 1: no digest (read through :func:`migrate`).
FORMAT_VERSION = 2
REQUIRED = ("format_version", "versions", "config", "method", "env", "counters", "models", "optimizers",
            "masks", "history", "eval", "rng")
DIGEST = "digest"


def content_digest(data: dict[str, Any]) -> str:
    """``sha256:<hex>`` of a checkpoint's content: every key but ``digest`` itself, in sorted key
    order, each value with its type (a tensor's dtype, shape and bytes). A flipped bit anywhere
    in the models, masks, history or counters changes it."""
    import hashlib

    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, dict):
            h.update(b"d%d" % len(x))
            for k in sorted(x, key=str):
                feed(str(k))
                feed(x[k])
        elif isinstance(x, (list, tuple)):
            h.update(b"l%d" % len(x))
            for v in x:
                feed(v)
        elif torch.is_tensor(x):
            t = x.detach().cpu().contiguous()
            h.update(f"t{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        elif isinstance(x, str):
            b = x.encode()
            h.update(b"s%d:" % len(b) + b)
        elif isinstance(x, bool) or x is None:
            h.update(repr(x).encode())
        elif isinstance(x, int):
            h.update(b"i%d" % x)
        elif isinstance(x, float):
            h.update(b"f" + x.hex().encode())
        else:
            raise TypeError(f"a checkpoint holds plain data only, not {type(x).__name__}")

    feed({k: v for k, v in data.items() if k != DIGEST})
    return "sha256:" + h.hexdigest()


def seal(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with its ``digest`` set (what :func:`save_atomic` does before a save)."""
    data[DIGEST] = content_digest(data)
    return data


def library_versions() -> dict[str, str]:
    import gymnasium

    try:
        import mujoco
        mj = mujoco.__version__
    except ImportError:  # pragma: no cover - mujoco is a dependency
        mj = "absent"
    return {"grd_viz": __version__, "torch": torch.__version__.split("+")[0], "gymnasium": gymnasium.__version__,
            "mujoco": mj, "numpy": np.__version__, "python": platform.python_version()}


def payload_bytes(payload: Any) -> int:
    """About the size of ``payload`` as torch.save writes it (its tensors' bytes and a margin)."""
    if isinstance(payload, dict):
        return sum(payload_bytes(v) for v in payload.values()) + 64
    if isinstance(payload, (list, tuple)):
        return sum(payload_bytes(v) for v in payload) + 16
    if torch.is_tensor(payload):
        return payload.numel() * payload.element_size() + 192
    return 32


def save_atomic(payload: dict[str, Any], path: str | os.PathLike) -> None:
    """torch.save to ``path.tmp`` in the same folder, fsync, then rename over ``path``. A checkpoint
    of the current format is sealed first: its digest is that of what is written."""
    if isinstance(payload, dict) and payload.get("format") == FORMAT and payload.get("format_version") == FORMAT_VERSION:
        seal(payload)
    with open_atomic(path) as f:
        torch.save(payload, f)


def migrate(data: dict[str, Any], version: int) -> dict[str, Any]:
    """A checkpoint as this version writes it, whatever wrote it: the one place older shapes are
    read. Format 1 (before ``sparsity_scale``) keeps the L_sp it was trained with: absolute
    weights, and for a task outside Table A2 the weights it then had by default. Sections added
    since the format began are filled as a run without them would have written them: no
    ``created`` time, no evidence, an evaluation history without greedy masks, c^{s->pi} or
    evidence. The file itself is not rewritten."""
    from grd_viz.config import DEFAULT_SPARSITY, SYNTHETIC_SPARSITY, in_table_a2, task_name

    data = dict(data)
    config = data.get("config")
    if version == 1 and isinstance(config, dict) and "sparsity_reduce" in config and "sparsity_scale" not in config:
        config = {**config, "sparsity_scale": "none"}
        env = config.get("env", TrainConfig.env)
        if config.get("sparsity") is None and not in_table_a2(env):
            config["sparsity"] = list(SYNTHETIC_SPARSITY if task_name(env).startswith("CausalChain") else DEFAULT_SPARSITY)
        data["config"] = config
    data.setdefault("created", None)
    data.setdefault("evidence", None)
    if isinstance(data.get("history"), dict):
        history = dict(data["history"])
        history.setdefault("greedy", {})
        history.setdefault("compact", torch.zeros(0, dtype=torch.uint8))
        history.setdefault("evidence", {})
        data["history"] = history
    if isinstance(data.get("masks"), dict):
        data["masks"] = {"compact": None, **data["masks"]}
    return data


def _refuse(path: Path, reason: str) -> CheckpointError:
    return CheckpointError(f"{path}: {reason}")


#: A torch checkpoint is a zip of stored (uncompressed) entries: its data cannot be much larger than
#: the file. A zip that declares more (a "zip bomb") is refused before anything is inflated.
MAX_INFLATION = 2.0
MAX_ENTRIES = 100_000


def _read_guard(path: Path) -> None:
    """Refuse, cheaply, what cannot be a checkpoint: no regular file, unreadable, empty, not a
    torch file, or a zip declaring far more data than it holds."""
    if not path.exists():
        raise _refuse(path, "no such file")
    try:
        st = path.stat()
    except OSError as e:
        raise _refuse(path, f"cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise _refuse(path, "is not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as e:
        raise _refuse(path, f"cannot be read ({e.strerror})") from None
    if not head:
        raise _refuse(path, "is empty (not a checkpoint)")
    if not (head.startswith(b"PK") or head[:1] == b"\x80"):  # a torch zip archive, or a legacy pickle
        raise _refuse(path, "is not a torch file (not a checkpoint)")
    if head.startswith(b"PK"):
        try:
            with zipfile.ZipFile(path) as z:
                infos = z.infolist()
        except (zipfile.BadZipFile, OSError, ValueError):
            raise _refuse(path, "is truncated or not a torch file") from None
        declared = sum(i.file_size for i in infos)
        if len(infos) > MAX_ENTRIES or declared > MAX_INFLATION * st.st_size + (1 << 20):
            raise _refuse(path, f"declares {declared / 2**20:.0f} MiB of data in a {st.st_size / 2**20:.1f} MiB file "
                                f"(a compressed archive, not a torch checkpoint); refused")


@dataclass
class Payload:
    """A checkpoint file read and checked as plain data (what :func:`read_checkpoint` returns):
    its format version, its config and env as typed objects, and the payload's sections."""

    path: Path
    version: int
    config: TrainConfig
    env: EnvSpec
    data: dict[str, Any]


def read_checkpoint(path: str | os.PathLike) -> Payload:
    """Read a checkpoint file and check it as data; any problem is a one-line CheckpointError
    naming the file.

    Always ``torch.load(weights_only=True)``: a file holding anything but plain data (a pickle that
    would run code) is refused before anything in it runs. A format-2 file's digest is checked
    before anything is read from it; then every section's structure, types, shapes (against the
    env's dims) and finiteness. Whether the weights fit the config's networks is
    :func:`grd_viz.learn.runstate.load_checkpoint`'s to check: it builds them.
    """
    path = Path(path)
    _read_guard(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise _refuse(path, "holds objects other than plain data (a pickle that could run code); refused") from None
    except (EOFError, zipfile.BadZipFile) as e:
        raise _refuse(path, f"is truncated or corrupt ({type(e).__name__})") from None
    except RuntimeError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "central directory" in msg or "zip archive" in msg or "PytorchStreamReader" in msg:
            raise _refuse(path, "is truncated or not a torch file") from None
        raise _refuse(path, f"cannot be read: {msg}") from None
    except MemoryError:
        raise _refuse(path, "needs more memory to read than this machine has") from None
    except Exception as e:  # anything else torch raises on garbage
        raise _refuse(path, f"is not a torch file ({type(e).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise _refuse(path, "is not a grd-viz checkpoint")
    version = data.get("format_version")
    if type(version) is not int or version < 1:
        raise _refuse(path, f"has an unknown format version {version!r:.40}")
    if version > FORMAT_VERSION:
        raise _refuse(path, f"was written by a newer grd-viz (format {version}; this one reads up to "
                            f"{FORMAT_VERSION}): upgrade grd-viz")
    if version >= 2:  # before anything is read from it: a damaged file would mislead every check below
        stored = data.get(DIGEST)
        if not isinstance(stored, str):
            raise _refuse(path, "is incomplete (missing its digest)")
        try:
            actual = content_digest(data)
        except TypeError as e:
            raise _refuse(path, str(e)) from None
        if actual != stored:
            raise _refuse(path, "is damaged: its content does not match its digest")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise _refuse(path, f"is incomplete (missing {', '.join(missing)})")
    data = migrate(data, version)
    try:
        config, env = _validate(data)
    except Invalid as e:
        raise _refuse(path, str(e)) from None
    return Payload(path, version, config, env, data)


def refuse(path: Path, reason: str) -> CheckpointError:
    """The one-line error of a checkpoint that cannot be used (for the checks above this layer)."""
    return _refuse(path, reason)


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
    _need(isinstance(stored_groups, list) and len(stored_groups) == len(groups), f"{what} has other parameter groups than its config")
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


def _validate(data: dict[str, Any]) -> tuple[TrainConfig, EnvSpec]:
    """Every section's structure, types, shapes and finiteness (of a file :func:`migrate` has
    brought to this version's shape); returns the config and env."""
    versions = _dict(data["versions"], "versions")
    _need(all(isinstance(k, str) and isinstance(v, str) for k, v in versions.items()), "versions must map names to strings")
    _need(data["created"] is None or isinstance(data["created"], str), "created must be a time string")
    try:
        config = TrainConfig.from_dict(_dict(data["config"], "config"))
    except GrdVizError as e:
        raise Invalid(f"has an invalid config: {e}") from None
    env = _env_spec(_dict(data["env"], "env"))
    _need(data["method"] == config.method, f"method {data['method']!r:.30} differs from its config's {config.method!r}")
    _need(env.id == config.env, f"env {env.id!r:.60} differs from its config's {config.env!r}")

    c = _dict(data["counters"], "counters", ("step", "episodes", "updates", "update_credit"))
    for k in ("step", "episodes", "updates"):
        _int(c[k], f"counters.{k}")
    _number(c["update_credit"], "counters.update_credit")
    _need(0 <= c["update_credit"] < 1, f"counters.update_credit must be in [0, 1), got {c['update_credit']}")

    ev = _dict(data["eval"], "eval", ("last_return", "best_return"))
    _number(ev["last_return"], "eval.last_return", optional=True)
    _number(ev["best_return"], "eval.best_return", optional=True)

    _dict(data["models"], "models", ("redistributor", "sac"))
    _dict(data["optimizers"], "optimizers")
    shapes = mask_shapes(env.obs_dim, env.act_dim)
    has_masks = data["masks"] is not None
    masks = data["masks"]
    if has_masks:
        _dict(masks, "masks", ("logits", "probs", "greedy"))
        for kind in ("logits", "probs", "greedy"):
            _dict(masks[kind], f"masks.{kind}", MASK_NAMES)
            for name in MASK_NAMES:
                t = _tensor(masks[kind][name], f"mask {kind}/{name}", shapes[name] + ((2,) if kind == "logits" else ()))
                if kind != "logits":
                    _need(bool(((t >= 0) & (t <= 1)).all()), f"mask {kind}/{name} must lie in [0, 1]")
        if masks["compact"] is not None:
            _tensor(masks["compact"], "mask compact", (env.obs_dim,))

    h = _dict(data["history"], "history", ("step", "eval_return", "eval_return_std", "reward_corr", "reward_mse", "probs"))
    n = len(_tensor(h["step"], "history.step"))
    _tensor(h["step"], "history.step", (n,))
    _need(not h["step"].is_floating_point() and h["step"].dtype != torch.bool, "history.step must hold integers")
    for k in ("eval_return", "eval_return_std"):
        _tensor(h[k], f"history.{k}", (n,))
    for k in ("reward_corr", "reward_mse"):  # NaN: undefined (no reward model, or a constant r~)
        _tensor(h[k], f"history.{k}", (n,), finite=False)
    probs = _dict(h["probs"], "history.probs")
    for k, t in probs.items():
        _need(has_masks and k in shapes, f"history.probs has an unknown mask {k!r:.20}")
        _tensor(t, f"history.probs.{k}", (n, *shapes[k]) if n else None)

    for k, t in _dict(h["greedy"], "history.greedy").items():
        _need(has_masks and k in shapes, f"history.greedy has an unknown mask {k!r:.20}")
        _tensor(t, f"history.greedy.{k}", (n, *shapes[k]))
    if len(_tensor(h["compact"], "history.compact")):
        _tensor(h["compact"], "history.compact", (n, env.obs_dim))
    edges = env.obs_dim + env.act_dim
    for k, t in _dict(h["evidence"], "history.evidence").items():
        _need(k in ("state", "effect", "low", "high", "p", "floor", "placebo", "episodes"),
              f"history.evidence has an unknown entry {k!r:.20}")
        _tensor(t, f"history.evidence.{k}", (n, edges) if k in ("state", "effect", "low", "high", "p") else (n,),
                finite=False)
    if data["evidence"] is not None:
        e = _dict(data["evidence"], "evidence", ("step", "episodes", "floor", "edges", "placebo_p"))
        _need(isinstance(e["edges"], list) and len(e["edges"]) == edges, f"evidence must list {edges} reward edges")
        for x in e["edges"]:
            _dict(x, "evidence.edges", ("kind", "index", "label", "state", "effect", "low", "high", "p"))

    rng = _dict(data["rng"], "rng", ("torch", "numpy"))
    try:
        torch.Generator().set_state(rng["torch"])
        np.random.default_rng().bit_generator.state = rng["numpy"]
    except (TypeError, ValueError, RuntimeError, KeyError):
        raise Invalid("has random generator states that cannot be restored") from None
    return config, env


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
