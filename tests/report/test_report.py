"""The report's numbers equal a recount from the trials tables; the report is byte-stable."""

import csv
import re
from pathlib import Path

import pytest

from palmcast.report import ReportInputs, build, load_paper
from palmcast.report.errors import ReportError
from palmcast.report.render import summary_lines
from palmcast.report.tables import COLUMN_LABELS, METHOD_LABELS
from palmcast.trials.design import TABLE1, TABLE2, TABLE3_CONFIGS, TABLE3_GOAL
from palmcast.trials.results import read_csv

PAPER = Path(__file__).resolve().parents[2] / "data" / "paper_results.yaml"
CELL = re.compile(r"(\d+)/(\d+) · (\d+)% \[(\d+)–(\d+)\](?: · paper (\S+))?")


def _rows(trials_dirs):
    return [r for d in trials_dirs.values() for r in read_csv(d / "trials.csv")]


def _section_rows(text: str, title_prefix: str) -> dict[str, list[str]]:
    """Body rows of the Markdown table under the heading starting with ``title_prefix``."""
    part = text.split(f"### {title_prefix}", 1)[1].split("###", 1)[0]
    out = {}
    for line in part.splitlines():
        if line.startswith("| ") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            out.setdefault(cells[0], cells[1:])
    return out


def _recount(path_rows, method, table, cell, pred):
    sel = [r for r in path_rows if r["method"] == method and r["table"] == table and r["cell"] == cell]
    return sum(pred(r) for r in sel), len(sel)


def _build(trials_dirs, out):
    return build(ReportInputs("smoke", _rows(trials_dirs), load_paper(PAPER), 20,
                              stage_keys={"trials[uncond]": "abc123"}, packages={"numpy": "2"}), out)


@pytest.fixture(scope="module")
def report_text(trials_dirs, tmp_path_factory):
    return _build(trials_dirs, tmp_path_factory.mktemp("report")).read_text()


def test_report_numbers_equal_a_recount(trials_dirs, report_text):
    text = report_text
    # Recount straight from the CSV files, independently of the library.
    raw = []
    for d in trials_dirs.values():
        with open(d / "trials.csv", newline="") as f:
            raw.extend(csv.DictReader(f))
    paper = load_paper(PAPER)
    for title, cells, methods, ref in (
        ("Table 1", TABLE1, ("uncond", "uncond-30", "random", "oracle"), paper["table1"]["rows"]),
        ("Table 2", TABLE2, ("goal", "goal-30", "scene_flow", "random", "oracle"), paper["table2"]["rows"]),
    ):
        body = _section_rows(text, title)
        for m in methods:
            cells_txt = body[METHOD_LABELS[m]] if METHOD_LABELS[m] in body else None
            assert cells_txt is not None, (title, m)
            ks, ns = 0, 0
            for c, txt in zip(cells, cells_txt, strict=False):
                k, n = _recount(raw, m, c.table, c.name, lambda r: r["success"] == "1")
                got = CELL.fullmatch(txt)
                assert got, txt
                assert (int(got[1]), int(got[2])) == (k, n)
                assert int(got[3]) == round(100 * k / n)
                if m in ref:
                    assert got[6] == f"{ref[m][c.name]}%"
                ks, ns = ks + k, ns + n
            avg = CELL.fullmatch(cells_txt[len(cells)])
            assert (int(avg[1]), int(avg[2])) == (ks, ns)
    body = _section_rows(text, "Table 3")
    unc = body["Unconditioned (10 trials overall)"]
    for txt, task in zip(unc, TABLE3_CONFIGS.values(), strict=True):
        k, n = _recount(raw, "uncond", "table3", "uncond", lambda r, t=task: t in r["outcome"].split("+"))
        assert CELL.fullmatch(txt).groups()[0:2] == (str(k), str(n))
    goal = body["Goal-conditioned (10 trials each)"]
    for txt, c in zip(goal, TABLE3_GOAL, strict=True):
        k, n = _recount(raw, "goal", "table3", c.name, lambda r: r["success"] == "1")
        assert CELL.fullmatch(txt).groups()[0:2] == (str(k), str(n))
        assert CELL.fullmatch(txt)[6] == "{}/{}".format(*paper["table3"]["rows"]["goal"][c.name])
    # Failure modes: counts per method.
    fails = _section_rows(text, "Failure modes")
    for m in ("uncond", "goal", "oracle"):
        mine = [r for r in raw if r["method"] == m]
        assert fails[m][0] == str(len(mine))
        assert fails[m][1] == str(sum(r["success"] == "0" for r in mine))
        assert fails[m][2].startswith(str(sum(r["failure_mode"] == "no_contact" for r in mine)) + " (")
    # Success by action kind: open / close / move over Tables 1 and 2.
    kinds = _section_rows(text, "Success by what the task asks")
    main = {(c.table, c.name) for c in (*TABLE1, *TABLE2)}
    for m in ("uncond", "goal", "random", "oracle"):
        for txt, kind in zip(kinds[m], ("open", "close", "move"), strict=True):
            sel = [r for r in raw if r["method"] == m and (r["table"], r["cell"]) in main
                   and r["task"].startswith(kind + "_")]
            got = CELL.fullmatch(txt)
            assert got and (int(got[1]), int(got[2])) == (sum(r["success"] == "1" for r in sel), len(sel)), (m, kind)
    assert "abc123" in text and COLUMN_LABELS["open_drawer"] in text


def test_report_is_byte_stable(trials_dirs, tmp_path):
    a, b = _build(trials_dirs, tmp_path / "a").parent, _build(trials_dirs, tmp_path / "b").parent
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert {"report.md", "success_table1.png", "door_histogram.png", "failure_modes.png"} <= set(names)
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n
    assert b"Software" not in (a / "door_histogram.png").read_bytes()


def test_paired_summary_reports_the_learned_policies(report_text):
    text = report_text
    assert re.search(r"- uncond: \d+/100 vs random \d+/100 on the same seeds; exact McNemar p = \S+: better than random", text)
    assert "Oracle (scripted" in text


def test_the_summary_says_what_the_image_adds(trials_dirs, report_text):
    """Each learned model against the blind ablation on its own table's seeds, pair by pair."""
    rows = _rows(trials_dirs)
    text = report_text
    for m, table, n in (("uncond", "table1", 100), ("goal", "table2", 120)):
        mine = {r["seed"]: r["success"] == "1" for r in rows if r["method"] == m and r["table"] == table}
        blind = {r["seed"]: r["success"] == "1" for r in rows if r["method"] == "blind" and r["table"] == table}
        assert len(mine) == len(blind) == n
        got = re.search(rf"- {m} against the same model trained without images \(blind\): (\d+)/{n} vs (\d+)/{n} "
                        r"on the same seeds; exact McNemar p = (\S+): (it reads the image|no measurable gain)", text)
        assert got, m
        assert (int(got[1]), int(got[2])) == (sum(mine.values()), sum(blind.values()))
    # blind scores 0.45 against uncond's 0.5: no measurable gain at 100 pairs; remove blind and the lines go
    assert "no measurable gain from the image" in text
    without = ReportInputs("smoke", [r for r in rows if r["method"] != "blind"], load_paper(PAPER), 20)
    assert not any("trained without images" in line for line in summary_lines(without))


def test_report_rejects_unknown_methods(trials_dirs, tmp_path):
    rows = _rows(trials_dirs)
    rows[0] = {**rows[0], "method": "ours"}
    with pytest.raises(ReportError, match="unknown methods"):
        build(ReportInputs("smoke", rows, load_paper(PAPER), 20), tmp_path / "x")


def test_load_paper_names_missing_sections(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("table1: {}\n")
    with pytest.raises(ReportError, match="missing section 'table2'"):
        load_paper(p)


def test_paper_gaps_name_cells_outside_our_interval(trials_dirs):
    from palmcast.report.render import paper_gaps

    rows = _rows(trials_dirs)
    rows = [{**r, "success": "1", "failure_mode": ""} if (r["method"], r["cell"]) == ("uncond", "drawer") else r
            for r in rows]
    gaps = paper_gaps(rows, load_paper(PAPER))
    assert "table1 uncond drawer: 20/20 · 100% [84–100] is above the paper's 50%" in gaps
    assert not any(g.startswith("table1 oracle") for g in gaps)  # not in the paper


def test_forecast_figures_are_copied_and_linked(trials_dirs, tmp_path):
    figs = tmp_path / "metrics_uncond" / "trajectories"
    figs.mkdir(parents=True)
    for name in ("P01_01_3.png", "P01_01_7.png"):
        (figs / name).write_bytes(b"\x89PNG fake " + name.encode())
    out = tmp_path / "out"
    inp = ReportInputs("smoke", _rows(trials_dirs), load_paper(PAPER), 20,
                       forecasts={"uncond": sorted(figs.glob("*.png"))}, examples_per_method=1)
    text = build(inp, out).read_text()
    assert "![uncond P01_01_3](forecast_uncond_P01_01_3.png)" in text
    assert "P01_01_7" not in text  # one per variant, as asked
    assert (out / "forecast_uncond_P01_01_3.png").read_bytes() == (figs / "P01_01_3.png").read_bytes()
    assert "_No forecast figures" in _build(trials_dirs, tmp_path / "none").read_text()


def _metrics(start, hand_free, ablation=None):
    return {"methods": {"model": {"overall": {"start_mean": start}}},
            "hand_free_start": {"hand_free": {"start_mean": hand_free}}, "goal_ablation": ablation}


def test_diagnosis_table_reads_start_errors_and_the_goal_ablation(trials_dirs, tmp_path):
    from palmcast.report.tables import diagnosis_table

    assert diagnosis_table({}) is None
    ab = {"training": {"own_goal": {"ade_mean": 0.06}, "other_goal": {"ade_mean": 0.10}},
          "validation": {"own_goal": {"ade_mean": 0.099}, "other_goal": {"ade_mean": 0.11}}}
    t = diagnosis_table({"uncond": _metrics(0.0771, 0.1), "goal": _metrics(0.0824, 0.1, ab)})
    rows = {r[0]: r[1:] for r in t.rows}
    assert rows["uncond"] == ("0.077", "0.100", "–", "–")
    assert rows["goal"] == ("0.082", "0.100", "0.060 vs 0.100 (40% better)", "0.099 vs 0.110 (10% better)")
    inp = ReportInputs("smoke", _rows(trials_dirs), load_paper(PAPER), 20,
                       metrics={"goal": _metrics(0.0824, 0.1, ab)})
    text = build(inp, tmp_path).read_text()
    assert "### Why the learned policies push things" in text
    assert "| goal | 0.082 | 0.100 | 0.060 vs 0.100 (40% better) |" in text
