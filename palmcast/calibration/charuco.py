"""The ChArUco calibration board: its definition, texture and detection.

Board frame (OpenCV's ChArUco convention): origin at the board's top-left
outer corner as drawn by ``generateImage``, x along the squares' columns, y
along their rows (down in the drawn image), z = x × y pointing *into* the
board (away from a viewer who reads it). Interior chessboard corners sit at
``(i·square, j·square, 0)`` for ``i = 1..nx−1``, ``j = 1..ny−1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from palmcast.calibration.errors import BoardDetectionError, CalibrationInputError
from palmcast.config import build

DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_100", "DICT_5X5_50", "DICT_5X5_100", "DICT_6X6_50")


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares`` (columns, rows), square and marker side in metres."""

    squares_x: int = 7
    squares_y: int = 5
    square: float = 0.04
    marker: float = 0.03
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (calibrate.board.)
        for name in ("squares_x", "squares_y"):
            if getattr(self, name) < 3:
                raise CalibrationInputError(f"{name}: {getattr(self, name)} squares; the board needs at least 3x3")
        if not 0.0 < self.marker < self.square:
            raise CalibrationInputError(f"marker: need 0 < marker ({self.marker}) < square ({self.square}) metres")
        if self.dictionary not in DICTIONARIES:
            raise CalibrationInputError(f"dictionary: {self.dictionary!r} is not one of {', '.join(DICTIONARIES)}")

    @property
    def size(self) -> tuple[float, float]:
        """Outer board size ``(width, height)`` in metres."""
        return self.squares_x * self.square, self.squares_y * self.square

    @property
    def num_corners(self) -> int:
        """Number of interior chessboard corners."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @classmethod
    def from_dict(cls, values: dict, where: str = "board") -> BoardSpec:
        """Build from a dict found at parameter path ``where`` (e.g. a stage's params); unknown keys are an error."""
        return build(cls, values, where, CalibrationInputError)

    def to_dict(self) -> dict:
        """Plain JSON types."""
        return {
            "squares_x": self.squares_x,
            "squares_y": self.squares_y,
            "square": self.square,
            "marker": self.marker,
            "dictionary": self.dictionary,
        }


class Detection(NamedTuple):
    """Board corners found in one image: ids (N,), board-frame points (N, 3), pixels (N, 2)."""

    ids: np.ndarray  # (N,) int32
    object_points: np.ndarray  # (N, 3) float32, board frame, metres
    image_points: np.ndarray  # (N, 2) float32, OpenCV pixels (centre of top-left pixel = 0, 0)


def make_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object for ``spec``."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard(
        (spec.squares_x, spec.squares_y), spec.square, spec.marker, dictionary
    )


def board_image(spec: BoardSpec, pixels_per_metre: float = 2000.0) -> np.ndarray:
    """The board drawn edge to edge (no margin): (H, W) uint8, H/W = board height/width."""
    width_m, height_m = spec.size
    size = (round(width_m * pixels_per_metre), round(height_m * pixels_per_metre))
    return make_board(spec).generateImage(size, marginSize=0, borderBits=1)


def board_corners_3d(spec: BoardSpec) -> np.ndarray:
    """The four outer corners in the board frame, (4, 3): TL, TR, BR, BL."""
    w, h = spec.size
    return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=np.float64)


class BoardDetector:
    """Finds ChArUco corners with ``CharucoDetector`` and matches them to the board."""

    def __init__(self, spec: BoardSpec, min_corners: int = 6) -> None:
        if min_corners < 4:
            raise CalibrationInputError(f"min_corners must be at least 4, got {min_corners}")
        self.spec = spec
        self.min_corners = min_corners
        self.board = make_board(spec)
        self._detector = cv2.aruco.CharucoDetector(self.board)

    def detect(self, image: np.ndarray) -> Detection | None:
        """Corners in a (H, W) gray or (H, W, 3) RGB uint8 image; None when too few."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        corners, ids, _, _ = self._detector.detectBoard(gray)
        if ids is None or len(ids) < self.min_corners:
            return None
        obj, img = self.board.matchImagePoints(corners, ids)
        return Detection(
            ids=ids.reshape(-1).astype(np.int32),
            object_points=obj.reshape(-1, 3).astype(np.float32),
            image_points=img.reshape(-1, 2).astype(np.float32),
        )

    def require(self, image: np.ndarray, what: str) -> Detection:
        """Like `detect`, but a missing board is an error naming ``what`` (e.g. a file)."""
        found = self.detect(image)
        if found is None:
            raise BoardDetectionError(
                f"{what}: fewer than {self.min_corners} ChArUco corners found "
                f"(board {self.spec.squares_x}x{self.spec.squares_y} {self.spec.dictionary}); "
                "is the whole board in view and in focus?"
            )
        return found
