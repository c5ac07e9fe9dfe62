"""grd-viz dashboard: browse the learned causal graphs of every checkpoint in a folder.

Started by ``grd-viz dashboard [FOLDER]`` (default: the shipped models); the sidebar can switch to
a folder under FOLDER (any folder with ``--any-folder``). Pages: Runs, Graph, Masks, Rewards,
Dynamics, What if, Compare, Sweep, Training.
"""

from __future__ import annotations

import sys
from pathlib import Path

import streamlit as st

sys.path.insert(0, str(Path(__file__).resolve().parent))  # app/common.py for the views

st.set_page_config(page_title="grd-viz", page_icon=":material/hub:", layout="wide")
with st.spinner("Starting grd-viz (torch, MuJoCo) and reading the checkpoints: a few seconds the first time...",
                show_time=True):  # the first run imports torch: a visible wait, not a blank page
    import common  # noqa: E402

    from grd_viz.errors import GrdVizError  # noqa: E402

PAGES = [
    st.Page("views/runs.py", title="Runs", icon=":material/table_view:", default=True),
    st.Page("views/graph.py", title="Graph", icon=":material/hub:"),
    st.Page("views/masks.py", title="Masks", icon=":material/grid_on:"),
    st.Page("views/rewards.py", title="Rewards", icon=":material/show_chart:"),
    st.Page("views/dynamics.py", title="Dynamics", icon=":material/trending_flat:"),
    st.Page("views/whatif.py", title="What if", icon=":material/call_split:"),
    st.Page("views/compare.py", title="Compare", icon=":material/compare_arrows:"),
    st.Page("views/sweep.py", title="Sweep", icon=":material/stacked_line_chart:"),
    st.Page("views/training.py", title="Training", icon=":material/timeline:"),
]
nav = st.navigation(PAGES)

with st.sidebar:
    st.markdown("### grd-viz")
    st.text_input("Folder", value=str(common.folder()), key="folder",
                  help=f"searched recursively for checkpoints (*.pt); {common.root()} or a folder under it")
    problem = common.folder_problem(st.session_state["folder"]) if st.session_state.get("folder") else None
    if problem:
        st.warning(problem)
    root = common.folder()
    try:
        with st.spinner("Reading the checkpoints...", show_time=True):
            good = common.readable(root)
    except GrdVizError as e:
        good = None
        st.warning(f"{e}")
    if good:
        paths = [r["path"] for r in good]
        by_path = {r["path"]: r for r in good}
        # the choice lives under a plain key (widget state is dropped when a page switch reruns), and
        # in the URL (?ckpt=<path under the folder>) so that a reload or a shared link opens it again
        linked = st.query_params.get("ckpt")
        if "chosen" not in st.session_state and linked:
            if str(root / linked) in paths:
                st.session_state["chosen"] = str(root / linked)
            else:
                st.session_state["chosen"] = common.preferred(paths)
                st.session_state["link_missing"] = linked
        if st.session_state.get("chosen") not in paths:
            st.session_state["chosen"] = common.preferred(paths)
        if st.session_state.get("link_missing"):
            st.warning(f"The link names `{st.session_state['link_missing']}`, which is no readable checkpoint in "
                       f"this folder: showing `{common.relative(st.session_state['chosen'], root)}` instead.")

        def _choose():
            st.session_state["chosen"] = st.session_state["chosen_widget"]
            st.session_state.pop("link_missing", None)

        # the widget follows the one choice, whichever page made it (the Runs page has a picker too)
        st.session_state["chosen_widget"] = st.session_state["chosen"]
        st.selectbox("Checkpoint", paths, key="chosen_widget", on_change=_choose,
                     format_func=lambda p: common.label(by_path[p]))
        st.query_params["ckpt"] = common.relative(st.session_state["chosen"], root)
    elif good is not None:
        st.session_state.pop("chosen", None)
        st.caption("No readable checkpoint in this folder.")

nav.run()
