"""The replay's blueprint: how the viewer lays its views out."""

from __future__ import annotations

import rerun.blueprint as rrb

from grd_viz.envs.labels import by_quantity
from grd_viz.learn.runstate import Checkpoint
from grd_viz.view import entities as E
from grd_viz.view.replay.options import ReplayOptions

DYNAMICS_PER_TAB = 6  # state dims per dynamics tab: six plots of an episode stay readable


def blueprint(ckpt: Checkpoint, opts: ReplayOptions, s_par: list[int]) -> rrb.Blueprint:
    """Tab 1: the frame (or the 3D scene) over the graph on the left; Figure A1 large (both rewards
    on one plot), the reward parents below it and the contributions ranked at the current step.
    With --dynamics, the dynamics model's fit and six state dims a tab (the reward parents first).
    Legends hidden but for the reward's, small in a corner (names show on hover). ``s_par``: the
    reward parents' state dims, plotted by physical quantity."""
    view = (rrb.Spatial3DView(name="Scene", origin=f"/{E.SCENE}") if opts.scene3d or not opts.render
            else rrb.Spatial2DView(name="Camera", origin=f"/{E.CAMERA}"))
    hidden = rrb.PlotLegend(visible=False)
    quantities = by_quantity(ckpt.obs_labels, s_par)  # one plot each: angles and velocities on one axis read flat
    reward = rrb.TimeSeriesView(name="Figure A1: grounded r_t vs redistributed r~_t", origin=f"/{E.REWARD}",
                                plot_legend=rrb.PlotLegend(corner="RightBottom"))
    parents = [rrb.TimeSeriesView(name=f"Reward parents: {q}", origin=f"/{E.parents_root(q)}", plot_legend=hidden)
               for q in quantities]
    tabs = rrb.Tabs(
        rrb.TextDocumentView(name="Contributions to r~ at this step, ranked", origin=f"/{E.CONTRIBUTION_RANKED}"),
        rrb.TimeSeriesView(name="Running sums and the delayed return", origin=f"/{E.RETURN}",
                           plot_legend=rrb.PlotLegend(corner="LeftTop")),
        rrb.TimeSeriesView(name="Contributions to r~ over the episode (gradient x input)",
                           origin=f"/{E.CONTRIBUTION}", contents=[f"/{E.CONTRIBUTION}/ep*"], plot_legend=hidden),
        rrb.TimeSeriesView(name="Actions", origin=f"/{E.ACTION}", plot_legend=hidden),
        rrb.TimeSeriesView(name="Episode summaries", origin=f"/{E.SUMMARY}"))
    left = [view]
    if ckpt.masks is not None:
        uncalibrated = ckpt.evidence is not None and not ckpt.evidence.calibrated
        left.append(rrb.Spatial2DView(name="Learned causal graph (the reward and its ancestors)"
                                      + (": its evidence NOT CALIBRATED on this run" if uncalibrated else ""),
                                      origin=f"/{E.GRAPH_VIEW}"))
    right = rrb.Vertical(reward, *parents, row_shares=[3.0] + [1.0] * len(parents)) if parents else reward
    # the frame and the graph down the whole left side (the graph's rows need the height for their
    # labels), Figure A1, the parents and the tabs on the right
    main = rrb.Horizontal(rrb.Vertical(*left, row_shares=[1.0, 1.9][:len(left)]),
                          rrb.Vertical(right, tabs, row_shares=[3.0, 1.3]), column_shares=[1.0, 1.6],
                          name="Rewards and frames")
    if ckpt.masks is None or not opts.dynamics:
        return rrb.Blueprint(main, collapse_panels=True)
    order = list(s_par) + [j for j in range(len(ckpt.obs_labels)) if j not in s_par]  # the reward parents first
    cells = [rrb.TimeSeriesView(name=ckpt.obs_labels[j], origin=f"/{E.dynamics_root(ckpt.obs_labels[j])}",
                                plot_legend=hidden) for j in order]
    if opts.imagine:
        cells.insert(0, rrb.TimeSeriesView(name="r~ on the real and the imagined states", origin=f"/{E.IMAGINATION}",
                                           plot_legend=rrb.PlotLegend(corner="LeftTop")))
    pages = [cells[k:k + DYNAMICS_PER_TAB] for k in range(0, len(cells), DYNAMICS_PER_TAB)]
    dyn_tabs = [rrb.Grid(*page, grid_columns=2, name=f"Dynamics {k * DYNAMICS_PER_TAB + 1}-"
                         f"{k * DYNAMICS_PER_TAB + len(page)}") for k, page in enumerate(pages)]
    dyn = rrb.Horizontal(rrb.TextDocumentView(name="Dynamics model: fit per state dim (black: actual, blue: "
                                              "predicted, faint: the ± 2 std band)", origin=f"/{E.DYNAMICS_SUMMARY}"),
                         rrb.Tabs(*dyn_tabs), column_shares=[1.0, 3.0],
                         name="Dynamics model: predicted vs actual next state")
    return rrb.Blueprint(rrb.Tabs(main, dyn, active_tab=opts.active_tab), collapse_panels=True)
