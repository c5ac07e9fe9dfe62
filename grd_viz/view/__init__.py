"""Viewing: the learned graph, the figures, rollouts, reports and Rerun. No streamlit here.

- ``graph``        the causal graph as networkx data (unrolled, summary, diff) and its exports.
- ``style``        every colour, width and state style, for plotly, Rerun, the video and the report.
- ``figures``      plotly figures, a module each: the DAG, the summary graph, the masks, Figure A1, ...
- ``curves``       training curves from metrics.jsonl (the Training page, the report).
- ``rollout``      rolling a policy out for the viewers: rewards, parents, attributions, frames.
- ``beliefs``      what the learned model believes: its predictions, imagined rollouts, interventions.
- ``catalog``      a folder of runs as data (what the dashboard lists).
- ``report``       ``grd-viz report``: a run as one offline HTML file.
- ``video``        ``grd-viz replay --video``: the frames with the rewards under them.
- ``tensorboard``  TensorBoard event files of a run.
- ``sinks``        the Rerun sinks as CLI flags (no rerun import).
- ``entities``     the Rerun entity paths.
- ``rerun_io``     opening a Rerun sink; the graph as Rerun archetypes.
- ``replay``       ``grd-viz replay``: episodes streamed to Rerun.
- ``live``         live training plots in Rerun.
"""

import os as _os

# Rerun's Rust side reads its log level when rerun is imported, and logs gRPC retries to stderr;
# grd-viz reports a lost viewer once, itself. Set here, before any module of this package imports rerun.
_os.environ.setdefault("RUST_LOG", "error,re_grpc_client=off,re_sdk=off")
