"""What a replay does, as one dataclass: the source of ``grd-viz replay``'s defaults (its flags
read them from here) and of :class:`grd_viz.view.replay.run.Replay`'s. No rerun import, so the
command line can build its parser without it."""

from __future__ import annotations

from dataclasses import dataclass

from grd_viz.errors import GrdVizError


@dataclass
class ReplayOptions:
    episodes: int = 1
    seed: int = 0             # episode k resets with seed + k
    width: int = 320
    height: int = 240
    render_every: int = 1     # render every K-th step
    render: bool = True
    scene3d: bool = False
    max_steps: int = 0        # 0: the env's episode limit
    progress: bool = False    # a progress bar on stderr (the command line turns it on)
    contributions: bool = True
    jpeg_quality: int = 22    # MuJoCo frames (a checkered floor) stay clear at a small size
    env_id: str | None = None  # replay on another env id (checked against the checkpoint's spaces)
    dynamics: bool = False    # log phi_dyn's predictions (GRD checkpoints; --dynamics)
    imagine: int = 25         # H of the imagined rollouts with dynamics (0: none)
    edits: object | None = None  # grd_viz.view.beliefs.Edits: interventions on the learned model
    active_tab: int | None = None  # the blueprint's tab shown first (None: Rerun's default, the first)
    video: str | None = None  # also write the episodes as an .mp4, the rewards drawn under each frame

    def check(self) -> None:
        for name, top in (("episodes", 10_000), ("width", 4096), ("height", 4096), ("render_every", 10**9)):
            if not 1 <= getattr(self, name) <= top:
                raise GrdVizError(f"--{name.replace('_', '-')} must be in 1..{top} (got {getattr(self, name)})")
        if self.max_steps < 0:
            raise GrdVizError(f"--max-steps must be >= 0 (got {self.max_steps})")
        if not 0 <= self.imagine <= 10_000:
            raise GrdVizError(f"--imagine must be in 0..10000 (got {self.imagine})")
        if not 1 <= self.jpeg_quality <= 100:
            raise GrdVizError(f"--jpeg-quality must be in 1..100 (got {self.jpeg_quality})")
        if self.video is not None:
            if not self.video.lower().endswith(".mp4"):
                raise GrdVizError(f"--video {self.video}: write a .mp4 file")
            if not self.render or self.scene3d:
                raise GrdVizError("--video needs rendered frames: leave out --no-render and --scene3d")

    def frames_asked(self) -> bool:
        """Whether frames were asked for by changing how they render (then an env without frames
        is an error, not a replay of rewards alone)."""
        d = ReplayOptions()
        return (self.render_every, self.width, self.height) != (d.render_every, d.width, d.height)
