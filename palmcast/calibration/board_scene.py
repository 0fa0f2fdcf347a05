"""A ChArUco board on a mocap body in a MuJoCo scene, rendered by a fixed camera.

Frames: the scene's world frame is the robot base frame. The board frame is
`charuco`'s (origin at the drawn top-left corner, z into the board). The
texture on a plane geom maps board x to the geom's +x and board y to −y with
its origin at the geom's (−W/2, +H/2), and the visible face is the geom's +z,
so the geom-to-board transform is

.. math:: T_{board,geom} = \\begin{bmatrix} 1 & 0 & 0 & W/2 \\\\ 0 & -1 & 0 & H/2 \\\\
          0 & 0 & -1 & 0 \\\\ 0 & 0 & 0 & 1 \\end{bmatrix}

and the mocap body is posed at ``T_base_board · T_board_geom``. MuJoCo's camera
frame looks down −z with y up; OpenCV's looks down +z with y down:
``R_mujoco = R_opencv · diag(1, −1, −1)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from palmcast.calibration.charuco import BoardSpec, board_corners_3d, board_image
from palmcast.calibration.errors import CalibrationError, CalibrationInputError
from palmcast.calibration.extrinsics import apply_transform, make_transform
from palmcast.calibration.intrinsics import pinhole_matrix
from palmcast.calibration.procedure import BoardCapture, KnownBoardView, TableView
from palmcast.geometry.so3 import exp_so3

if TYPE_CHECKING:
    from palmcast.world.robot import RobotScene, SceneParams
    from palmcast.world.robot_camera import CameraPose

BOARD_NAME = "calib_board"
CAMERA_NAME = "calib_camera"
TABLE_NAME = "calib_table"
MUJOCO_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])
# Where the board waits while it must not be seen: below the table and the floor.
HIDDEN_POSITION = (0.0, 0.0, -3.0)
# Clipping planes of the renders (metres); MuJoCo stores them relative to the model extent.
ZNEAR_M = 0.02
ZFAR_M = 20.0


@dataclass(frozen=True)
class CameraRig:
    """A fixed pinhole camera: pose ``T_base_cam`` (OpenCV axes), vertical fov, image size."""

    T_base_cam: np.ndarray  # (4, 4)
    fovy_deg: float
    width: int
    height: int

    @classmethod
    def from_rotation(
        cls, position: np.ndarray, R_base_cam: np.ndarray, fovy_deg: float, size: tuple[int, int]
    ) -> CameraRig:
        """From a centre and an OpenCV camera-to-base rotation (e.g. ``CameraPose.rotation()``)."""
        return cls(make_transform(np.asarray(R_base_cam), np.asarray(position)), float(fovy_deg),
                   int(size[0]), int(size[1]))

    @property
    def K(self) -> np.ndarray:
        """True intrinsics (3, 3) of the simulated camera."""
        return pinhole_matrix(self.fovy_deg, self.width, self.height)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    def moved(self, shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
              turn_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> CameraRig:
        """The camera shifted by ``shift_m`` (base frame) and turned by the axis-angle
        ``turn_deg`` about its own centre (camera axes): ``R' = R · exp(turn)``."""
        T = self.T_base_cam.copy()
        T[:3, 3] = T[:3, 3] + np.asarray(shift_m, dtype=np.float64)
        T[:3, :3] = T[:3, :3] @ exp_so3(np.deg2rad(np.asarray(turn_deg, dtype=np.float64)))
        return CameraRig(T, self.fovy_deg, self.width, self.height)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def geom_from_board(spec: BoardSpec) -> np.ndarray:
    """``T_board_geom`` (4, 4): the plane geom's frame in the board frame."""
    w, h = spec.size
    return np.array([[1.0, 0, 0, w / 2], [0, -1.0, 0, h / 2], [0, 0, -1.0, 0], [0, 0, 0, 1.0]])


def add_board(spec: mujoco.MjSpec, board: BoardSpec, pixels_per_metre: float = 2000.0) -> None:
    """Add the textured board (a plane on a mocap body, no collisions) to ``spec``."""
    image = board_image(board, pixels_per_metre)  # (H, W) uint8
    texture = spec.add_texture(
        name=BOARD_NAME, type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1], height=image.shape[0], nchannel=3,
    )
    texture.data = np.repeat(image[:, :, None], 3, axis=2).tobytes()
    material = spec.add_material(name=BOARD_NAME)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = BOARD_NAME
    material.texrepeat = [1.0, 1.0]
    material.texuniform = False
    material.specular = 0.0
    material.shininess = 0.0
    material.reflectance = 0.0
    body = spec.worldbody.add_body(name=BOARD_NAME, mocap=True, pos=list(HIDDEN_POSITION))
    w, h = board.size
    body.add_geom(
        name=BOARD_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[w / 2, h / 2, 0.001],
        material=BOARD_NAME, contype=0, conaffinity=0, group=2,
    )


def add_camera(spec: mujoco.MjSpec, rig: CameraRig, name: str = CAMERA_NAME) -> None:
    """Add ``rig`` as a fixed camera on the world body."""
    R_mj = rig.T_base_cam[:3, :3] @ MUJOCO_FROM_OPENCV
    spec.worldbody.add_camera(name=name, pos=list(rig.T_base_cam[:3, 3]), quat=list(_quat(R_mj)),
                              fovy=rig.fovy_deg)


def minimal_scene(rig: CameraRig, board: BoardSpec, table_size: tuple[float, float] = (1.6, 1.2),
                  table_centre: tuple[float, float] = (0.55, 0.0)) -> mujoco.MjSpec:
    """A table whose top is the base frame's z = 0, a light, the camera and the board."""
    spec = mujoco.MjSpec()
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.5, 0.5, 0.5]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.worldbody.add_light(pos=[0.5, 0.0, 2.0], dir=[0.0, 0.0, -1.0], diffuse=[0.5, 0.5, 0.5],
                             castshadow=False)
    spec.worldbody.add_geom(
        name=TABLE_NAME, type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[table_centre[0], table_centre[1], -0.02],
        size=[table_size[0] / 2, table_size[1] / 2, 0.02], rgba=[0.85, 0.85, 0.82, 1.0],
    )
    add_camera(spec, rig)
    add_board(spec, board)
    return spec


class BoardRenderer:
    """Renders the board (at any pose) and the scene's depth from one camera."""

    def __init__(self, model: mujoco.MjModel, board: BoardSpec, camera: str, size: tuple[int, int],
                 data: mujoco.MjData | None = None):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_NAME) < 0:
            raise CalibrationInputError(f"board_scene.py: the model has no body {BOARD_NAME!r}; "
                                        "build it with add_board()")
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise CalibrationInputError(f"board_scene.py: the model has no camera {camera!r}")
        self.model = model
        model.vis.map.znear = ZNEAR_M / model.stat.extent
        model.vis.map.zfar = ZFAR_M / model.stat.extent
        self.data = data if data is not None else mujoco.MjData(model)
        self.board = board
        self.camera = camera
        self.width, self.height = size
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_NAME)
        self._mocap = int(model.body_mocapid[body])
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        self._geom_from_board = geom_from_board(board)
        self._refresh()

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()

    def __enter__(self) -> BoardRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _refresh(self) -> None:
        """Body, geom and camera poses from the current state (no dynamics)."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def set_camera(self, rig: CameraRig) -> None:
        """Move the (fixed, world-mounted) camera to ``rig``'s pose and fov."""
        i = self._camera_id
        if self.model.cam_bodyid[i] != 0:
            raise CalibrationInputError(f"board_scene.py: camera {self.camera!r} is not fixed to "
                                        "the world body; cannot move it")
        self.model.cam_pos[i] = rig.T_base_cam[:3, 3]
        self.model.cam_quat[i] = _quat(rig.T_base_cam[:3, :3] @ MUJOCO_FROM_OPENCV)
        self.model.cam_fovy[i] = rig.fovy_deg
        self._refresh()

    def camera_rig(self) -> CameraRig:
        """The camera as it is now in the model (the truth, in simulation)."""
        i = self._camera_id
        T = make_transform(self.data.cam_xmat[i].reshape(3, 3) @ MUJOCO_FROM_OPENCV,
                           self.data.cam_xpos[i])
        return CameraRig(T, float(self.model.cam_fovy[i]), self.width, self.height)

    def place(self, T_base_board: np.ndarray | None) -> None:
        """Put the board at ``T_base_board``; None hides it."""
        if T_base_board is None:
            self.data.mocap_pos[self._mocap] = HIDDEN_POSITION
            self.data.mocap_quat[self._mocap] = [1.0, 0.0, 0.0, 0.0]
        else:
            T = T_base_board @ self._geom_from_board
            self.data.mocap_pos[self._mocap] = T[:3, 3]
            self.data.mocap_quat[self._mocap] = _quat(T[:3, :3])
        self._refresh()

    def _update(self) -> None:
        self._renderer.update_scene(self.data, camera=self.camera)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def rgb(self, T_base_board: np.ndarray | None) -> np.ndarray:
        """(H, W, 3) uint8 image with the board at ``T_base_board``."""
        self.place(T_base_board)
        self._update()
        return self._renderer.render().copy()

    def depth(self) -> np.ndarray:
        """(H, W) float32 metric z-depth of the scene as it stands."""
        self._renderer.enable_depth_rendering()
        try:
            self._update()
            return self._renderer.render().astype(np.float32)
        finally:
            self._renderer.disable_depth_rendering()

    def geom_mask(self, geom_names: list[str]) -> np.ndarray:
        """(H, W) bool: pixels where one of ``geom_names`` is the nearest surface."""
        ids = []
        for name in geom_names:
            gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid < 0:
                raise CalibrationInputError(f"board_scene.py: the model has no geom {name!r}")
            ids.append(gid)
        self._renderer.enable_segmentation_rendering()
        try:
            self._update()
            seg = self._renderer.render()  # (H, W, 2): object id, object type
        finally:
            self._renderer.disable_segmentation_rendering()
        is_geom = seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        return is_geom & np.isin(seg[:, :, 0], ids)


def board_in_view(rig: CameraRig, board: BoardSpec, T_cam_board: np.ndarray,
                  margin_px: float) -> bool:
    """Whether all four outer corners project at least ``margin_px`` inside the image."""
    corners = apply_transform(T_cam_board, board_corners_3d(board))  # (4, 3) camera frame
    if np.any(corners[:, 2] <= 0.05):
        return False
    uv = corners[:, :2] / corners[:, 2:3] * [rig.K[0, 0], rig.K[1, 1]] + rig.K[:2, 2]  # (4, 2)
    return bool(np.all((uv >= margin_px) & (uv <= [rig.width - 1 - margin_px,
                                                     rig.height - 1 - margin_px])))


def sample_view_poses(
    rig: CameraRig,
    board: BoardSpec,
    count: int,
    rng: np.random.Generator,
    distance_range: tuple[float, float] = (0.3, 0.6),
    max_tilt_deg: float = 35.0,
    margin_px: float = 8.0,
    max_tries: int = 200,
) -> list[np.ndarray]:
    """``count`` board poses ``T_base_board`` spread in front of the camera, fully in view.

    Each pose: board centre on a random ray at a random distance, board facing
    the camera, tilted by up to ``max_tilt_deg`` about a random in-plane axis
    and rolled by up to 180°. Varied tilt is what makes focal length observable.
    """
    if count < 0:
        raise CalibrationInputError(f"views must be at least 0, got {count}")
    K = rig.K
    w, h = board.size
    centre_in_board = np.array([w / 2, h / 2, 0.0])
    poses: list[np.ndarray] = []
    for _ in range(count):
        for _ in range(max_tries):
            d = rng.uniform(*distance_range)
            pixel = rng.uniform([0.2 * rig.width, 0.2 * rig.height],
                                [0.8 * rig.width, 0.8 * rig.height])
            ray = np.array([(pixel[0] - K[0, 2]) / K[0, 0], (pixel[1] - K[1, 2]) / K[1, 1], 1.0])
            centre = ray / np.linalg.norm(ray) * d
            axis_angle = rng.uniform(-np.pi, np.pi)
            tilt = np.deg2rad(rng.uniform(0.0, max_tilt_deg))
            R_tilt = exp_so3(tilt * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]))
            R_roll = exp_so3(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
            R = R_tilt @ R_roll  # board axes in the camera frame; board z ≈ camera z
            T_cam_board = make_transform(R, centre - R @ centre_in_board)
            if board_in_view(rig, board, T_cam_board, margin_px):
                poses.append(rig.T_base_cam @ T_cam_board)
                break
        else:
            raise CalibrationError(
                f"board_scene.py: could not fit the {w:.2f}x{h:.2f} m board in the "
                f"{rig.width}x{rig.height} view at {distance_range} m; bring it closer"
            )
    return poses


def render_views(renderer: BoardRenderer, poses: list[np.ndarray],
                 progress: Callable | None = None) -> list[np.ndarray]:
    """RGB images of the board at each pose."""
    items = progress(poses) if progress is not None else poses
    return [renderer.rgb(T) for T in items]


def known_board_poses(rig: CameraRig, board: BoardSpec, distance: float = 0.4,
                      tilts_deg: tuple[tuple[float, float], ...] = ((0.0, 0.0), (25.0, 0.0),
                                                                   (0.0, 25.0), (-25.0, 0.0))
                      ) -> list[np.ndarray]:
    """Known board poses ``T_base_board`` for the extrinsics: centred ``distance`` metres
    along the optical axis of ``rig``, tilted by each (about camera x, about camera y)
    pair in degrees. They are fixed numbers in the base frame once computed: move the
    camera afterwards and the boards stay where they were."""
    w, h = board.size
    poses = []
    for tx, ty in tilts_deg:
        R = exp_so3(np.deg2rad([tx, 0.0, 0.0])) @ exp_so3(np.deg2rad([0.0, ty, 0.0]))
        T_cam_board = make_transform(R, np.array([0.0, 0.0, distance]) - R @ [w / 2, h / 2, 0.0])
        poses.append(rig.T_base_cam @ T_cam_board)
    return poses


def simulate_capture(renderer: BoardRenderer, view_poses: list[np.ndarray],
                     known_poses: list[np.ndarray], table_geoms: list[str] | None,
                     table_height: float = 0.0,
                     progress: Callable | None = None) -> BoardCapture:
    """Render a `BoardCapture`: the board at each view pose, at each known pose, and
    (when ``table_geoms`` is given) the scene's depth with the board hidden plus a
    mask of the pixels where a table geom is the nearest surface."""
    views = [(f"view_{i:03d}", im)
             for i, im in enumerate(render_views(renderer, view_poses, progress))]
    known = [KnownBoardView(f"known_{i:02d}", renderer.rgb(T), T) for i, T in enumerate(known_poses)]
    table = None
    if table_geoms:
        renderer.place(None)
        table = TableView(renderer.depth(), renderer.geom_mask(table_geoms), table_height)
    return BoardCapture((renderer.width, renderer.height), views, known, table)


def robot_board_scene(board: BoardSpec, task: str = "open_top_drawer", scene_seed: int = 0,
                      camera_pose: CameraPose | None = None, params: SceneParams | None = None
                      ) -> tuple[RobotScene, CameraRig]:
    """The robot world's scene (``palmcast.world.robot``) with the board added before compile.

    ``camera_pose`` is a ``robot_camera.CameraPose`` (workspace frame); None keeps the
    layout's (the nominal pose unless ``params.randomize_camera``). The arm is stowed so
    it stays out of the camera's way. Returns the ``RobotScene`` and its true camera.
    """
    import dataclasses

    from palmcast.world import robot

    params = params if params is not None else robot.SceneParams(randomize_camera=False)
    layout = robot.sample_layout(task, scene_seed, params)
    if camera_pose is not None:
        layout = dataclasses.replace(layout, camera=camera_pose)
    spec, info = robot.build_scene_spec(layout.kind, params)
    add_board(spec, board)
    scene = robot.RobotScene.from_spec(spec, info, layout, params)
    scene.set_robot(np.asarray(robot.STOW_Q), robot.FINGER_OPEN)
    rig = CameraRig(scene.camera_to_base(), float(params.fovy), *scene.image_size)
    return scene, rig
