"""Viewing: the learned graph, the figures, rollouts, and Rerun. No streamlit here.

- ``graph``      the causal graph as networkx data (unrolled, summary, diff) and its exports.
- ``figures``    plotly figures: the DAG, mask heatmaps, P(edge) over training, Figure A1.
- ``rollout``    rolling a policy out for the viewers: rewards, parents, attributions, frames.
- ``sinks``      the Rerun sinks as CLI flags (no rerun import).
- ``rerun_io``   opening a Rerun sink; the graph as Rerun archetypes.
- ``replay``     ``grd-viz replay``: an episode streamed to Rerun.
- ``live``       live training plots in Rerun.
"""
