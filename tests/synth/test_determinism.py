"""Same seed and parameters -> byte-identical files; another seed -> another world."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from palmcast.synth.dataset import ShardDirs, SynthParams, plan_dataset, record_shard
from palmcast.synth.errors import SynthError


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_rerecording_a_video_gives_identical_bytes(
    tiny_world: dict[str, Path], tiny_params: dict, tmp_path: Path
) -> None:
    params = SynthParams.from_params(tiny_params)
    plans = plan_dataset(params)
    plan = plans[1]  # one video is enough: every file kind is in it
    out = ShardDirs(*(tmp_path / n for n in ("epic", "annotations", "hands", "truth", "sheets")))
    record_shard(params, [plan], out)
    vid, pid = plan.video_id, plan.participant
    pairs = [
        (
            out.epic / pid / "videos" / f"{vid}.MP4",
            tiny_world["epic"] / pid / "videos" / f"{vid}.MP4",
        ),
    ]
    assert pairs[0][0].read_bytes() == pairs[0][1].read_bytes()
    assert _digests(out.hands / vid) == _digests(tiny_world["hands"] / vid)
    assert _digests(out.truth / vid) == _digests(tiny_world["truth"] / vid)


def test_the_plan_is_deterministic_and_seed_dependent(tiny_params: dict) -> None:
    a = plan_dataset(SynthParams.from_params(tiny_params))
    b = plan_dataset(SynthParams.from_params(tiny_params))
    c = plan_dataset(SynthParams.from_params({**tiny_params, "seed": 4}))

    def key(ps: list) -> list:
        return [
            (p.video_id, p.tasks, p.camera, p.side, p.naming, p.initial, repr(p.layout)) for p in ps
        ]

    assert key(a) == key(b)
    assert key(a) != key(c)
    assert [p.layout.placements for p in a] != [p.layout.placements for p in c]


def test_bad_parameters_say_what_is_valid() -> None:
    with pytest.raises(SynthError, match="unknown parameter"):
        SynthParams.from_params({"clipz_per_task": 3})
    with pytest.raises(SynthError, match="unknown noise parameter"):
        SynthParams.from_params({"noise": {"jitter": 1.0}})
    with pytest.raises(SynthError, match="third_person_fraction"):
        SynthParams.from_params({"third_person_fraction": 1.5})
    with pytest.raises(SynthError, match="resolution"):
        SynthParams.from_params({"width": 4000})


def test_the_plan_deals_every_task_its_clips(tiny_params: dict) -> None:
    plans = plan_dataset(SynthParams.from_params({**tiny_params, "clips_per_task": 5}))
    counts: dict[str, int] = {}
    for p in plans:
        for t in p.tasks:
            counts[t] = counts.get(t, 0) + 1
    assert len(counts) == 10 and set(counts.values()) == {5}
    assert {p.naming for p in plans} == {"video", "epic"}
    assert {p.split for p in plans} == {"train", "validation"}
