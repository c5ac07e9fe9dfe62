"""What every page shares: the folder, the chosen checkpoint, and cached reads through the
library (keyed on each file's path and modification time, so a rewritten checkpoint is re-read).
The app holds no model logic: it calls grd_viz and draws grd_viz's figures."""

from __future__ import annotations

import os
from pathlib import Path

import streamlit as st

from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store.shipped import DASHBOARD_ANY_FOLDER, DASHBOARD_ENV_MODULES, DASHBOARD_FOLDER
from grd_viz.view import catalog


def _trust_env_modules() -> None:
    from grd_viz.envs.make import trust_env_module

    for name in filter(None, os.environ.get(DASHBOARD_ENV_MODULES, "").split(",")):
        trust_env_module(name.strip())


_trust_env_modules()


def root() -> Path:
    """The folder the dashboard was started on."""
    return Path(os.environ.get(DASHBOARD_FOLDER) or "models")


def folder_problem(path: str | Path) -> str | None:
    """Why the sidebar may not open ``path``, or None: outside the start folder (unless the
    dashboard was started with --any-folder), or not a folder."""
    if os.environ.get(DASHBOARD_ANY_FOLDER) != "1" and not catalog.within(root(), path):
        return (f"{path} lies outside {root()}, the folder this dashboard was started on "
                f"(start it with --any-folder to browse others)")
    return None


def folder() -> Path:
    """The folder the sidebar shows: the start folder, or a folder under it the visitor typed."""
    typed = st.session_state.get("folder")
    if typed and folder_problem(typed) is None:
        return Path(typed)
    return root()


def mtime(path: str | Path) -> float:
    try:
        return Path(path).stat().st_mtime
    except OSError:
        return -1.0


@st.cache_data(show_spinner=False, max_entries=512)
def _row(path: str, modified: float) -> dict:
    return catalog.row_for(path).as_dict()


def rows(root: Path) -> list[dict]:
    """The Runs table: one dict per checkpoint file (cached per file)."""
    return [_row(str(p), mtime(p)) for p in catalog.find_checkpoints(root)]


@st.cache_resource(show_spinner=False, max_entries=32)
def _checkpoint(path: str, modified: float):
    return load_checkpoint(path)


def checkpoint(path: str | Path):
    """The loaded checkpoint (cached); a GrdVizError for an unreadable one."""
    return _checkpoint(str(path), mtime(path))


@st.cache_data(show_spinner=False, max_entries=64)
def _env_problem(env_id: str, kwargs_json: str) -> str | None:
    import json

    return catalog.env_problem(env_id, json.loads(kwargs_json))


def env_problem(ckpt) -> str | None:
    import json

    return _env_problem(ckpt.env.id, json.dumps(ckpt.env.kwargs, sort_keys=True))


def readable(root: Path) -> list[dict]:
    return [r for r in rows(root) if r["error"] is None]


def chosen() -> str | None:
    """The checkpoint chosen in the sidebar (it stays chosen across pages)."""
    return st.session_state.get("chosen")


def require_checkpoint():
    """The chosen checkpoint, loaded; or a friendly message and None."""
    path = chosen()
    if not path:
        st.info("No checkpoint chosen: pick one in the sidebar (the Runs page lists what this folder holds).")
        return None
    try:
        return checkpoint(path)
    except GrdVizError as e:
        st.error(f"This checkpoint cannot be read: {e}")
    except Exception as e:  # the loader's checks missed it: this page says so, the others stay up
        st.error(f"This checkpoint cannot be read: {type(e).__name__}: {e}")
    return None


def relative(path: str | Path, root: Path) -> str:
    """``path`` relative to the shown folder (where it lies under it)."""
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


def label(row: dict) -> str:
    path = Path(row["path"])
    return f"{path.parent.name}/{path.name} · {row['env']} · {row['method']} · step {row['steps']}"


def preferred(paths: list[str]) -> str:
    """The first choice: the shipped default model if it is in the list, else the first file."""
    from grd_viz.store.shipped import DEFAULT_MODELS

    for rel in DEFAULT_MODELS:
        for p in paths:
            if p.endswith(rel):
                return p
    return paths[0]


@st.cache_data(show_spinner="Rolling the policy out...", max_entries=32)
def _episode(path: str, modified: float, seed: int, max_steps: int):
    from grd_viz.view.rollout import episode

    return episode(checkpoint(path), seed, max_steps)


def episode(ckpt, seed: int, max_steps: int):
    """One deterministic episode of the checkpoint's policy (cached per file, seed and length)."""
    return _episode(str(ckpt.path), mtime(ckpt.path), seed, max_steps)


def episode_inputs(ckpt, key: str) -> tuple[int, int]:
    """The seed and episode length boxes of a page that rolls the policy out."""
    c1, c2 = st.columns(2)
    seed = int(c1.number_input("Seed", min_value=0, value=0, step=1, key=f"{key}_seed"))
    limit = ckpt.env.max_episode_steps or 1000
    length = int(c2.number_input("Episode length (steps)", min_value=1, max_value=int(limit),
                                 value=int(min(limit, 1000)), step=50, key=f"{key}_len"))
    return seed, length


@st.cache_resource(show_spinner=False, max_entries=16)
def _model(path: str, modified: float):
    from grd_viz.view.beliefs import LearnedModel

    return LearnedModel.of(checkpoint(path))


def learned_model(ckpt):
    """The checkpoint's reward and dynamics models under its greedy masks (cached); None, with a
    message, for a method that learns no graph, or an env this machine cannot make."""
    if ckpt.masks is None:
        st.info(f"Method '{ckpt.method}' learns no causal graph nor dynamics model: this page needs a GRD checkpoint.")
        return None
    problem = env_problem(ckpt)
    if problem:
        st.warning(f"Rollouts are disabled for this checkpoint: {problem}. Its graph and masks still show on "
                   "the Graph and Masks pages.")
        return None
    return _model(str(ckpt.path), mtime(ckpt.path))


def require_model():
    """The chosen checkpoint and its learned model; otherwise the page says why and stops."""
    ckpt = require_checkpoint()
    if ckpt is None:
        st.stop()
    model = learned_model(ckpt)
    if model is None:
        st.stop()
    return ckpt, model


# What the learned model believes about an episode, cached per (file, episode, horizon): a rollout
# of imagined states steps the model and the policy once per step, seconds on a long episode.
@st.cache_data(show_spinner="Predicting the next states...", max_entries=16)
def _beliefs(path: str, modified: float, seed: int, length: int):
    from grd_viz.view.beliefs import dynamics_summary

    ckpt = checkpoint(path)
    model, data = _model(path, modified), _episode(path, modified, seed, length)
    return model.predict(data.obs, data.action), dynamics_summary(model, data.obs, data.action, data.next_obs,
                                                                  ckpt.obs_labels)


def beliefs(ckpt, seed: int, length: int):
    """(the prediction of every next state, the fit per state dim) on the cached episode."""
    return _beliefs(str(ckpt.path), mtime(ckpt.path), seed, length)


@st.cache_data(show_spinner="Imagining the episode in segments...", max_entries=16)
def _segments(path: str, modified: float, seed: int, length: int, horizon: int):
    from grd_viz.view.beliefs import imagined_segments

    data = _episode(path, modified, seed, length)
    return imagined_segments(_model(path, modified), data.obs, horizon)[0]


def imagined(ckpt, seed: int, length: int, horizon: int):
    """The episode's states re-imagined every ``horizon`` steps (cached)."""
    return _segments(str(ckpt.path), mtime(ckpt.path), seed, length, horizon)


@st.cache_data(show_spinner="Imagining a rollout...", max_entries=32)
def _rollout(path: str, modified: float, seed: int, length: int, start: int, horizon: int):
    from grd_viz.view.beliefs import imagine

    data = _episode(path, modified, seed, length)
    model = _model(path, modified)
    return imagine(model, data.obs[start], horizon, start), model.reward(data.obs, data.action)


def imagined_rollout(ckpt, seed: int, length: int, start: int, horizon: int):
    """(an imagined rollout of ``horizon`` steps from the real state at ``start``, r~ on the real
    states), cached."""
    return _rollout(str(ckpt.path), mtime(ckpt.path), seed, length, start, horizon)
