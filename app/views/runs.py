"""Runs: every checkpoint in the folder, sortable; unreadable files with their reason."""

import common
import pandas as pd
import streamlit as st

from grd_viz.errors import GrdVizError


def _short(run: str, width: int = 26) -> str:
    """A long run path cut in the middle, so the column keeps what tells runs apart: the folder it
    lies in and the end of its name (a sweep's grid point and seed); the checkpoint column has it whole."""
    if len(run) <= width or ("/" not in run and len(run) <= width + 4):
        return run
    head = run.split("/")[0] + "/" if "/" in run else ""
    tail = width - len(head) - 1
    return head + "\u2026" + run[-tail:] if tail > 8 else run[: width - 1 - 12] + "\u2026" + run[-12:]


st.title("Runs")
root = common.folder()
try:
    with st.spinner(f"Reading the checkpoints in {root}...", show_time=True):
        rows = common.rows(root)
except GrdVizError as e:
    st.warning(f"{e}. Choose another folder in the sidebar, or train a model with `grd-viz train`.")
    st.stop()
if not rows:
    st.info(f"No checkpoints (*.pt) in {root}. Train one with `grd-viz train --out {root}/my-run`.")
    st.stop()
good = [r for r in rows if r["error"] is None]
bad = [r for r in rows if r["error"] is not None]
st.caption(f"{len(good)} checkpoint(s) in `{root}`" + (f", {len(bad)} unreadable" if bad else ""))
if good:
    df = pd.DataFrame(good)
    rel = [common.relative(p, root) for p in df["path"]]
    # the run (its folder) first and pinned, then what a reader compares; every header short enough to
    # read whole in a narrow window, which scrolls sideways for the rest
    df.insert(0, "run", [_short(r.removesuffix("/checkpoint.pt")) for r in rel])
    df["checkpoint"] = rel
    df["parents"] = [None if r["reward_parents"] is None else f"{r['state_parents']} + {r['action_parents']}"
                     for r in good]
    df = df.drop(columns=["path", "error", "modified", "state_parents", "action_parents", "reward_parents",
                          "evidence"]).rename(
        columns={"final_return": "return", "best_return": "best", "written": "written (UTC)"})
    df = df[["run", "method", "steps", "return", "parents", "confirmed", "calibrated", "env", "seed", "best",
             "written (UTC)", "checkpoint"]]
    st.dataframe(df, hide_index=True, width="stretch", key="runs_table", column_config={
        "run": st.column_config.TextColumn(pinned=True, width="medium", help="the checkpoint's folder"),
        "confirmed": st.column_config.NumberColumn(width="small", help="reward edges its stored evidence confirms, "
                                                   "alone or in a confirmed group (empty: no evidence stored)"),
        "calibrated": st.column_config.TextColumn(width="small", help="whether its evidence is calibrated: NO where "
                                                  "its structured placebos pass p < 0.05 more often than 0.1"),
        "steps": st.column_config.NumberColumn(width="small"),
        "return": st.column_config.NumberColumn(format="%.1f", width="small", help="the last evaluation's return"),
        "best": st.column_config.NumberColumn(format="%.1f", width="small", help="the best evaluation's return"),
        "parents": st.column_config.TextColumn(width="small", help="reward parents kept by the learned masks: "
                                               "state dims + actions (their names below)"),
        "seed": st.column_config.NumberColumn(width="small")})
    st.caption("Click a column header to sort; in a narrow window the table scrolls sideways.")
    paths = [r["path"] for r in good]
    by_path = {r["path"]: r for r in good}
    current = st.session_state.get("chosen")

    def _open():
        st.session_state["chosen"] = st.session_state["runs_choice"]
        st.session_state.pop("link_missing", None)

    st.selectbox("Open checkpoint (it stays chosen on every page, like the sidebar's)", paths,
                 index=paths.index(current) if current in paths else 0, key="runs_choice", on_change=_open,
                 format_func=lambda p: common.label(by_path[p]))
    row = by_path.get(st.session_state.get("chosen")) or by_path[paths[0]]
    if row["reward_parents"] is not None:  # in full: a table cell cuts a long list
        st.markdown(f"**Reward parents** of `{common.relative(row['path'], root)}` ({row['state_parents']} state, "
                    f"{row['action_parents']} action), kept by the learned masks: {row['reward_parents'] or '-'}")
        if row["evidence"] is not None:
            st.markdown("**Their evidence** on the run's episodes (the Graph page has each edge's effect): "
                        + "; ".join(f"*{state}*: {', '.join(labels)}" for state, labels in row["evidence"].items()
                                    if labels))
        else:
            st.caption("No evidence stored: `grd-viz evidence RUN --save` takes it on the run's buffer.")
if bad:
    st.subheader("Unreadable files")
    st.dataframe(pd.DataFrame([{"file": common.relative(r["path"], root), "reason": r["error"]} for r in bad]),
                 hide_index=True,
                 width="stretch", key="bad_table")
