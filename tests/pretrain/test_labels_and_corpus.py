"""The pretraining corpus: labels from geom names, seeds apart from the study's, no robot, labels aligned."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from palmcast.pretrain import corpus as corpus_mod
from palmcast.pretrain.corpus import (
    CORPUS_TAG,
    MIN_SEED,
    CorpusError,
    CorpusParams,
    fit_sample,
    render_scene,
    scene_rng,
)
from palmcast.pretrain.labels import BODY, HANDLE, IGNORE, KINDS, KNOB, LID, SURFACE, geom_part

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("name", "want"), [
    ("drawers/top_handle_bar", ("drawers", HANDLE)), ("drawers/bottom_handle_knob", ("drawers", HANDLE)),
    ("door/handle_post0", ("door", HANDLE)), ("toaster/dial1", ("toaster", KNOB)),
    ("drawers/top_front", ("drawers", LID)), ("door/panel", ("door", LID)), ("toaster/window", ("toaster", LID)),
    ("drawers/carcass_left", ("drawers", BODY)), ("bowl/fruit2", ("bowl", BODY)),
    ("veggies/board", ("veggies", BODY)), ("counter", ("background", SURFACE)), ("table", ("background", SURFACE)),
    ("V_palm", ("hand", 0)), ("clutter0", ("background", 0)), ("panda/link3", ("background", 0)), ("floor", ("background", 0)),
])
def test_each_geom_gets_its_kind_and_part(name: str, want: tuple[str, int]) -> None:
    kind, part = geom_part(name)
    assert (KINDS[kind], part) == want


def test_corpus_seeds_cannot_meet_the_study_seeds() -> None:
    """synthesize draws layouts from [seed, index, 17 | 29] with small seeds; the corpus from
    [seed >= MIN_SEED, index, CORPUS_TAG]; every profile's synthesize seed is far below MIN_SEED."""
    import yaml

    assert CORPUS_TAG not in (17, 29, 7919)
    spec = yaml.safe_load((ROOT / "pipeline.yaml").read_text())
    for name, prof in spec["profiles"].items():
        params = prof.get("params") or {}
        if "synthesize" in params and "seed" in params["synthesize"]:
            assert params["synthesize"]["seed"] < MIN_SEED, name
        if "corpus" in params and "seed" in params["corpus"]:
            assert params["corpus"]["seed"] >= MIN_SEED, name
    with pytest.raises(CorpusError, match="corpus.seed"):
        CorpusParams(seed=0)
    a, b = scene_rng(MIN_SEED, 0).random(4), np.random.default_rng([0, 0, 17]).random(4)
    assert not np.allclose(a, b)


def test_the_corpus_never_builds_a_robot_scene_or_the_panda() -> None:
    tree = ast.parse(Path(corpus_mod.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(m and (m.startswith("palmcast.world.robot") or "panda" in m or m.startswith("palmcast.trials"))
                   for m in imported), imported


def test_a_scene_renders_aligned_labels_in_the_canvas() -> None:
    p = CorpusParams(scenes=1, views=2, thin=0.0, hand=1.0)
    views = render_scene(p, 3)
    assert len(views) == 2
    for img, kinds, parts, depth, rec in views:
        assert img.shape == (*p.canvas, 3) and img.dtype == np.uint8
        assert kinds.shape == parts.shape == depth.shape == p.canvas
        pad = parts == IGNORE
        assert (kinds[pad] == IGNORE).all() and (depth[pad] == 0).all()  # padding: no label, no depth
        assert (depth[~pad] > 0).all()
        assert rec["hand"] == 1
    seen = np.concatenate([v[2][v[2] != IGNORE] for v in views])
    assert {SURFACE, BODY} <= set(np.unique(seen).tolist())  # a kitchen counter and its objects are in view
    again = render_scene(p, 3)
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[2], y[2]) for x, y in zip(views, again, strict=True))


def test_fit_sample_letterboxes_labels_like_the_image() -> None:
    rgb = np.zeros((90, 160, 3), np.uint8)
    parts = np.full((90, 160), HANDLE, np.uint8)
    img, kinds, p, depth = fit_sample(rgb, parts.copy(), parts, np.ones((90, 160), np.float32), (160, 224))
    rows = np.flatnonzero((p != IGNORE).any(1))
    assert rows.min() == 17 and rows.max() == 142  # 224 wide -> 126 rows, centred
    assert (p[rows.min() : rows.max() + 1] == HANDLE).all()
