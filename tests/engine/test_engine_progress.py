"""A stage's own ctx.progress reaches the run's output: timestamped lines with count, rate and
ETA in a log, and a table of every stage at the end."""

from __future__ import annotations

import re
import time

from engine_helpers import cli_proc, write, write_spec

from palmcast.engine.progress import (
    ProgressWriter,
    Snapshot,
    describe,
    duration,
    progress_path,
    read,
)
from palmcast.engine.reporter import summary_table

SLOW = """
import time

def run(ctx):
    for _ in ctx.progress(range(8), desc="clips"):
        time.sleep(0.25)
    ctx.outputs["out"].write_text("x")
"""


def test_eta_and_duration_format():
    assert duration(5) == "5s" and duration(80) == "1m20s" and duration(7380) == "2h03m"
    snap = Snapshot("clips", 40, 100, started=1000.0, updated=1020.0)
    assert describe(snap, now=1020.0) == "clips 40/100, 2/s, ETA 30s"
    assert describe(Snapshot("views", 1, 4, 0.0, 5.0), now=5.0) == "views 1/4, 5 s each, ETA 15s"
    assert describe(Snapshot("clips", 0, None, 0.0, 0.0), now=3.0) == "clips 0"


def test_writer_round_trips_and_records_the_last_count(tmp_path):
    p = progress_path(tmp_path / "unit.log")
    items = list(ProgressWriter(p).track(iter(range(5)), total=5, label="clips"))
    assert items == [0, 1, 2, 3, 4]
    snap = read(p)
    assert snap is not None and (snap.label, snap.done, snap.total) == ("clips", 5, 5)
    assert read(tmp_path / "absent") is None


def test_log_gets_timestamped_progress_lines_and_a_final_table(tmp_path):
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"slow": {"entry": "stages/slow.py", "outputs": ["out"]},
                                     "quick": {"entry": "stages/quick.py", "outputs": ["out"]}}})
    write(tmp_path, "stages/slow.py", SLOW)
    write(tmp_path, "stages/quick.py", "def run(ctx):\n    ctx.outputs['out'].write_text('q')\n")
    t0 = time.monotonic()
    p = cli_proc(tmp_path, "run", extra_env={"PALMCAST_PROGRESS_EVERY": "0.6"})
    assert p.returncode == 0, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    progress = [ln for ln in lines if re.fullmatch(r"\d\d:\d\d:\d\d slow clips \d/8, .*ETA \d+s \(\d+s elapsed\)", ln)]
    assert progress, p.stdout
    assert time.monotonic() - t0 < 30
    assert any(re.fullmatch(r"\d\d:\d\d:\d\d running  slow  \(never built in profile 'smoke'\)", ln) for ln in lines), p.stdout
    head = lines.index(next(ln for ln in lines if ln.startswith("stage ")))
    table = lines[head:head + 3]
    assert table[0].split() == ["stage", "action", "wall", "key"]
    assert re.fullmatch(r"slow +built +\d+\.\d s +[0-9a-f]{12}", table[1]), table
    p = cli_proc(tmp_path, "run")
    assert any(re.fullmatch(r"quick +reused +- +[0-9a-f]{12}", ln) for ln in p.stdout.splitlines()), p.stdout


def test_summary_table_aligns_columns():
    rows = summary_table({"stages": {"a": {"action": "built", "duration_s": 1.25, "key": "0123456789abcdef"},
                                     "bbbb": {"action": "reused", "key": "fedcba9876543210"}}})
    assert rows == ["stage  action   wall  key", "a      built   1.2 s  0123456789ab", "bbbb   reused      -  fedcba987654"]
