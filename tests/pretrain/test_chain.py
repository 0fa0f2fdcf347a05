"""The localisation chain's pieces: cell centres in image coordinates, handle hits, the 3-weight read-out."""

from __future__ import annotations

import numpy as np

from palmcast.pretrain.labels import BODY, HANDLE, PARTS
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
