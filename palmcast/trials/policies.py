"""The policies a trial can run; each maps what it observes to trajectory rows ``h`` (T, 8).

Every policy returns rows in the label space of docs/formats.md, so all of them go
through the same deploy path (inverse projection, IK, physics):

- `ModelPolicy`: the learned model. The rendered initial image (and, goal-conditioned,
  the goal image) is encoded with the features backbone the model was trained
  on; **one** sample is drawn from the prior (seeded by the trial), as in the
  paper — no sample is picked.
- `SceneFlowPolicy`: the RAFT-3D substitute of `palmcast.trials.scene_flow`.
- `RandomPolicy`: start pixel uniform over the table region of the image, every
  other start coordinate and every delta component drawn independently from
  its marginal over the training trajectories.
- `OraclePolicy`: scripted from the true object geometry (`palmcast.trials.oracle`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.geometry.deltas import from_deltas, to_deltas
from palmcast.trials.errors import TrialsError
from palmcast.trials.scene_flow import FlowParams, estimate, scene_flow_trajectory


@dataclass(frozen=True)
class Observation:
    """What a policy is given for one trial.

    ``rgb`` (H, W, 3) uint8 and ``depth`` (H, W) float32 metres: the initial
    render from the calibrated camera; ``goal_rgb``/``goal_depth``: the same
    scene in its goal state (goal-conditioned cells only, else None).
    ``scene``: the simulator scene — read only by the oracle.
    """

    rgb: np.ndarray
    depth: np.ndarray
    calibration: CameraCalibration
    task: str
    seed: int
    goal_rgb: np.ndarray | None = None
    goal_depth: np.ndarray | None = None
    scene: Any = None


class Policy(Protocol):
    """Observation → trajectory rows ``h`` (T, 8)."""

    name: str
    needs_goal: bool

    def act(self, obs: Observation) -> np.ndarray: ...


class ModelPolicy:
    """The learned trajectory model: one prior sample per trial."""

    def __init__(self, name: str, model: Any, backbone: Any, encode: Callable[[Any, list[np.ndarray]], np.ndarray]):
        self.name = name
        self.model = model
        self.backbone = backbone
        self._encode = encode
        self.needs_goal = bool(model.cfg.goal)

    @classmethod
    def load(cls, name: str, checkpoint: Path, backbone_json: Path) -> ModelPolicy:
        """From train's ``checkpoint.pt`` (weights-only) and features' ``backbone.json``."""
        from palmcast.features import encode_images, load_backbone
        from palmcast.forecast.checkpoint import load_checkpoint

        return cls(name, load_checkpoint(checkpoint), load_backbone(backbone_json), encode_images)

    def act(self, obs: Observation) -> np.ndarray:
        images = [obs.rgb] if not self.needs_goal else [obs.rgb, _need(obs.goal_rgb, self.name, "goal image")]
        tokens = self._encode(self.backbone, images)  # (1 or 2, L, C) float16
        goal = tokens[1] if self.needs_goal else None
        h = self.model.sample(tokens[0], goal, num_samples=1, seed=obs.seed)  # (1, T, 8)
        return np.asarray(h[0], float)


class SceneFlowPolicy:
    """Follow the dominant 3D flow between the initial and goal RGB-D images."""

    name = "scene_flow"
    needs_goal = True

    def __init__(self, params: FlowParams | None = None):
        self.params = params or FlowParams()

    def act(self, obs: Observation) -> np.ndarray:
        flow = estimate(
            obs.rgb,
            _need(obs.goal_rgb, self.name, "goal image"),
            obs.depth,
            _need(obs.goal_depth, self.name, "goal depth"),
            obs.calibration.K,
            self.params,
        )
        return scene_flow_trajectory(flow, obs.calibration, self.params.horizon, self.params.gain)


def table_region(calib: CameraCalibration, table_xy: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    r"""Pixels (H, W) bool whose ray meets the table plane inside the table's rectangle.

    Ray of pixel (u, v) in the base frame ``d = R K⁻¹ [u, v, 1]ᵀ``; it meets
    ``z = z_table`` at ``c + λ d`` with ``λ = (z_table − c_z) / d_z > 0``.
    Objects standing on the table are inside this region (their pixels' rays
    meet the table plane behind them).
    """
    w, h = calib.image_size
    vv, uu = np.mgrid[0:h, 0:w].astype(float)  # (H, W)
    pix = np.stack([uu, vv, np.ones_like(uu)], axis=-1)  # (H, W, 3)
    d = pix @ np.linalg.inv(calib.K).T @ calib.rotation.T  # (H, W, 3) base-frame directions
    c = calib.centre
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (calib.table_height - c[2]) / d[..., 2]  # (H, W)
    x, y = c[0] + lam * d[..., 0], c[1] + lam * d[..., 1]
    (x0, x1), (y0, y1) = table_xy
    return (lam > 0) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


class RandomPolicy:
    """Random start pixel on the table, everything else from the training marginals."""

    name = "random"
    needs_goal = False

    def __init__(self, trajectories: np.ndarray, valid: np.ndarray, table_xy: tuple[tuple[float, float], tuple[float, float]]):
        """``trajectories`` (N, T, 8) and ``valid`` (N, T) from the labels stage (training clips)."""
        traj = np.asarray(trajectories, float)
        ok = np.asarray(valid, bool).all(axis=1) & np.isfinite(traj).all(axis=(1, 2))
        if traj.ndim != 3 or traj.shape[2] != 8 or ok.sum() < 1:
            raise TrialsError(
                f"policies.py: random baseline needs training trajectories (N, T, 8) with at least one "
                f"fully valid row, got {traj.shape} with {int(ok.sum())} valid"
            )
        h1, deltas = to_deltas(traj[ok])  # (M, 8), (M, T-1, 8)
        self.h1_pool = h1
        self.delta_pool = deltas
        self.table_xy = table_xy
        self._mask_cache: dict[bytes, np.ndarray] = {}

    def _pixels(self, calib: CameraCalibration) -> np.ndarray:
        key = calib.camera_to_base.tobytes() + calib.K.tobytes()
        if key not in self._mask_cache:
            vs, us = np.nonzero(table_region(calib, self.table_xy))
            if us.size == 0:
                raise TrialsError("trials.table_xy: no pixel of the image shows the table there; "
                                 "check trials.table_xy and the calibration")
            self._mask_cache = {key: np.stack([us, vs], axis=1)}
        return self._mask_cache[key]

    def act(self, obs: Observation) -> np.ndarray:
        rng = np.random.default_rng([obs.seed, 0x52414E44])  # "RAND"
        pix = self._pixels(obs.calibration)
        u, v = pix[rng.integers(len(pix))] + rng.uniform(-0.5, 0.5, size=2)
        w, h = obs.calibration.image_size
        m, steps = self.delta_pool.shape[0], self.delta_pool.shape[1]
        h1 = self.h1_pool[rng.integers(m, size=8), np.arange(8)]  # (8,) each dim from its marginal
        h1[0], h1[1] = u / w, v / h
        idx = rng.integers(m, size=(steps, 8))  # (T-1, 8)
        deltas = self.delta_pool[idx, np.arange(steps)[:, None], np.arange(8)[None, :]]  # (T-1, 8)
        return from_deltas(h1, deltas)


class OraclePolicy:
    """Scripted from the true object geometry (an upper bound, through the same deploy path)."""

    name = "oracle"
    needs_goal = False

    def __init__(self, plan: Callable[[Any, CameraCalibration], np.ndarray] | None = None):
        if plan is None:
            from palmcast.trials.oracle import oracle_trajectory as plan  # noqa: PLC0415
        self._plan = plan

    def act(self, obs: Observation) -> np.ndarray:
        if obs.scene is None:
            raise TrialsError("policies.py: the oracle needs the simulator scene in its observation")
        return np.asarray(self._plan(obs.scene, obs.calibration), float)


def _need(x: np.ndarray | None, who: str, what: str) -> np.ndarray:
    if x is None:
        raise TrialsError(f"policies.py: {who} needs a {what}; run it on goal cells (criterion 'goal')")
    return x
