"""User-facing errors: the CLI prints these as one line and exits non-zero, no traceback."""


class GrdVizError(Exception):
    """A mistake in what the user asked for (bad path, bad flag, unknown env, ...)."""


class CheckpointError(GrdVizError):
    """A file that cannot be used as a grd-viz checkpoint. The message names the file and why."""


class NoFramesError(GrdVizError):
    """The env renders no rgb frames (a non-MuJoCo env): a replay can go on without them."""
