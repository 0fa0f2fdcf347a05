"""The report's text: honest rates, one p-value format, short label-quality and calibration
tables with the whole records in JSON next to the report."""

from __future__ import annotations

import json
import re

from palmcast.report.sections import calibration_section, label_quality_section
from palmcast.report.tables import fmt_p, fmt_rate

QUALITY = {
    "clips_in": 200, "clips_kept": 193, "frames_detected_fraction": 0.9171,
    "rejections": {"egomotion_failed": 4, "gap_too_long": 1, "too_many_missing": 2, "bad_hand": 0},
    "hands": {"left": 45, "right": 148}, "naming": {"epic": 23},
    "truth": {"palm_px_frame1": {"max": 20.1, "mean": 1.83, "median": 1.463, "n": 1239, "p90": 3.356},
              "rot_deg_per_frame": {"max": 13.95, "mean": 5.5, "median": 5.274, "n": 1239, "p90": 8.658},
              "clips": 193, "hand_mismatch": 0},
}


def test_rates_never_round_to_all_or_nothing():
    assert fmt_rate(219, 220) == "99.5%" and fmt_rate(220, 220) == "100%"
    assert fmt_rate(1, 300) == "0.3%" and fmt_rate(0, 300) == "0%"
    assert fmt_rate(44, 100) == "44%" and fmt_rate(9999, 10000) == "99.99%"


def test_one_p_value_format():
    assert fmt_p(3.7e-11) == "3.7e-11" and fmt_p(0.013) == "0.013" and fmt_p(1.0) == "1"


def test_report_prints_every_p_value_one_way(trials_dirs, tmp_path):
    from test_report import _build

    text = _build(trials_dirs, tmp_path).read_text()
    assert "< 1e-6" not in text
    summary = set(re.findall(r"exact McNemar p = (\S+):", text))
    table = {ln.split("|")[6].strip() for ln in text.splitlines() if ln.startswith("| uncond | random |")}
    assert summary and table and table <= summary  # the same number, printed the same way, in both


def test_label_quality_is_a_short_table_with_the_rest_in_json(tmp_path):
    text = label_quality_section(QUALITY, tmp_path)
    assert "193 of 200 clips kept; rejected: 4 egomotion failed, 1 gap too long, 2 too many missing" in text
    assert "| palm position in frame-1 coordinates (px) | 1.463 | 3.356 | 20.1 | 1239 |" in text
    assert "naming" not in text and "hands.left" not in text and "bad hand" not in text
    assert len([ln for ln in text.splitlines() if ln.startswith("| ")]) == 3
    assert json.loads((tmp_path / "label_quality.json").read_text()) == QUALITY
    assert "[label_quality.json](label_quality.json)" in text


def test_calibration_is_each_figure_against_its_limit(tmp_path):
    calib = {"image_size": [320, 240], "gate_passed": True,
             "figures": {"intrinsics_rms_px": 0.0865, "truth_position_m": 0.0002, "verify_rms_px": 0.06, "verify_position_m": 0.0},
             "limits": {"intrinsics_rms_px": 0.5, "truth_position_m": 0.01, "verify_rms_px": 0.5, "verify_position_m": 0.01}}
    text = calibration_section(calib, tmp_path)
    assert "image 320×240 px; gate passed" in text
    assert "| intrinsics_rms_px | 0.0865 | 0.5 | 17% |" in text
    assert "2 of 2 figures within their limits (largest: verify_rms_px at 12% of its limit)" in text
    assert "| verify_" not in text
    assert json.loads((tmp_path / "calibration.json").read_text()) == calib


def test_recordings_are_copied_next_to_the_report_and_linked(tmp_path):
    from palmcast.report.sections import recordings_section

    src = tmp_path / "src"
    src.mkdir()
    (src / "oracle_table1_drawer_0.rrd").write_bytes(b"RRF2fake")
    rows = [{"file": "oracle_table1_drawer_0.rrd", "path": src / "oracle_table1_drawer_0.rrd", "table": "table1",
             "cell": "drawer", "index": "0", "task": "open_top_drawer", "success": "0", "failure_mode": "no_contact"}]
    out = tmp_path / "out"
    out.mkdir()
    text = recordings_section({"oracle": rows}, out)
    assert (out / "recordings" / "oracle_table1_drawer_0.rrd").read_bytes() == b"RRF2fake"
    assert "- **oracle** table1/drawer#0 (open_top_drawer, failed: no contact): " \
           "[recordings/oracle_table1_drawer_0.rrd](recordings/oracle_table1_drawer_0.rrd)" in text
    assert "rerun FILE.rrd" in text
    assert recordings_section({}, out).startswith("_No recordings")
