"""Plotly figures, one module for each thing drawn. No streamlit, no rerun; every colour and width
comes from :mod:`grd_viz.view.style`.

- ``dag``       the time-unrolled DAG of the learned graph.
- ``summary``   the summary graph: one node per variable, arcs by lag (tigramite's way).
- ``masks``     the masks as heatmaps, P(edge) and the evidence over training, the diff of two graphs.
- ``rewards``   Figure A1 (redistributed against grounded reward) and what an intervention does to r~.
- ``dynamics``  the dynamics model's predictions and imagined rollouts.
- ``sweeps``    a sweep's curves and how often each edge is kept across seeds.
- ``static``    PNG / SVG / PDF export through kaleido.
"""
