"""Robot views are the trials' own first scenes, with the oracle's contact, byte-stable."""

import csv

import cv2
import numpy as np
import pytest

from palmcast.trials.design import TABLE1, TABLE2, trial_seed
from palmcast.trials.errors import TrialsError
from palmcast.trials.views import VIEW_COLUMNS, ViewsConfig, read_views, render_views


@pytest.mark.slow
def test_views_are_the_trials_scenes_and_byte_stable(tmp_path):
    cfg = ViewsConfig(views_per_cell=1, seed=3, scene={"width": 160, "height": 120})
    metrics = render_views(cfg, tmp_path / "a")
    render_views(cfg, tmp_path / "b")
    with (tmp_path / "a" / "views.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert metrics == {"views": len(TABLE1) + len(TABLE2), "goal_views": len(TABLE2)}
    cells = {c.name: c for c in (*TABLE1, *TABLE2)}
    for r in rows:
        cell = cells[r["cell"]]
        assert int(r["seed"]) == trial_seed(3, cell, 0)  # the trial plan's seed for index 0
        assert 0 <= float(r["contact_x"]) <= 1 and 0 <= float(r["contact_y"]) <= 1
        assert bool(r["goal_image"]) == (r["table"] == "table2")
    for p in sorted((tmp_path / "a").rglob("*.*")):
        assert (tmp_path / "b" / p.relative_to(tmp_path / "a")).read_bytes() == p.read_bytes(), p.name
    back, images, contacts = read_views(tmp_path / "a")  # what the localisation gate and chain read
    assert back == rows and contacts.shape == (len(rows), 2) and images[0].shape == (120, 160, 3)


def test_read_views_gives_rgb_images_and_contacts_or_names_what_is_missing(tmp_path):
    (tmp_path / "images").mkdir()
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[..., 0] = 200  # red: read back as RGB, not OpenCV's BGR
    cv2.imwrite(str(tmp_path / "images" / "v.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    row = dict.fromkeys(VIEW_COLUMNS, "0") | {"contact_x": "0.25", "contact_y": "0.75", "image": "images/v.png"}
    with (tmp_path / "views.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, VIEW_COLUMNS)
        w.writeheader()
        w.writerow(row)
    rows, images, contacts = read_views(tmp_path)
    assert len(rows) == 1 and (images[0] == rgb).all() and contacts.tolist() == [[0.25, 0.75]]
    (tmp_path / "images" / "v.png").unlink()
    with pytest.raises(TrialsError, match=r"v.png: cannot read robot view 0"):
        read_views(tmp_path)
    with pytest.raises(TrialsError, match=r"nowhere/views.csv: cannot read the robot views"):
        read_views(tmp_path / "nowhere")


def test_views_config_is_checked():
    with pytest.raises(TrialsError, match="robot_views.views_per_cell"):
        ViewsConfig.from_params({"views_per_cell": 0})
    with pytest.raises(TrialsError, match="unknown robot_views params"):
        ViewsConfig.from_params({"views": 3})
    with pytest.raises(TrialsError, match="randomize_camera"):
        ViewsConfig.from_params({"scene": {"randomize_camera": True}})
