"""Can the deployment path execute a perfect forecast of a human clip? (``scripts/deploy_probe.py``)

A clip of a person starts before contact: h_1 is a ready pose in front of the
handle, the contact comes two rows later. The oracle starts *at* the contact, so it
cannot show whether a deploy setting (depth rule, when the gripper closes) works for
what the model is trained to predict. This probe runs
:func:`palmcast.trials.oracle.human_shaped_trajectory` — the oracle's script preceded by a
human's approach — through the same trial path, per goal cell (Table 2) and deploy
setting, and counts successes.

:func:`start_tolerance` asks the next question: how far may a forecast's pixels be
off before it fails? It shifts the same perfect forecast by a fixed distance in the
image (normalised x/W, y/H, the unit of the evaluate stage's start error) in a seeded
direction per scene, and counts successes per distance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from palmcast.deploy.errors import DeployInputError  # noqa: E402
from palmcast.deploy.execute import execute_trajectory  # noqa: E402
from palmcast.trials.design import TABLE2  # noqa: E402
from palmcast.trials.oracle import human_shaped_trajectory, true_calibration  # noqa: E402
from palmcast.trials.runner import TrialsConfig, render_initial  # noqa: E402
from palmcast.world.robot import RobotScene  # noqa: E402

# the settings compared by default: the former default, then each change on its own, then both
SETTINGS: dict[str, dict[str, Any]] = {
    "depth, grasp at row 1": {"depth_rule": "depth", "grasp_at": "first"},
    "depth, grasp on reach": {"depth_rule": "depth", "grasp_at": "reach"},
    "surface (3 rows), grasp at row 1": {"depth_rule": "surface", "surface_rows": 3, "grasp_at": "first"},
    "surface (3 rows), grasp on reach": {"depth_rule": "surface", "surface_rows": 3, "grasp_at": "reach"},
}


@dataclass(frozen=True)
class ProbeResult:
    """Successes per (setting, cell): ``counts[setting][cell] = (k, n)``."""

    counts: dict[str, dict[str, tuple[int, int]]]
    label: str = "deploy setting"  # what the rows vary

    def markdown(self) -> str:
        cells = list(next(iter(self.counts.values())))
        head = f"| {self.label} | " + " | ".join(cells) + " | all |"
        rows = [head, "|---" * (len(cells) + 2) + "|"]
        for name, per in self.counts.items():
            k = sum(v[0] for v in per.values())
            n = sum(v[1] for v in per.values())
            rows.append(f"| {name} | " + " | ".join(f"{a}/{b}" for a, b in per.values()) + f" | {k}/{n} |")
        return "\n".join(rows)


def probe(
    settings: Mapping[str, Mapping[str, Any]] = SETTINGS,
    trials_per_cell: int = 6,
    seed: int = 0,
    cells: Sequence[str] | None = None,
    scene: Mapping[str, Any] | None = None,
) -> ProbeResult:
    """Run the human-shaped forecast on ``trials_per_cell`` seeded scenes of each Table 2 cell, per setting."""
    base, specs = _plan(trials_per_cell, seed, cells, scene)
    counts: dict[str, dict[str, tuple[int, int]]] = {}
    for name, execute in settings.items():
        params = TrialsConfig.from_params({"scene": base.scene, "execute": dict(execute)}).execute
        counts[name] = _count(base, specs, params, lambda spec, h: h)
    return ProbeResult(counts)


def start_tolerance(
    offsets: Sequence[float] = (0.0, 0.01, 0.02, 0.04, 0.08),
    execute: Mapping[str, Any] = SETTINGS["surface (3 rows), grasp on reach"],
    trials_per_cell: int = 6,
    seed: int = 0,
    cells: Sequence[str] | None = None,
    scene: Mapping[str, Any] | None = None,
) -> ProbeResult:
    """Successes of the perfect forecast with every row's pixel shifted by each offset (normalised units).

    One direction per scene (seeded by the trial's seed), the same for every offset, so
    that a row of the table differs from the row above only in the distance.
    """
    if any(not np.isfinite(d) or d < 0 for d in offsets):
        raise ValueError(f"deploy_probe.py: offsets {list(offsets)} must be finite and >= 0")
    base, specs = _plan(trials_per_cell, seed, cells, scene)
    params = TrialsConfig.from_params({"scene": base.scene, "execute": dict(execute)}).execute
    counts: dict[str, dict[str, tuple[int, int]]] = {}
    for d in offsets:
        def shifted(spec, h, d=float(d)):
            angle = np.random.default_rng(spec.seed).uniform(0.0, 2.0 * np.pi)
            out = h.copy()
            out[:, :2] += d * np.array([np.cos(angle), np.sin(angle)])
            return out
        counts[f"{d:g}"] = _count(base, specs, params, shifted)
    return ProbeResult(counts, label="start shifted by (x/W, y/H)")


def _plan(trials_per_cell, seed, cells, scene):
    """The trials config and the Table 2 trial specs the probe runs."""
    base = TrialsConfig.from_params({"trials_per_cell": trials_per_cell, "table3_trials": 1, "seed": seed,
                                     "scene": dict(scene or {"width": 320, "height": 240})})
    specs = [s for s in base.specs("oracle") if s.cell in TABLE2 and (cells is None or s.cell.name in cells)]
    return base, specs


def _count(base, specs, params, transform) -> dict[str, tuple[int, int]]:
    """Execute ``transform(spec, perfect forecast)`` on each spec's scene; successes per cell."""
    per: dict[str, list[int]] = {}
    for spec in specs:
        sc = RobotScene.make(spec.task, spec.seed, base.scene, preset=spec.cell.scene)
        calib = true_calibration(sc)
        depth = render_initial(sc)[1]
        h = transform(spec, human_shaped_trajectory(sc, calib))
        try:
            ok = execute_trajectory(sc, h, calib, params, depth, spec.cell.criterion).success
        except DeployInputError:
            ok = False
        per.setdefault(spec.cell.name, []).append(int(ok))
    return {c: (int(np.sum(v)), len(v)) for c, v in per.items()}
