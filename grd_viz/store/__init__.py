"""Checkpoints and run folders: what training writes and how everything else reads it back.

- ``checkpoint``  the checkpoint format: the payload, atomic save, safe and validated load.
- ``runfolder``   a run's folder: no silent overwrite, one writer, buffer and checkpoint as one commit.
- ``metrics``     reading metrics.jsonl, skipping what is not a record.
- ``atomic``      atomic file writes.
- ``catalog``     a folder of runs as data (what the dashboard lists).
- ``shipped``     the models that ship with grd-viz, and where the app lives.
"""
