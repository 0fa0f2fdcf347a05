"""Short animated GIFs of trials for the report: the robot camera's view while the arm moves.

A `FrameRecorder` is handed to `execute_trajectory` as its ``on_step`` callback; it
renders the scene whenever simulated time passes the next frame time, downscaled, so
a clip costs a few dozen renders. GIF (Pillow, which matplotlib already brings)
rather than MP4 because Markdown viewers show GIFs inline; the frames are rendered
deterministically and encoded without timestamps, so a rerun writes the same bytes.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from palmcast.trials.errors import TrialsError


class FrameRecorder:
    """Collects frames of a `RobotScene` at ``fps`` of simulated time, scaled by ``scale``."""

    def __init__(self, scene, fps: float = 5.0, scale: float = 0.5) -> None:
        if fps <= 0 or not 0 < scale <= 1:
            raise TrialsError(f"movie.py: fps={fps} must be > 0 and scale={scale} in (0, 1]")
        self.scene, self.period, self.scale = scene, 1.0 / fps, scale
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


def write_gif(frames: list[np.ndarray], path: Path, fps: float = 5.0, caption: str = "") -> Path:
    """Frames (H, W, 3) uint8 RGB -> a looping GIF at ``path``; ``caption`` is drawn on every frame."""
    from PIL import Image

    if not frames:
        raise TrialsError(f"movie.py: no frames to write to {path}")
    imgs = []
    for f in frames:
        f = np.ascontiguousarray(f)
        if caption:
            f = f.copy()
            (tw, th), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.32, 1)
            cv2.rectangle(f, (0, 0), (tw + 5, th + 6), (255, 255, 255), -1)  # legible on the dark floor
            cv2.putText(f, caption, (3, th + 2), cv2.FONT_HERSHEY_SIMPLEX, 0.32, (20, 20, 20), 1, cv2.LINE_AA)
        imgs.append(Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
    path.parent.mkdir(parents=True, exist_ok=True)
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=round(1000 / fps), loop=0, optimize=False)
    return path
