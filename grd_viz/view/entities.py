"""The Rerun entity paths of a replay, each spelled once (``k``: the episode's index). The
blueprint's views, the logging and the tests that read a recording back all use these."""

from __future__ import annotations


def slug(text: str) -> str:
    """A label as one path segment."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


CAMERA = "camera"
SCENE = "scene"
GRAPH = "graph"            # the graph's structure (GraphNodes / GraphEdges)
GRAPH_VIEW = "graph_view"  # its drawing (Points2D, Arrows2D)
ABOUT = "about"
# the roots a view of the blueprint shows (one plot each, every episode's series in it)
REWARD, RETURN, PARENTS, ACTION, CONTRIBUTION = "reward", "return", "parents", "action", "contribution"
DYNAMICS, IMAGINATION, SUMMARY = "dynamics", "imagination/reward", "summary"
DYNAMICS_SUMMARY = f"{DYNAMICS}/summary"
CONTRIBUTION_RANKED = f"{CONTRIBUTION}/ranked"  # the contributions at the current step, ranked (a text)


def reward(k: int, series: str) -> str:
    """``grounded``, ``redistributed``, ``redistributed_<name>`` (a compared model) or ``edited``."""
    return f"{REWARD}/ep{k}/{series}"


def running_sum(k: int, series: str) -> str:
    """The running sum of a reward series; ``delayed``: the delayed return R at the last step."""
    return f"{RETURN}/ep{k}/{series}"


def parents_root(quantity: str) -> str:
    return f"{PARENTS}/{slug(quantity)}"


def parents(quantity: str, k: int) -> str:
    return f"{parents_root(quantity)}/ep{k}"


def action(k: int) -> str:
    return f"{ACTION}/ep{k}"


def contribution(k: int) -> str:
    return f"{CONTRIBUTION}/ep{k}"


def dynamics_root(label: str) -> str:
    return f"{DYNAMICS}/{slug(label)}"


def dynamics(label: str, k: int) -> str:
    return f"{dynamics_root(label)}/ep{k}"


def imagination(k: int) -> str:
    return f"{IMAGINATION}/ep{k}"


def summary(name: str) -> str:
    """``return``, ``redistributed_return``, ``corr``, ``mse``, ``text``, ``redistributed_edited``."""
    return f"{SUMMARY}/{name}"


def scene_body(name: str) -> str:
    return f"{SCENE}/{slug(name)}"
