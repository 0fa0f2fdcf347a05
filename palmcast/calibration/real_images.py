"""A real camera's capture, read from a folder (and written to one, in the same layout).

Layout (``board_poses.json`` may also be given as its own path)::

    <folder>/
      intrinsics/*.png|jpg    the board anywhere in view, at varied distances and tilts
      known/*.png|jpg         the board at known poses in the robot base frame
      board_poses.json        {"poses": {"<file in known/>": 4x4 T_base_board, ...},
                               "board": {...} (optional, BoardSpec fields),
                               "table_height": 0.0 (optional, metres, base frame)}
      table/depth.npy         optional: (H, W) metric z-depth aligned with the images
      table/mask.png          with depth: nonzero where the table is

``T_base_board`` maps board-frame points (OpenCV ChArUco frame: origin at the
drawn top-left corner, x along columns, y along rows, z into the board) to the
robot base frame, in metres. The same `procedure.calibrate` runs on it.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from palmcast.calibration.charuco import BoardSpec
from palmcast.calibration.errors import CalibrationInputError
from palmcast.calibration.gate import GateResult, Thresholds, evaluate
from palmcast.calibration.procedure import (
    BoardCapture,
    Calibration,
    KnownBoardView,
    Settings,
    TableView,
    calibrate,
)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
POSES_FILE = "board_poses.json"


def _read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise CalibrationInputError(f"{path}: unreadable image (valid: {', '.join(IMAGE_SUFFIXES)})")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)  # (H, W, 3)


def _images_in(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise CalibrationInputError(f"{folder}: folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CalibrationInputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return files


def _read_poses(path: Path) -> dict:
    if not path.is_file():
        raise CalibrationInputError(f"{path}: board pose file not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationInputError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict) or not isinstance(data.get("poses"), dict):
        raise CalibrationInputError(f'{path}: need an object with "poses": {{file name: 4x4 matrix}}')
    return data


def _pose_matrix(value: object, where: str) -> np.ndarray:
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        T = np.zeros(0)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CalibrationInputError(f"{where}: pose must be a 4x4 matrix of numbers")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0 \
            or not np.allclose(T[3], [0, 0, 0, 1]):
        raise CalibrationInputError(f"{where}: pose is not a rigid transform (rotation, then 0 0 0 1)")
    return T


def read_board_spec(folder: Path, poses_file: Path | None = None) -> BoardSpec:
    """The board named in the pose file, or the default board."""
    if not Path(folder).is_dir():
        raise CalibrationInputError(f"{folder}: calibration image folder not found")
    data = _read_poses(Path(poses_file) if poses_file else Path(folder) / POSES_FILE)
    return BoardSpec.from_dict(data["board"]) if "board" in data else BoardSpec()


def load_capture(folder: Path, poses_file: Path | None = None) -> BoardCapture:
    """Read a `BoardCapture` from ``folder`` (layout in the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationInputError(f"{folder}: calibration image folder not found")
    poses_path = Path(poses_file) if poses_file else folder / POSES_FILE
    data = _read_poses(poses_path)
    views = [(p.name, _read_image(p)) for p in _images_in(folder / "intrinsics")]
    known_files = {p.name: p for p in _images_in(folder / "known")}
    missing = sorted(set(data["poses"]) - set(known_files))
    if missing:
        raise CalibrationInputError(f"{poses_path}: poses for images not in known/: {missing}")
    if not data["poses"]:
        raise CalibrationInputError(f"{poses_path}: no board poses given")
    known = [KnownBoardView(name, _read_image(known_files[name]),
                            _pose_matrix(value, f"{poses_path}: {name}"))
             for name, value in sorted(data["poses"].items())]
    height, width = views[0][1].shape[:2]
    table = _read_table(folder / "table", float(data.get("table_height", 0.0)))
    capture = BoardCapture((width, height), views, known, table)
    capture.check_sizes()
    return capture


def _read_table(folder: Path, table_height: float) -> TableView | None:
    depth_path, mask_path = folder / "depth.npy", folder / "mask.png"
    if not depth_path.exists():
        return None
    if not mask_path.is_file():
        raise CalibrationInputError(f"{mask_path}: table mask not found (needed with depth.npy)")
    try:
        depth = np.load(depth_path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise CalibrationInputError(f"{depth_path}: unreadable depth ({exc})") from None
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise CalibrationInputError(f"{depth_path}: depth must be a 2-D float array, got "
                                    f"{depth.dtype} {depth.shape}")
    mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise CalibrationInputError(f"{mask_path}: unreadable mask image")
    return TableView(depth.astype(np.float32), mask > 0, table_height)


def write_capture(capture: BoardCapture, folder: Path, board: BoardSpec) -> None:
    """Write ``capture`` in the layout `load_capture` reads (PNG images)."""
    folder = Path(folder)
    for sub in ("intrinsics", "known"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for name, image in capture.views:
        cv2.imwrite(str(folder / "intrinsics" / f"{name}.png"), _bgr(image))
    poses = {}
    for view in capture.known:
        cv2.imwrite(str(folder / "known" / f"{view.name}.png"), _bgr(view.image))
        poses[f"{view.name}.png"] = np.asarray(view.T_base_board).tolist()
    payload: dict = {"board": board.to_dict(), "poses": poses}
    if capture.table is not None:
        (folder / "table").mkdir(exist_ok=True)
        np.save(folder / "table" / "depth.npy", capture.table.depth.astype(np.float32))
        cv2.imwrite(str(folder / "table" / "mask.png"), capture.table.mask.astype(np.uint8) * 255)
        payload["table_height"] = capture.table.table_height
    (folder / POSES_FILE).write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")


def _bgr(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)


FOLDER_KEYS = ("source", "board", "settings", "thresholds")


def calibrate_folder(folder: Path, params: dict) -> tuple[Calibration, GateResult, Thresholds]:
    """The whole calibrate -> gate sequence on a folder of real images.

    ``params``: ``calibrate.*`` with ``source: folder``; the board comes from ``board`` or
    the folder's pose file, ``settings`` and ``thresholds`` as in simulation.
    """
    unknown = sorted(set(params) - set(FOLDER_KEYS))
    if unknown:
        raise CalibrationInputError(f"calibrate.{unknown[0]}: unknown with source 'folder'; "
                                    f"valid: {', '.join(FOLDER_KEYS)}")
    board = BoardSpec.from_dict(params["board"], "calibrate.board") if "board" in params else read_board_spec(folder)
    thresholds = Thresholds.from_dict(params.get("thresholds") or {}, "calibrate.thresholds")
    settings = Settings.from_dict(params.get("settings") or {}, "calibrate.settings")
    calibration = calibrate(load_capture(folder), board, settings)
    return calibration, evaluate(calibration.figures, thresholds), thresholds
