"""Labels preview: contact sheets of clips with their labelled palm track drawn on the frames,
so a user checks the labels by looking.

One row per clip under a band naming it (clip id, split, task), one tile per frame
(o_1 .. o_T), each captioned with k and whether the hand was detected or interpolated:

- frame 1: the whole labelled palm track h_1..h_T (x, y are normalised in frame-1
  coordinates, docs/formats.md), a line from green (h_1) through to red (h_T), a dot per step;
- every frame k: the detected hands' FrankMocap boxes in that frame's own coordinates
  (``hand_boxes.npy``: white for the labelled hand's side, grey for the other), and the
  label's step k as a ring when the camera did not move much (it is in frame-1 coordinates).

PNG via OpenCV: the bytes depend only on the pixels (byte-stable).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from palmcast.imaging.captions import with_caption

__all__ = ["draw_clip_row", "write_sheets"]


def _px(xy: np.ndarray, w: int, h: int) -> tuple[int, int]:
    x, y = np.nan_to_num(np.asarray(xy, float), nan=-1.0).clip(-4, 4)
    return int(round(x * w)), int(round(y * h))


def _step_colour(k: int, t: int) -> tuple[int, int, int]:
    """BGR from green (first step) to red (last)."""
    a = k / max(1, t - 1)
    return (40, int(round(200 * (1 - a) + 40 * a)), int(round(40 * (1 - a) + 230 * a)))


def draw_clip_row(frames: Sequence[np.ndarray], traj: np.ndarray, valid: np.ndarray, boxes: np.ndarray,
                  title: str, tile_width: int = 160) -> np.ndarray:
    """One clip as a row of captioned tiles (BGR uint8). ``frames``: T BGR images;
    ``traj`` (T, 8); ``valid`` (T,); ``boxes`` (T, 2, 8) (right, left: box x, y, w, h, wrist, knuckle)."""
    tiles = []
    t = len(frames)
    for k, f in enumerate(frames):
        h0, w0 = f.shape[:2]
        scale = tile_width / w0
        img = cv2.resize(f, (tile_width, max(1, round(h0 * scale))), interpolation=cv2.INTER_AREA)
        h, w = img.shape[:2]
        for side in range(boxes.shape[1]):
            b = boxes[k, side]
            if np.isfinite(b[:4]).all():
                x0, y0 = _px(b[0:2], w, h)
                x1, y1 = _px(b[0:2] + b[2:4], w, h)
                cv2.rectangle(img, (x0, y0), (x1, y1), (235, 235, 235) if side == 0 else (140, 140, 140), 1)
        if k == 0:
            pts = [_px(traj[j, :2], w, h) for j in range(t)]
            for j in range(t - 1):
                cv2.line(img, pts[j], pts[j + 1], _step_colour(j, t), 2, cv2.LINE_AA)
            for j, p in enumerate(pts):
                cv2.circle(img, p, 3, _step_colour(j, t), -1 if valid[j] else 1, cv2.LINE_AA)
        else:
            cv2.circle(img, _px(traj[k, :2], w, h), 5, _step_colour(k, t), 1, cv2.LINE_AA)
        state = "detected" if valid[k] else "interpolated"
        tiles.append(with_caption(img, f"o{k + 1} {state}"))
    height = max(x.shape[0] for x in tiles)
    tiles = [np.pad(x, ((0, height - x.shape[0]), (0, 0), (0, 0))) for x in tiles]
    row = np.concatenate([np.pad(x, ((0, 0), (0, 2), (0, 0)), constant_values=255) for x in tiles], axis=1)
    return with_caption(row, title)  # the clip's name on a band above its row


def write_sheets(rows: Sequence[Mapping[str, str]], clips_dir: Path, traj: np.ndarray, valid: np.ndarray,
                 boxes: np.ndarray, out: Path, clips: int = 8, per_sheet: int = 4, tile_width: int = 160) -> list[Path]:
    """Sheets ``labels_<i>.png`` of the first ``clips`` labelled clips (``rows``: labels' clips.csv
    rows, in the order of ``traj``), ``per_sheet`` clips each; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    pick = list(range(min(clips, len(rows))))
    paths = []
    for s in range(0, len(pick), per_sheet):
        strips = []
        for i in pick[s:s + per_sheet]:
            r = rows[i]
            frames = []
            for rel in r["frames"].split(";"):
                img = cv2.imread(str(clips_dir / rel), cv2.IMREAD_COLOR)
                if img is None:
                    raise OSError(f"{clips_dir / rel}: clip frame cannot be read")
                frames.append(img)
            title = f"{r['clip_id']} {r.get('split', '')} {r.get('verb', '')} {r.get('noun', '')}".strip()
            strips.append(draw_clip_row(frames, traj[i], valid[i], boxes[i], title, tile_width))
        width = max(x.shape[1] for x in strips)
        sheet = np.concatenate([np.pad(x, ((0, 4), (0, width - x.shape[1]), (0, 0)), constant_values=255)
                                for x in strips], axis=0)
        p = out / f"labels_{s // per_sheet}.png"
        if not cv2.imwrite(str(p), sheet):
            raise OSError(f"{p}: could not write the labels preview")
        paths.append(p)
    return paths
