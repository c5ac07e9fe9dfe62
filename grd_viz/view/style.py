"""How grd-viz draws: every colour, width and state style, read by the plotly figures, Rerun, the
video and the report alike, so one edge or one curve looks the same wherever it is shown.

Colours are written once, as hex; :func:`rgb` gives the (r, g, b) tuples Rerun and Pillow take.
"""

from __future__ import annotations

#: The nodes of a graph, by kind: plotly marker symbol and colour.
KIND_STYLE = {
    "state": dict(symbol="circle", color="#4C78A8"),
    "action": dict(symbol="square", color="#54A24B"),
    "reward": dict(symbol="diamond", color="#E45756"),
    "return": dict(symbol="star", color="#B279A2"),
}
#: The outline of a reward parent, and of a dim in the policy state c^{s->pi}.
REWARD_PARENT_COLOR, COMPACT_COLOR = "#F58518", "#000000"
#: Edges: into the next state (lagged, grey) and into the reward (within the step, red), with an alpha.
LAGGED_COLOR, WITHIN_COLOR = "rgba(60,60,60,{a})", "rgba(228,87,86,{a})"
#: A dynamics edge where the background is dark (Rerun's viewer).
DYNAMICS_EDGE = "#A5A5A5"

#: The curves of an episode: grounded r_t (blue) and GRD's r~_t (red), as in the paper's Figure A1, an edited
#: model's r~_t, the video's cursor.
GROUNDED, REDISTRIBUTED, EDITED, CURSOR = "#1F77B4", "#E45756", "#F58518", "#282828"
#: What the model believes: actual states black dots, the prediction a blue line in its light band.
DYN_COLORS = {"actual": "#111111", "predicted": "#1F77B4", "band": "rgba(31,119,180,0.15)", "imagined": EDITED,
              "edited": REDISTRIBUTED}
#: Runs and groups, in order (training curves, sweep groups).
PALETTE = ("#4C78A8", "#E45756", "#54A24B", "#B279A2", "#F58518", "#72B7B2", "#9D755D", "#FF9DA6")
SWEEP_COLORS = ("#E45756", "#4C78A8", "#F58518", "#72B7B2", "#54A24B", "#B279A2", "#9D9D9D", "#EECA3B")
#: A graph diff: gained edges, lost edges, the rest.
GAINED, LOST, UNCHANGED = "#54A24B", "#E45756", "#9D9D9D"
#: P(edge): from transparent (the page's own background shows, light or dark) to deep blue.
PROB_SCALE = [[0.0, "rgba(76,120,168,0.04)"], [0.5, "rgba(66,146,198,0.6)"], [1.0, "rgb(8,48,107)"]]


def edge_width(p: float) -> float:
    """The width of an edge drawn by P(edge)."""
    return 0.5 + 3.5 * p


def edge_opacity(p: float) -> float:
    """The opacity of an edge drawn by P(edge)."""
    return 0.25 + 0.75 * p


#: A reward edge with evidence, by its state: (width, opacity); its colour in the report and the
#: evidence-over-training heatmap; its words in a legend. A reward edge without evidence, and every
#: dynamics edge, is drawn by P(edge).
EVIDENCE_STYLE = {"confirmed": (3.6, 1.0), "in a confirmed group": (2.6, 0.9), "supported": (1.8, 0.85),
                  "undecided": (1.2, 0.35), "negligible": (0.9, 0.15)}
EVIDENCE_COLORS = {"negligible": "#E6E6E6", "undecided": "#A9A9A9", "supported": "#E8836C", "confirmed": "#B2182B",
                   "in a confirmed group": "#D6604D"}
#: Its colour as text on white (the report's tables): the heatmap's, darker where that is too light to read.
EVIDENCE_TEXT_COLORS = {**EVIDENCE_COLORS, "negligible": "#999999", "undecided": "#555555"}
EVIDENCE_WORDS = {"confirmed": "confirmed", "in a confirmed group": "in a confirmed group",
                  "supported": "supported (p < 0.05, uncorrected)", "undecided": "undecided: the data cannot tell",
                  "negligible": "negligible: below what the run can see"}


def edge_look(d: dict) -> tuple[float, float]:
    """(width, opacity) of a drawn edge: by its evidence where it has one, else by P(edge)."""
    if "evidence" in d:
        return EVIDENCE_STYLE[d["evidence"]]
    return edge_width(d["prob"]), edge_opacity(d["prob"])


def rgb(color: str) -> tuple[int, int, int]:
    """'#E45756' -> (228, 87, 86)."""
    h = color.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def rgba(color: str, alpha: float) -> str:
    """'#E45756', 0.15 -> 'rgba(228,87,86,0.15)'."""
    r, g, b = rgb(color)
    return f"rgba({r},{g},{b},{alpha})"
