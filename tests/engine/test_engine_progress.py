"""A stage's own ctx.progress reaches the run's output: timestamped lines with count, rate and
ETA in a log, and a table of every stage at the end."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from engine_helpers import cli_proc, env, write, write_spec

from palmcast.engine.progress import (
    WRITE_EVERY_S,
    ProgressWriter,
    Snapshot,
    describe,
    duration,
    progress_path,
    read,
)
from palmcast.engine.reporter import summary_table

SLOW = """
import os, time

RUNNER = os.getppid()  # a worker whose runner is gone stops holding (no orphan spins on)

def run(ctx):
    for i in ctx.progress(range(8), desc="clips"):
        if i < 3:  # apart by more than the writer's WRITE_EVERY_S, so that the count 3 is written
            time.sleep(PAUSE)
        while i == 3 and not os.path.exists("go") and os.getppid() == RUNNER:  # until the test saw a progress line
            time.sleep(0.02)
    ctx.outputs["out"].write_text("x")
""".replace("PAUSE", str(WRITE_EVERY_S + 0.05))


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


@pytest.mark.timeout(120)  # a hang guard: no progress line ever printed holds the stage
def test_log_gets_timestamped_progress_lines_and_a_final_table(tmp_path):
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"slow": {"entry": "stages/slow.py", "outputs": ["out"]},
                                     "quick": {"entry": "stages/quick.py", "outputs": ["out"]}}})
    write(tmp_path, "stages/slow.py", SLOW)
    write(tmp_path, "stages/quick.py", "def run(ctx):\n    ctx.outputs['out'].write_text('q')\n")
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(tmp_path), "run"], text=True,
                            env={**env(), "PALMCAST_PROGRESS_EVERY": "0.6"}, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines = []
    try:
        for ln in proc.stdout:  # the stage holds at clip 3 until a progress line has come
            lines.append(ln.rstrip("\n"))
            if re.fullmatch(r"\d\d:\d\d:\d\d slow clips 3/8, .*ETA \d+s \(\d+s elapsed\)", lines[-1]):
                (tmp_path / "go").write_text("")
        err = proc.stderr.read()
    finally:
        (tmp_path / "go").write_text("")
    assert proc.wait() == 0, "\n".join(lines) + err
    assert (tmp_path / "go").exists(), lines
    assert any(re.fullmatch(r"\d\d:\d\d:\d\d running  slow  \(never built in profile 'smoke'\)", ln) for ln in lines), lines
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
