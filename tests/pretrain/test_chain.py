"""The localisation chain's pieces: cell centres in image coordinates, handle hits, the 3-weight read-out."""

from __future__ import annotations

import numpy as np

from palmcast.pretrain.labels import BODY, HANDLE, KNOB, PARTS
from palmcast.probes.chain import PartReadout, cell_centres, cell_features, chain, handle_hits
from palmcast.report.chain import markdown


def test_cell_centres_follow_the_letterbox() -> None:
    c = cell_centres((160, 224), (20, 28), (456, 256)).reshape(20, 28, 2)
    assert np.isnan(c[0, 0]).all() and np.isnan(c[-1, 0]).all()  # the top and bottom padding rows
    assert np.allclose(c[10, :, 0], (np.arange(28) + 0.5) / 28)  # full width: x = cell centre
    assert np.all(np.diff(c[3:-3, 0, 1]) > 0)
    robot = cell_centres((160, 224), (20, 28), (320, 240)).reshape(20, 28, 2)
    assert np.isnan(robot[5, 0]).all() and not np.isnan(robot[5, 1]).any()  # 4:3: padded at the sides


def _maps(contacts: np.ndarray, grid=(20, 28), decoy: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Part maps with a handle at each contact (and, with ``decoy``, a body blob elsewhere)."""
    n = len(contacts)
    centres = np.tile(cell_centres((160, 224), grid, (320, 240))[None], (n, 1, 1))
    maps = np.zeros((n, len(PARTS), *grid))
    maps[:, 0] = 1.0
    flat = maps.reshape(n, len(PARTS), -1)
    for i, c in enumerate(contacts):
        d = np.nan_to_num(np.linalg.norm(centres[i] - c, axis=1), nan=9)
        near = d < 0.04
        flat[i, HANDLE, near], flat[i, 0, near] = 0.9, 0.1
        if decoy:
            far = np.nan_to_num(np.linalg.norm(centres[i] - (1 - c), axis=1), nan=9) < 0.1
            flat[i, BODY, far], flat[i, 0, far] = 1.0, 0.0
    return maps, centres


def test_readout_points_at_the_handle_and_handle_hits_count_it() -> None:
    rng = np.random.default_rng(0)
    contacts = rng.uniform(0.2, 0.8, (60, 2))
    maps, centres = _maps(contacts, decoy=True)
    feats = cell_features(maps, centres)
    r = PartReadout().fit(feats[:40], centres[:40], contacts[:40])
    assert r.w[0] > 1.0  # the handle weight carries it
    err = np.linalg.norm(r.predict(feats[40:], centres[40:]) - contacts[40:], axis=1).mean()
    assert err < 0.05
    assert handle_hits(maps, centres, contacts).all()
    assert not handle_hits(maps, centres, 1 - contacts).any()


def test_chain_record_and_its_table() -> None:
    rng = np.random.default_rng(1)
    hc, rc = rng.uniform(0.2, 0.8, (40, 2)), rng.uniform(0.3, 0.7, (20, 2))
    hm, hcen = _maps(hc)
    rm, rcen = _maps(rc)
    human = {"maps": hm, "centres": hcen, "contacts": hc, "handle": np.ones(40, bool),
             "train": np.arange(40) < 30}
    robot = {"maps": rm, "centres": rcen, "contacts": rc, "handle": np.ones(20, bool)}
    rec = chain(human, robot)
    assert rec["hand_removal"]["handle_within_radius"] == 1.0
    assert rec["in_domain"]["gain"] > 2 and rec["transfer"]["gain"] > 2
    md = markdown(rec, {"heldout": {"handle_iou": 0.5, "mean_part_iou": 0.6},
                        "robot_views": {"handle_iou": 0.4, "mean_part_iou": 0.5}})
    assert "| 4. transfer" in md and md.count("| yes |") == 3


def _two_handles(n: int, seed: int) -> dict[str, np.ndarray]:
    """Scenes with two handles, the clip's own object's at the contact and another object's elsewhere."""
    rng = np.random.default_rng(seed)
    contacts = rng.uniform(0.2, 0.8, (n, 2))
    other = np.clip(1 - contacts + rng.normal(0, 0.05, (n, 2)), 0.1, 0.9)
    maps, centres = _maps(contacts)
    flat = maps.reshape(n, len(PARTS), -1)
    kind = np.zeros((n, flat.shape[2]))
    for i in range(n):
        own = np.nan_to_num(np.linalg.norm(centres[i] - contacts[i], axis=1), nan=9) < 0.04
        near = np.nan_to_num(np.linalg.norm(centres[i] - other[i], axis=1), nan=9) < 0.04
        flat[i, HANDLE, near], flat[i, 0, near] = 0.9, 0.1
        kind[i, own] = 0.95
    return {"maps": maps, "centres": centres, "contacts": contacts, "handle": np.ones(n, bool),
            "kind": kind.reshape(n, *maps.shape[2:])}


def test_told_the_object_the_readout_picks_its_handle_among_two() -> None:
    human, robot = _two_handles(60, 2), _two_handles(30, 3)
    human["train"] = np.arange(60) < 45
    rec = chain(human, robot)
    assert rec["in_domain"]["gain"] < 2  # one point between two handles: the scene does not say which
    told = rec["told_object"]
    assert told["in_domain"]["gain"] > 2 and told["transfer"]["gain"] > 2
    md = markdown(rec)
    assert "told the clip's object" in md and "told the trial's object" in md


def test_a_dial_is_not_a_handle() -> None:
    contacts = np.array([[0.5, 0.5]])
    maps, centres = _maps(contacts)
    flat = maps.reshape(1, len(PARTS), -1)
    flat[:, KNOB], flat[:, HANDLE] = flat[:, HANDLE], 0.0  # the same blob, labelled a dial
    assert not handle_hits(maps, centres, contacts).any()
    assert cell_features(maps, centres)[..., 0].max() == 0.0
