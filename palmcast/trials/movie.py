"""Short animated GIFs of trials for the report: the robot camera's view while the arm moves.

A `FrameRecorder` is handed to `execute_trajectory` as its ``on_step`` callback; it
renders the scene whenever simulated time passes the next frame time (by default the
trials record one frame per control step: the simulation's own frame rate, so the
clip plays at real speed and shows every move). GIF (Pillow, which matplotlib already
brings) rather than MP4 because Markdown viewers show GIFs inline; frames are at
least `MIN_SIZE`, the caption sits on a band above the picture (never over it), and
the frames are rendered deterministically and encoded without timestamps, so a rerun
writes the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from palmcast.imaging.captions import with_caption
from palmcast.trials.errors import TrialsError

MIN_SIZE = (320, 240)  # (W, H): smaller camera images are enlarged by a whole factor


class FrameRecorder:
    """Collects frames of a `RobotScene` at ``fps`` of simulated time, scaled by ``scale``."""

    def __init__(self, scene, fps: float = 25.0, scale: float = 1.0) -> None:
        if fps <= 0 or not 0 < scale <= 1:
            raise TrialsError(f"movie.py: fps={fps} must be > 0 and scale={scale} in (0, 1]")
        self.scene, self.fps, self.period, self.scale = scene, float(fps), 1.0 / fps, scale
        self.frames: list[np.ndarray] = []
        self._next = float(scene.data.time)

    def __call__(self) -> None:
        """Render if simulated time has reached the next frame (called after every control step)."""
        if self.scene.data.time + 1e-9 < self._next:
            return
        rgb = self.scene.render_rgb()
        if self.scale != 1:
            h, w = rgb.shape[:2]
            rgb = cv2.resize(rgb, (round(w * self.scale), round(h * self.scale)), interpolation=cv2.INTER_AREA)
        self.frames.append(rgb)
        self._next += self.period


def enlarge(frame: np.ndarray, min_size: tuple[int, int] = MIN_SIZE) -> np.ndarray:
    """``frame`` scaled up by the smallest whole factor that makes it at least ``min_size``."""
    h, w = frame.shape[:2]
    f = max(1, math.ceil(min_size[0] / w), math.ceil(min_size[1] / h))
    return frame if f == 1 else cv2.resize(frame, (w * f, h * f), interpolation=cv2.INTER_NEAREST)


def write_gif(frames: list[np.ndarray], path: Path, fps: float = 25.0, caption: str = "") -> Path:
    """Frames (H, W, 3) uint8 RGB -> a looping GIF at ``path``, playing at ``fps`` (real speed
    when ``fps`` is the rate they were recorded at); ``caption`` on a band above every frame."""
    from PIL import Image

    if not frames:
        raise TrialsError(f"movie.py: no frames to write to {path}")
    if fps <= 0:
        raise TrialsError(f"movie.py: fps={fps} must be > 0")
    rgb = []
    for f in frames:
        f = enlarge(np.ascontiguousarray(f))
        rgb.append(with_caption(f, caption) if caption else f)
    # One palette for the whole clip (from its first and last frames): quantizing is then a
    # lookup, and frames differ only where the arm moved, so GIF stores just those pixels.
    sample = Image.fromarray(np.concatenate([rgb[0], rgb[-1]], axis=0))
    palette = sample.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    imgs = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in rgb]
    path.parent.mkdir(parents=True, exist_ok=True)
    # GIF delays are whole centiseconds
    delay = max(20, 10 * round(100 / fps))
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=delay, loop=0, optimize=False)
    return path
