"""Captions outside the picture: a dark band above an image with light text, readable on any
frame (white text on a light kitchen table was not) and never covering what the image shows."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["BAND_COLOUR", "TEXT_COLOUR", "with_caption"]

BAND_COLOUR = (32, 32, 32)  # same in RGB and BGR
TEXT_COLOUR = (245, 245, 245)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def with_caption(img: np.ndarray, text: str, min_width: int = 0) -> np.ndarray:
    """``img`` (H, W, 3) uint8 under a band holding ``text`` (scaled to fit the width); the image
    is padded on the right with the band colour when ``min_width`` is wider. Returns a new array
    (H + band, max(W, min_width), 3); the image's pixels are unchanged."""
    h, w = img.shape[:2]
    width = max(w, min_width)
    scale = max(0.3, min(0.6, width / 640))
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    while tw > width - 8 and scale > 0.25:  # long captions shrink rather than run off the edge
        scale *= 0.9
        (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    band = th + base + 8
    out = np.empty((h + band, width, 3), np.uint8)
    out[:] = BAND_COLOUR
    out[band:, :w] = img
    cv2.putText(out, text, (4, 4 + th), FONT, scale, TEXT_COLOUR, 1, cv2.LINE_AA)
    return out
