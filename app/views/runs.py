"""Runs: every checkpoint in the folder, sortable; unreadable files with their reason."""

import common
import pandas as pd
import streamlit as st

from grd_viz.errors import GrdVizError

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
    df["path"] = [common.relative(p, root) for p in df["path"]]
    # the parents' count and names in one column, so that the table fits a 1500 px window
    df["reward_parents"] = [None if r["reward_parents"] is None else
                            f"{r['state_parents']} + {r['action_parents']}: {r['reward_parents']}" for r in good]
    df = df.drop(columns=["error", "modified", "state_parents", "action_parents"]).rename(columns={
        "path": "checkpoint", "final_return": "final eval return", "best_return": "best eval return",
        "reward_parents": "reward parents (state + action)", "written": "written (UTC)"})
    st.dataframe(df, hide_index=True, width="stretch", key="runs_table", column_config={
        "checkpoint": st.column_config.TextColumn(width="medium"),
        "seed": st.column_config.NumberColumn(width="small"),
        "steps": st.column_config.NumberColumn(width="small"),
        "final eval return": st.column_config.NumberColumn(format="%.1f", width="small"),
        "best eval return": st.column_config.NumberColumn(format="%.1f", width="small"),
        "reward parents (state + action)": st.column_config.TextColumn(width="large")})
    st.caption("Click a column header to sort.")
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
                    f"{row['action_parents']} action): {row['reward_parents'] or '-'}")
if bad:
    st.subheader("Unreadable files")
    st.dataframe(pd.DataFrame([{"file": common.relative(r["path"], root), "reason": r["error"]} for r in bad]),
                 hide_index=True,
                 width="stretch", key="bad_table")
