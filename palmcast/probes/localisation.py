"""The localisation gate: do frozen human-clip tokens say where the robot-view contact is?

Before a trained policy is trusted on the robot, ask the cheapest question that it needs a
yes to: a **ridge regression** on the frozen tokens of the human clips' first frames (the
features stage's ``first.npy``, hands inpainted), fitted to the labelled contact h_K (``row``,
1-based; 3 is the contact in the smoke world's 2 s clips) in o_1's normalised image
coordinates, then applied to the robot's initial images (encoded by the same backbone and
preprocessing) and scored against the oracle's contact pixel. The robot images are the
``robot_views`` stage's (`palmcast.trials.views`: the first scenes of every Table 1-2 cell,
seeded as the trials seed them), so the gate scores the scenes the policies will meet; the
probe is fitted on human clips only, and its ridge penalty is chosen by 5-fold
cross-validation on the human clips alone.

Scores: mean distance in (x/W, y/H). The gate **passes** when the probe's error is at most
half the best constant's (``min_gain`` 2): the robot contacts' own mean, the strictest
constant (the human clips' mean contact is reported too). For reference it also reports a
ridge fitted on robot images themselves (5-fold over the robot scenes): what the tokens can
do in the robot's view when the training images come from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from palmcast.errors import PalmcastError

ALPHAS: tuple[float, ...] = (1e-1, 1.0, 10.0, 1e2, 1e3, 1e4, 1e5)


class GateError(PalmcastError, ValueError):
    """A parameter or input the localisation gate cannot use; the message names it."""


@dataclass(frozen=True)
class GateParams:
    """``localisation.*``: which pose is the contact, the gain over the best constant needed to pass,
    and the compute threads (pinned: the ridge and the encoding give the same bytes in any worker)."""

    row: int = 3
    min_gain: float = 2.0
    threads: int = 1

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> GateParams:
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(params) - known)
        if bad:
            raise GateError(f"localisation.{bad[0]}: unknown parameter; valid: {', '.join(sorted(known))}")
        p = cls(**params)
        if p.row < 1 or p.min_gain <= 0:
            raise GateError(f"localisation: row {p.row}, min_gain {p.min_gain}: need row >= 1 and min_gain > 0")
        if not isinstance(p.threads, int) or isinstance(p.threads, bool) or p.threads < 1:
            raise GateError(f"localisation.threads: {p.threads!r} must be an int >= 1")
        return p


def flatten(tokens: np.ndarray, mean: np.ndarray | None = None, std: np.ndarray | None = None):
    """(N, L, C) tokens -> (N, L*C) float64, standardised per channel (stats from the first call)."""
    x = np.asarray(tokens, np.float64)
    if mean is None:
        mean, std = x.mean((0, 1)), x.std((0, 1)) + 1e-6
    return ((x - mean) / std).reshape(len(x), -1), mean, std


class Ridge:
    """Closed-form ridge regression in its dual form (few samples, many features), intercept unpenalised."""

    def __init__(self, alpha: float):
        self.alpha = float(alpha)

    def fit(self, x: np.ndarray, y: np.ndarray) -> Ridge:
        self.xm, self.ym = x.mean(0), y.mean(0)
        xc = x - self.xm
        gram = xc @ xc.T
        self.coef = xc.T @ np.linalg.solve(gram + self.alpha * np.eye(len(x)), y - self.ym)
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        return (x - self.xm) @ self.coef + self.ym


def error(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean Euclidean distance of (N, 2) predictions in normalised image units."""
    return float(np.linalg.norm(np.asarray(pred) - np.asarray(truth), axis=1).mean())


def _folds(n: int, k: int, seed: int) -> list[np.ndarray]:
    return np.array_split(np.random.default_rng(seed).permutation(n), min(k, n))


def cv_alpha(x: np.ndarray, y: np.ndarray, seed: int = 0, alphas: tuple[float, ...] = ALPHAS) -> tuple[float, float]:
    """The penalty with the lowest 5-fold error on (x, y), and that error."""
    folds = _folds(len(x), 5, seed)
    scores = []
    for a in alphas:
        errs = []
        for f in folds:
            train = np.setdiff1d(np.arange(len(x)), f)
            errs.append(error(Ridge(a).fit(x[train], y[train]).predict(x[f]), y[f]) * len(f))
        scores.append(sum(errs) / len(x))
    best = int(np.argmin(scores))
    return float(alphas[best]), float(scores[best])


def gate(human_tokens: np.ndarray, human_contact: np.ndarray, robot_tokens: np.ndarray,
         robot_contact: np.ndarray, min_gain: float = 2.0, seed: int = 0) -> dict[str, Any]:
    """Fit on the human clips, score on the robot views; the gate's record (see the module docstring)."""
    if len(human_tokens) < 5 or len(robot_tokens) < 5:
        raise GateError(f"localisation: {len(human_tokens)} human clips and {len(robot_tokens)} robot views; "
                        "need at least 5 of each")
    xh, mean, std = flatten(human_tokens)
    xr, _, _ = flatten(robot_tokens, mean, std)
    alpha, cv_err = cv_alpha(xh, human_contact, seed)
    probe = Ridge(alpha).fit(xh, human_contact)
    pred = probe.predict(xr)
    err = error(pred, robot_contact)
    const_robot = error(np.broadcast_to(robot_contact.mean(0), robot_contact.shape), robot_contact)
    const_human = error(np.broadcast_to(human_contact.mean(0), robot_contact.shape), robot_contact)
    xr_own, _, _ = flatten(robot_tokens)
    a_own, own_err = cv_alpha(xr_own, robot_contact, seed)
    return {
        "probe": "ridge on frozen first-frame tokens, fitted on human clips",
        "human_clips": int(len(xh)), "robot_views": int(len(xr)), "alpha": alpha,
        "human_cv_error": cv_err,
        "robot_contact_error": err,
        "constant_robot_mean_error": const_robot,
        "constant_human_mean_error": const_human,
        "gain_over_constant": const_robot / err if err > 0 else float("inf"),
        "min_gain": float(min_gain),
        "passed": bool(err * min_gain <= const_robot),
        "robot_trained_cv_error": own_err, "robot_trained_alpha": a_own,
        "robot_contact_std": [float(v) for v in robot_contact.std(0)],
        "predicted_std": [float(v) for v in pred.std(0)],
        "human_contact_std": [float(v) for v in human_contact.std(0)],
    }


def markdown(rec: dict[str, Any]) -> str:
    """The gate as a short table (the report and the stage's gate.md)."""
    verdict = "passes" if rec["passed"] else "FAILS"
    return (f"Localisation gate: {verdict} (probe {rec['robot_contact_error']:.3f} against the best constant's "
            f"{rec['constant_robot_mean_error']:.3f}: {rec['gain_over_constant']:.2f}x, needs {rec['min_gain']:g}x)\n\n"
            "| predictor of the robot-view contact | mean error |\n|---|---|\n"
            f"| ridge on frozen tokens, fitted on {rec['human_clips']} human clips | {rec['robot_contact_error']:.3f} |\n"
            f"| constant: the robot contacts' mean | {rec['constant_robot_mean_error']:.3f} |\n"
            f"| constant: the human clips' mean contact | {rec['constant_human_mean_error']:.3f} |\n"
            f"| reference: ridge fitted on robot views (5-fold) | {rec['robot_trained_cv_error']:.3f} |\n\n"
            f"{rec['robot_views']} robot views; on the human clips (5-fold) the probe's error is "
            f"{rec['human_cv_error']:.3f}.\n")
