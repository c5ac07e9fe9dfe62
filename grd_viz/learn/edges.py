"""The reward edges of a run, one row each: what every view reads, and nothing else decides.

A reward edge is an input of r_t: a state dim (s->r) or an action (a->r). Its row holds what the
learned masks say of it (P(edge), and whether the greedy mask keeps it: the one place that decides
"kept") beside what the evidence says (:mod:`grd_viz.learn.evidence`: its state, the share of the
returns it alone explains with an interval, its p, and the group it was tested in). The CLI
(``info``, ``evidence``), the report, the dashboard's pages, the catalog, the sweep's results, the
DAG, the summary graph, Rerun and the exports all read these rows, so they cannot disagree.

:func:`evidence_note` writes the one sentence that explains the states, for every view that shows
them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from grd_viz.learn.evidence import SOURCES, STATE_WORDS, EdgeEvidence, Evidence
from grd_viz.model.causal import kept as kept_by_greedy

#: The masks of the reward edges, by kind of input.
MASK_OF = {"state": "s2r", "action": "a2r"}
KIND_OF = {v: k for k, v in MASK_OF.items()}


@dataclass(frozen=True)
class RewardEdge:
    """One reward edge: its input, what the learned masks say of it, and its evidence (None where
    none was taken)."""

    kind: str             # "state" or "action"
    index: int            # the dim of that kind
    label: str            # what the dim physically is ("rootx velocity")
    p_edge: float         # P(edge): a training quantity, not a confidence
    kept: bool            # the greedy mask keeps it (Eq. A14)
    evidence: EdgeEvidence | None = None

    @property
    def mask(self) -> str:
        return MASK_OF[self.kind]

    @property
    def state(self) -> str:
        """The evidence's state of the edge ("" where none was taken)."""
        return self.evidence.state if self.evidence is not None else ""

    @property
    def found(self) -> bool:
        """The evidence finds an effect (confirmed, in a confirmed group, or supported): a graph
        draws the edge even where the mask dropped it."""
        return self.state in FOUND

    def attributes(self) -> dict[str, Any]:
        """The evidence as a graph edge's (and an export's) attributes; empty without evidence."""
        e = self.evidence
        if e is None:
            return {}
        return {"evidence": e.state, "effect": e.effect, "effect_low": e.low, "effect_high": e.high, "p": e.p,
                "group": e.group, "group_evidence": e.group_state}

    def as_dict(self) -> dict[str, Any]:
        """The row as plain data (what ``grd-viz info --json`` and ``evidence --json`` print)."""
        return {"kind": self.kind, "index": self.index, "label": self.label, "mask": self.mask,
                "p_edge": self.p_edge, "kept": self.kept, **self.attributes()}


#: The states that say the data shows an effect: a graph draws such an edge even where the mask dropped it.
FOUND = ("confirmed", "in a confirmed group", "supported")


def reward_edges(obs_labels: Sequence[str], act_labels: Sequence[str], probs: dict[str, Any] | None,
                 greedy: dict[str,
                              Any] | None, evidence: Evidence | list[EdgeEvidence | None] | None) -> list[RewardEdge]:
    """Every reward edge, state dims then actions, from the masks' P(edge) and greedy values (each
    ``{"s2r": (d_s,), "a2r": (d_a,)}``) and the evidence (an :class:`Evidence`, or one entry per
    edge). A method without masks (``probs`` None) has no reward edges."""
    if probs is None or greedy is None:
        return []
    if isinstance(evidence, Evidence):
        evidence = list(evidence.edges)
    rows = []
    for kind, labels in (("state", obs_labels), ("action", act_labels)):
        mask = MASK_OF[kind]
        p, keep = np.asarray(probs[mask], dtype=np.float64), kept_by_greedy(greedy[mask])
        for i, label in enumerate(labels):
            ev = evidence[len(rows)] if evidence is not None else None
            rows.append(RewardEdge(kind, i, label, float(p[i]), bool(keep[i]), ev))
    return rows


def parents(edges: list[RewardEdge], kind: str) -> list[RewardEdge]:
    """The edges of one kind the greedy mask keeps: the reward's parents in the learned graph."""
    return [e for e in edges if e.kind == kind and e.kept]


def _fmt(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2e}"


#: The states in the order a legend lists them.
LEGEND_ORDER = ("confirmed", "in a confirmed group", "supported", "undecided", "negligible")


def states_legend(markdown: bool = True) -> str:
    """What each state means, in one sentence (its state names in bold for ``markdown``)."""
    b = "**" if markdown else ""
    return "States: " + "; ".join(f"{b}{s}{b}: {STATE_WORDS[s]}" for s in LEGEND_ORDER) + "."


def group_words(gid: str, members: list[str], shown: int | None = None) -> str:
    """'group g2, confirmed together (...): a, b' for every view that names a confirmed group;
    ``shown`` members at most, and how many more."""
    more = f" and {len(members) - shown} more" if shown is not None and len(members) > shown else ""
    return (f"group {gid}, confirmed together (the data cannot tell its members apart): "
            f"{', '.join(members[:shown])}{more}")


def groups_note(ev: Evidence) -> str:
    """The confirmed groups that hold an edge not confirmed alone, each named with its members
    ('' where none does)."""
    held = {e.group for e in ev.edges if e.state == "in a confirmed group"}
    words = [group_words(g.id, g.members) for g in ev.groups if g.id in held]
    return " ".join(f"{w[0].upper()}{w[1:]}." for w in words)


def evidence_note(ev: Evidence, legend: bool = False) -> str:
    """The one sentence that says what the evidence was taken on, what its effect and floor are
    and whether the run is calibrated, for every view that shows it; ``legend`` adds what each
    state means (:func:`states_legend`)."""
    note = (f"Tested on {ev.episodes} episodes {SOURCES[ev.source]} at step {ev.step}, each edge against all the "
            f"others. Effect: the share of the returns' variance the edge's own variation explains, with a 95% "
            f"interval from the same test as p. Detection floor {_fmt(ev.floor)} (the share this run detects 4 "
            f"times in 5). {ev.calibration_note()}")
    below = ev.floor_note()
    note += (" " + below) if below else ""
    return note + (" " + states_legend() if legend else "")
