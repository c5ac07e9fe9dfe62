"""Files: what training writes and how everything else reads it back, with no knowledge of what
the models mean (that is :mod:`grd_viz.learn.runstate`'s).

- ``checkpoint``  the checkpoint file: its format and digest, safe reading, the one migration of
                  older shapes, atomic saving.
- ``contents``    the checks of a checkpoint's content as data, before anything is built from it.
- ``runfolder``   a run's folder: its file names, no silent overwrite, one writer, buffer and
                  checkpoint written as one commit, the disk checked first.
- ``metrics``     metrics.jsonl, written whole line by line and read back skipping what is not a record.
- ``atomic``      atomic file writes, and outputs checked before any work.
- ``shipped``     the models that ship with grd-viz, where the dashboard app lives, what it is told.
"""
