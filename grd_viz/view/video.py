"""An episode as a video: each rendered frame with the grounded reward r_t and the redistributed
r~_t of the whole episode drawn under it, a cursor at the frame's step (``grd-viz replay
--video out.mp4``). Written with imageio's ffmpeg plugin; drawn with Pillow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from grd_viz.errors import GrdVizError
from grd_viz.view import style
from grd_viz.view.style import rgb

GROUNDED, REDISTRIBUTED, CURSOR = rgb(style.GROUNDED), rgb(style.REDISTRIBUTED), rgb(style.CURSOR)
VIDEO_FORMATS = (".mp4",)


def strip_height(width: int) -> int:
    return max(96, int(0.4 * width)) // 16 * 16


def _polyline(draw, ys: np.ndarray, lo: float, hi: float, box: tuple[int, int, int, int], color) -> None:
    x0, y0, x1, y1 = box
    n = len(ys)
    if n < 2:
        return
    xs = x0 + (x1 - x0) * np.arange(n) / (n - 1)
    yy = y1 - (y1 - y0) * (ys - lo) / max(hi - lo, 1e-12)
    draw.line(list(zip(xs.tolist(), yy.tolist())), fill=color, width=2)


def compose(frame: np.ndarray, t: int, grounded: np.ndarray, redistributed: np.ndarray | None) -> np.ndarray:
    """The frame above a strip of the episode's two rewards, the step ``t`` marked."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    font = ImageFont.load_default(size=max(11, w // 26))
    sh = strip_height(w)
    img = Image.new("RGB", (w, h + sh), "white")
    img.paste(Image.fromarray(np.ascontiguousarray(frame)), (0, 0))
    draw = ImageDraw.Draw(img)
    series = [grounded] + ([redistributed] if redistributed is not None else [])
    lo = float(min(s.min() for s in series))
    hi = float(max(s.max() for s in series))
    box = (6, h + 22, w - 6, h + sh - 6)
    draw.rectangle(box, outline=(220, 220, 220))
    _polyline(draw, grounded, lo, hi, box, GROUNDED)
    if redistributed is not None:
        _polyline(draw, redistributed, lo, hi, box, REDISTRIBUTED)
    n = len(grounded)
    x = box[0] + (box[2] - box[0]) * t / max(n - 1, 1)
    draw.line([(x, box[1]), (x, box[3])], fill=CURSOR, width=1)
    text = f"t={t}  r={grounded[t]:.2f}" + (f"  r~={redistributed[t]:.2f}" if redistributed is not None else "")
    draw.text((6, h + 3), text, fill=CURSOR, font=font)
    right = w - 6
    for name, color in ([("r~", REDISTRIBUTED)] if redistributed is not None else []) + [("r", GROUNDED)]:
        right -= int(draw.textlength(name, font=font))
        draw.text((right, h + 3), name, fill=color, font=font)
        right -= 10
    return np.asarray(img)


class VideoWriter:
    """Episodes appended one after another to one .mp4."""

    def __init__(self, path: str | Path, fps: float):
        path = Path(path)
        if path.suffix.lower() not in VIDEO_FORMATS:
            raise GrdVizError(f"--video {path}: write a .mp4 file")
        try:
            import imageio.v2 as imageio

            self.w = imageio.get_writer(str(path), fps=max(1.0, float(fps)), codec="libx264", quality=7,
                                        macro_block_size=16, ffmpeg_log_level="error")
        except ImportError as e:
            raise GrdVizError(f"--video needs imageio's ffmpeg plugin: pip install imageio-ffmpeg ({e})") from None
        self.path, self.frames = path, 0

    def episode(self, frames: list[tuple[int, np.ndarray]], grounded: np.ndarray,
                redistributed: np.ndarray | None) -> None:
        """Append an episode: ``frames`` as (step, frame) pairs, the rewards of all its steps."""
        for t, frame in frames:
            self.w.append_data(compose(frame, t, np.asarray(grounded, np.float64),
                                       None if redistributed is None else np.asarray(redistributed, np.float64)))
            self.frames += 1

    def close(self) -> None:
        self.w.close()
