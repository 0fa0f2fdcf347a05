"""Robot views: the trials' initial (and goal) images with the oracle's contact, for evaluating forecasts.

A trial scores a whole chain (forecast, depth, IK, physics). To see which link
holds a result back, evaluate also needs the forecast's first link in the robot's
own view: where does the model put the contact on the image a trial starts from?
This module renders the first ``views_per_cell`` scenes of every Table 1 and
Table 2 cell, seeded exactly as the trials seed them (`design.trial_seed`), and
records the oracle's grasp (its row 1: the contact) as the reference.

Output directory: ``views.csv`` (one row per view: view, table, cell, task, seed,
``contact_x``/``contact_y`` in x/W, y/H, ``contact_r{x,y,z}`` the contact palm
rotation as a camera-frame rotation vector, ``image``, ``goal_image``, ``parts``) and the
PNGs under ``images/``; ``parts`` names each view's part map (a PNG of `palmcast.pretrain.labels`
part ids, from MuJoCo's segmentation render: labels for scoring the pretrained backbone on the
robot's views, never for training). Nothing here reads a model; `palmcast.forecast.robot_view`
scores forecasts on it, and the localisation gate (`palmcast.probes.localisation`) and chain read
it back with :func:`read_views`.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from palmcast.config import check_keys
from palmcast.trials.design import TrialSpec, plan
from palmcast.trials.errors import TrialsError
from palmcast.trials.oracle import oracle_trajectory
from palmcast.trials.runner import initial_parts, render_initial
from palmcast.world.robot import RobotScene, SceneParams

VIEW_COLUMNS = ("view", "table", "cell", "task", "seed", "contact_x", "contact_y",
                "contact_rx", "contact_ry", "contact_rz", "image", "goal_image", "parts")


@dataclass(frozen=True)
class ViewsConfig:
    """``robot_views.*``: how many scenes per cell, the trials' base seed, the scene (camera) size."""

    views_per_cell: int = 10
    seed: int = 0
    scene: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.views_per_cell, int) or self.views_per_cell < 1:
            raise TrialsError(f"robot_views.views_per_cell: {self.views_per_cell!r} must be an int >= 1")
        if self.scene.get("randomize_camera", False):
            raise TrialsError("robot_views.scene.randomize_camera: must be false (the trials' one calibrated camera)")

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> ViewsConfig:
        check_keys(cls, params, TrialsError, "robot_views params")
        return cls(**params)


def contact_views(views_per_cell: int, seed: int, scene: dict[str, Any],
                  progress: Callable[[Iterable[Any]], Iterable[Any]] = lambda it: it,
                  ) -> Iterator[tuple[TrialSpec, RobotScene, np.ndarray, np.ndarray]]:
    """Each Table 1-2 scene seeded as the trials seed them from ``seed``: (spec, scene, its initial
    RGB, the oracle's trajectory from the true camera, whose row 1 is the contact). The one renderer
    of robot views: this stage (whose output the localisation gate and chain read) and
    scripts/contact_probe.py."""
    params = SceneParams(**{"randomize_camera": False, **scene})
    for spec in progress(plan("oracle", views_per_cell, 1, seed, ("table1", "table2"))):
        s = RobotScene.make(spec.task, spec.seed, params, preset=spec.cell.scene)
        rgb, _ = render_initial(s)
        yield spec, s, rgb, oracle_trajectory(s)


def render_views(cfg: ViewsConfig, out: Path,
                 progress: Callable[[Iterable[Any]], Iterable[Any]] = lambda it: it) -> dict[str, int]:
    """Render every view into ``out`` (``views.csv`` + ``images/``); returns the stage's metrics."""
    (out / "images").mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (spec, scene, rgb, h) in enumerate(contact_views(cfg.views_per_cell, cfg.seed, cfg.scene, progress)):
        name = f"{i:04d}_{spec.cell.table}_{spec.cell.name}_{spec.index}"
        _write_png(out / "images" / f"{name}.png", rgb)
        _, parts = initial_parts(scene)
        if not cv2.imwrite(str(out / "images" / f"{name}_parts.png"), parts):
            raise TrialsError(f"{out / 'images'}: cannot write the part map of view {name}")
        goal = ""
        if spec.uses_goal:
            goal_rgb, _ = scene.render_goal_rgbd()
            goal = f"images/{name}_goal.png"
            _write_png(out / goal, goal_rgb)
        x, y, rx, ry, rz = (float(v) for v in (h[0, 0], h[0, 1], h[0, 5], h[0, 6], h[0, 7]))
        rows.append([i, spec.cell.table, spec.cell.name, spec.task, spec.seed,
                     *(f"{v:.6f}" for v in (x, y, rx, ry, rz)), f"images/{name}.png", goal,
                     f"images/{name}_parts.png"])
    with (out / "views.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(VIEW_COLUMNS)
        w.writerows(rows)
    return {"views": len(rows), "goal_views": sum(1 for r in rows if r[-2])}


def _write_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise TrialsError(f"{path}: cannot write the robot view")


def read_views(views: Path) -> tuple[list[dict[str, str]], list[np.ndarray], np.ndarray]:
    """The rows of ``views/views.csv``, each view's initial RGB image, and the oracle's contact
    (n, 2) in x/W, y/H: what :func:`render_views` wrote."""
    path = views / "views.csv"
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        contacts = np.array([[float(r["contact_x"]), float(r["contact_y"])] for r in rows], np.float64).reshape(-1, 2)
    except (OSError, KeyError, ValueError) as exc:
        raise TrialsError(f"{path}: cannot read the robot views ({exc})") from None
    images = []
    for r in rows:
        bgr = cv2.imread(str(views / r["image"]))
        if bgr is None:
            raise TrialsError(f"{views / r['image']}: cannot read robot view {r['view']}")
        images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return rows, images, contacts
