"""A small learnable forecasting world in feature space, for tests that the model learns.

Each scene has two handles at random places, each of one of two kinds ("drawer"
pulls down-right and grows the hand, "door" swings left and turns it). A clip
starts at one of the two handles (chosen at random: the start is bimodal given
the image) and follows that handle's motion over T steps. The first-image tokens
are a 4x4 grid: each handle adds a Gaussian bump around its place, modulated
by a kind-specific channel pattern, plus noise. The goal tokens show the same
bump at the end point of the motion. A random per-scene appearance vector is added
to every token, as lighting and texture vary between real scenes: it carries no
information about the motion, so matching whole images (the nearest-neighbour
baseline) is misled by it while a model can learn to look at the differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRID = 4
CHANNELS = 24
T = 7
TASKS = ("open_top_drawer", "open_door")


@dataclass
class Split:
    first: np.ndarray  # (N, L, C) float16
    goal: np.ndarray  # (N, L, C) float16
    traj: np.ndarray  # (N, T, 8) float32
    valid: np.ndarray  # (N, T) bool
    tasks: list[str]
    handles: np.ndarray  # (N, 2, 2) handle positions (the hand-free start points)


def _motion(kind: int) -> np.ndarray:
    """Total displacement of the palm for a handle kind."""
    return np.array([0.12, 0.18]) if kind == 0 else np.array([-0.22, 0.02])


def _bumps(points: np.ndarray, kinds: np.ndarray, patterns: np.ndarray) -> np.ndarray:
    """Tokens (L, C) with a bump per point of its kind's channel pattern."""
    centres = (np.stack(np.meshgrid(np.arange(GRID), np.arange(GRID), indexing="ij"), -1).reshape(-1, 2)[:, ::-1]
               + 0.5) / GRID  # (L, 2) as (x, y)
    tok = np.zeros((GRID * GRID, CHANNELS))
    for p, k in zip(points, kinds, strict=True):
        w = np.exp(-((centres - p) ** 2).sum(-1) / (2 * 0.15**2))  # (L,)
        tok += w[:, None] * patterns[k][None]
    return tok


def make_split(n: int, seed: int, missing: float = 0.05) -> Split:
    rng = np.random.default_rng(seed)
    patterns = np.random.default_rng(1234).uniform(0.0, 1.0, (2, CHANNELS))  # fixed across splits
    first = np.zeros((n, GRID * GRID, CHANNELS))
    goal = np.zeros_like(first)
    traj = np.zeros((n, T, 8))
    handles = np.zeros((n, 2, 2))
    tasks = []
    for i in range(n):
        pos = rng.uniform(0.2, 0.8, (2, 2))
        kinds = rng.integers(0, 2, 2)
        which = rng.integers(0, 2)
        start = pos[which] + rng.normal(0, 0.01, 2)
        k = kinds[which]
        frac = (np.arange(T) / (T - 1)) ** 1.3  # (T,)
        xy = start + frac[:, None] * _motion(k)
        s = 0.3 * np.exp(frac * (0.3 if k == 0 else -0.1))
        rot = np.zeros((T, 3))
        rot[:, 2] = frac * (0.05 if k == 0 else 0.9)
        rot[:, 0] = 0.2
        traj[i] = np.concatenate([xy, s[:, None], 0.1 * xy, rot], 1)
        scene = rng.uniform(0.0, 2.0, CHANNELS)  # appearance (lighting, texture): the same on every token
        first[i] = scene + _bumps(pos, kinds, patterns) + rng.normal(0, 0.05, (GRID * GRID, CHANNELS))
        end = pos.copy()
        end[which] = xy[-1]
        goal[i] = scene + _bumps(end, kinds, patterns) + rng.normal(0, 0.05, (GRID * GRID, CHANNELS))
        handles[i] = pos
        tasks.append(TASKS[k])
    valid = rng.random((n, T)) > missing
    valid[:, 0] = True
    return Split(first.astype(np.float16), goal.astype(np.float16), traj.astype(np.float32), valid, tasks, handles)
