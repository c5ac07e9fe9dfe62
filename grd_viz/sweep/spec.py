"""A sweep's grid: envs x methods x seeds x config overrides, as flags or a TOML file, checked
whole before any trial starts. No Ray here (``grd_viz.sweep.engine`` runs the trials).

A TOML file::

    out = "sweeps/cheetah"
    envs = ["HalfCheetah-v5"]
    methods = ["grd", "rrd-unbiased"]
    seeds = [0, 1]
    cpus_per_trial = 1
    gpus_per_trial = 0  # 0: each trial on the CPU; 0.25: four trials share a GPU

    [config]            # every trial
    steps = 100000
    eval_every = 10000

    [grid]              # one more axis per key
    causal_lr = [1e-3, 5e-3]

    [method.ircr]       # one method's own settings
    buffer_size = 300000

Each trial is a normal run folder ``<out>/<env>-<method>[-<key>=<value>...]-s<seed>/`` and the
sweep's manifest is ``<out>/sweep.json`` (what the dashboard reads).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from grd_viz.config import TrainConfig
from grd_viz.errors import GrdVizError

MANIFEST = "sweep.json"
FORMAT = "grd-viz-sweep"
SET_BY_SWEEP = ("env", "method", "seed", "out")
"""Config fields a sweep sets itself (an override of them is refused)."""


def config_fields() -> dict[str, typing.Any]:
    hints = typing.get_type_hints(TrainConfig)
    return {f.name: hints[f.name] for f in dataclasses.fields(TrainConfig)}


def _field(key: str, where: str) -> str:
    name = key.strip().replace("-", "_")
    fields = config_fields()
    if name in SET_BY_SWEEP:
        raise GrdVizError(f"{where}: a sweep sets {name} itself (use --envs, --methods, --seeds or --out)")
    if name not in fields:
        close = [f for f in fields if name in f or f in name][:4]
        raise GrdVizError(f"{where}: TrainConfig has no field {name!r}"
                          + (f" (did you mean {', '.join(close)}?)" if close else "; see grd-viz train --help"))
    return name


def _value(text: str):
    """A flag's value as TOML reads it (numbers, booleans, strings, lists, {k = v} tables), a JSON
    object or list as JSON reads it (what --env-kwargs takes), else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if text[:1] in "{[":
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def parse_assignment(text: str, where: str = "--set") -> tuple[str, typing.Any]:
    """``KEY=VALUE`` -> (field, value)."""
    key, eq, value = text.partition("=")
    if not eq:
        raise GrdVizError(f"{where} {text!r}: write KEY=VALUE, for example {where} eval_every=5000")
    return _field(key, f"{where} {text!r}"), _value(value.strip())


def parse_axis(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` -> (field, [values])."""
    key, eq, values = text.partition("=")
    if not eq or not values.strip():
        raise GrdVizError(f"--grid {text!r}: write KEY=V1,V2,..., for example --grid causal_lr=1e-3,5e-3")
    return _field(key, f"--grid {text!r}"), [_value(v.strip()) for v in values.split(",")]


def _slug(x) -> str:
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in str(x))


def group_name(env: str, method: str, point: dict | None = None) -> str:
    """``<env>-<method>[-<key>=<value>...]``: what a trial's seeds share."""
    env_part = env.split(":")[-1].replace("/", "_")
    extra = "".join(f"-{_slug(k)}={_slug(v)}" for k, v in sorted((point or {}).items()))
    return f"{env_part}-{method}{extra}"


def run_name(env: str, method: str, seed: int, point: dict | None = None) -> str:
    """``<group>-s<seed>`` (the name bench/learning.py has always used)."""
    return f"{group_name(env, method, point)}-s{seed}"


@dataclass
class Trial:
    name: str
    env: str
    method: str
    seed: int
    point: dict          # the grid point (its own axes)
    config: TrainConfig  # the whole config the trial trains with

    @property
    def group(self) -> str:
        """What its seeds share: env, method and grid point."""
        return group_name(self.env, self.method, self.point)


@dataclass
class SweepSpec:
    envs: list[str]
    methods: list[str]
    seeds: list[int]
    out: Path
    config: dict = field(default_factory=dict)      # every trial's overrides
    grid: dict = field(default_factory=dict)        # field -> [values]
    per_method: dict = field(default_factory=dict)  # method -> {field: value}
    cpus_per_trial: float = 1.0
    gpus_per_trial: float = 0.0   # Ray's share of a GPU per trial; 0: the trials see no GPU
    env_modules: list[str] = field(default_factory=list)

    def trials(self) -> list[Trial]:
        """Every trial's config, checked (one GrdVizError naming the first bad one)."""
        from grd_viz.learn.redistribution import CLASSES

        if not self.envs or not self.methods or not self.seeds:
            raise GrdVizError("a sweep needs at least one env, one method and one seed (--envs, --methods, --seeds)")
        for m in self.methods:
            if m not in CLASSES:
                raise GrdVizError(f"unknown method {m!r} in the sweep: choose from {', '.join(CLASSES)}")
        for m in self.per_method:
            if m not in self.methods:
                raise GrdVizError(f"[method.{m}] names a method that is not in the sweep's methods "
                                  f"({', '.join(self.methods)})")
        if len(set(self.seeds)) != len(self.seeds) or any(not isinstance(s, int) or s < 0 for s in self.seeds):
            raise GrdVizError(f"seeds must be distinct non-negative integers (got {self.seeds})")
        if not 0 < self.cpus_per_trial <= 1024:
            raise GrdVizError(f"--cpus-per-trial must be in (0, 1024] (got {self.cpus_per_trial})")
        if not 0 <= self.gpus_per_trial <= 64:
            raise GrdVizError(f"--gpus-per-trial must be in [0, 64] (got {self.gpus_per_trial})")
        keys = sorted(self.grid)
        out = []
        for env in self.envs:
            for method in self.methods:
                for values in itertools.product(*(self.grid[k] for k in keys)) if keys else [()]:
                    point = dict(zip(keys, values))
                    for seed in self.seeds:
                        name = run_name(env, method, seed, point)
                        kw = {**self.config, **self.per_method.get(method, {}), **point}
                        kw.setdefault("progress", False)
                        # a trial checkpoints at least every tenth of its steps: a stopped or killed
                        # sweep loses little of any trial, however short
                        steps = kw.get("steps", TrainConfig.steps)
                        if "checkpoint_every" not in kw and isinstance(steps, int) and steps >= 1:
                            kw["checkpoint_every"] = max(1, min(TrainConfig.checkpoint_every, steps // 10))
                        try:
                            cfg = TrainConfig(env=env, method=method, seed=seed, out=str(self.out / name), **kw)
                        except TypeError as e:
                            raise GrdVizError(f"trial {name}: {e}") from None
                        except GrdVizError as e:
                            raise GrdVizError(f"trial {name}: {e}") from None
                        out.append(Trial(name, env, method, seed, point, cfg))
        names = [t.name for t in out]
        if len(set(names)) != len(names):
            raise GrdVizError("two trials of the sweep have the same folder name: give each env and grid value once")
        return out

    def check_envs(self, trials: list[Trial] | None = None) -> None:
        """Each env, with each trial's env kwargs, can be made and stepped here: an unknown id or
        a bad kwarg is refused before any trial starts."""
        from grd_viz.envs.make import make_env, probe_env, trust_env_module

        for m in self.env_modules:
            trust_env_module(m)
        seen = set()
        for t in trials if trials is not None else self.trials():
            key = (t.env, json.dumps(t.config.env_kwargs, sort_keys=True), t.config.max_episode_steps)
            if key in seen:
                continue
            seen.add(key)
            try:
                env = make_env(t.env, t.config.env_kwargs, t.config.max_episode_steps)
                try:
                    probe_env(env, t.env, t.config.env_kwargs)
                finally:
                    env.close()
            except GrdVizError as e:
                raise GrdVizError(f"trial {t.name}: {e}") from None

    def manifest(self, trials: list[Trial]) -> dict:
        return {"format": FORMAT, "version": 1, "envs": self.envs, "methods": self.methods, "seeds": self.seeds,
                "config": self.config, "grid": self.grid, "per_method": self.per_method,
                "trials": [{"name": t.name, "env": t.env, "method": t.method, "seed": t.seed, "point": t.point,
                            "group": t.group, "steps": t.config.steps} for t in trials]}


def load_file(path: str | Path) -> dict:
    """A sweep TOML file as a dict of SweepSpec fields (keys checked)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise GrdVizError(f"{p}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise GrdVizError(f"{p}: cannot read the sweep file ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise GrdVizError(f"{p}: not valid TOML ({e})") from None
    known = {"out", "envs", "methods", "seeds", "cpus_per_trial", "gpus_per_trial", "config", "grid", "method",
             "env_modules"}
    for k in data:
        if k not in known:
            raise GrdVizError(f"{p}: unknown key {k!r} (the keys are {', '.join(sorted(known))})")
    def kind(v) -> str:
        return {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list",
                dict: "a table"}.get(type(v), type(v).__name__)

    out: dict = {}
    for k, item, what in (("envs", str, "env ids"), ("methods", str, "method names"), ("seeds", int, "integers"),
                          ("env_modules", str, "module names")):
        if k in data:
            v = data[k]
            if not isinstance(v, list) or not all(isinstance(x, item) and not isinstance(x, bool) for x in v):
                raise GrdVizError(f"{p}: {k} must be a list of {what}, like {k} = {_EXAMPLES[k]} "
                                  f"(got {kind(v)}: {v!r:.40})")
            out[k] = v
    if "out" in data:
        if not isinstance(data["out"], str) or not data["out"]:
            raise GrdVizError(f"{p}: out must be a folder's path as a string, like out = \"sweeps/mine\" "
                              f"(got {kind(data['out'])}: {data['out']!r:.40})")
        out["out"] = Path(data["out"])
    for k, example in (("cpus_per_trial", 1), ("gpus_per_trial", 0.25)):
        if k in data:
            v = data[k]
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise GrdVizError(f"{p}: {k} must be a number, like {k} = {example} (got {kind(v)}: {v!r:.40})")
            out[k] = float(v)
    for k in ("config", "grid", "method"):
        if k in data and not isinstance(data[k], dict):
            raise GrdVizError(f"{p}: {k} must be a table ([{k}] with one field = value a line), got {kind(data[k])}")
    out["config"] = {_field(k, f"{p} [config] {k!r}"): v for k, v in data.get("config", {}).items()}
    grid = {}
    for k, v in data.get("grid", {}).items():
        if not isinstance(v, list) or not v:
            raise GrdVizError(f"{p}: [grid] {k} must be a non-empty list of values")
        grid[_field(k, f"{p} [grid] {k!r}")] = v
    out["grid"] = grid
    per_method = {}
    for m, t in data.get("method", {}).items():
        if not isinstance(t, dict):
            raise GrdVizError(f"{p}: [method.{m}] must be a table of config fields, got {kind(t)}")
        per_method[m] = {_field(k, f"{p} [method.{m}] {k!r}"): v for k, v in t.items()}
    out["per_method"] = per_method
    return out


_EXAMPLES = {"envs": '["HalfCheetah-v5"]', "methods": '["grd", "rrd"]', "seeds": "[0, 1]",
             "env_modules": '["my_envs"]'}


def read_manifest(folder: str | Path) -> dict | None:
    """``<folder>/sweep.json`` if it is a sweep's manifest, else None."""
    p = Path(folder) / MANIFEST
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("trials"), list):
        return None
    return data
