"""status/show/dag/verify/gc, publish, optional inputs, and the import-free fast path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from engine_helpers import REPO, cli, env, run, write, write_spec

from palmcast.engine.store import Store

STAGE = """
def run(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    (d / "a.txt").write_text("A" * ctx.params["n"])
    (d / "truth.txt").write_text("truth" if "truth" in ctx.inputs else "none")
    ctx.log_metrics(n=ctx.params["n"], variant=ctx.variant)
"""


def make(root: Path) -> Path:
    write_spec(root, {
        "default_profile": "smoke",
        "profiles": {
            "smoke": {"params": {"p": {"n": 3}}, "inputs": {"rep.truth": "data/truth.txt"}},
            "paper": {"extends": "smoke", "inputs": {"rep.truth": None}},
        },
        "stages": {
            "rep": {"entry": "stages/s.py", "params": "p", "inputs": {"truth": None}, "outputs": ["out"], "publish": "reports/{profile}"},
            "var": {"entry": "stages/s.py", "params": "p", "outputs": ["out"], "foreach": {"x": {"n": 1}, "y": {"n": 2}}},
        },
    })
    write(root, "data/truth.txt", "T")
    write(root, "stages/s.py", STAGE)
    return root


def test_publish_and_optional_inputs(tmp_path):
    root = make(tmp_path)
    assert run(root)["_code"] == 0
    assert (root / "reports/smoke/truth.txt").read_text() == "truth"
    assert run(root, "--profile", "paper")["_code"] == 0
    assert (root / "reports/paper/truth.txt").read_text() == "none"  # unbound input: absent from ctx.inputs
    st = (root / "reports/smoke/a.txt").stat()
    assert run(root)["_code"] == 0
    assert (root / "reports/smoke/a.txt").stat().st_ino == st.st_ino  # no-op run does not rewrite
    (root / "reports/smoke/a.txt").write_text("tampered")
    assert run(root)["_code"] == 0
    assert (root / "reports/smoke/a.txt").read_text() == "AAA"


def test_status_reasons_and_json(tmp_path):
    root = make(tmp_path)
    code, out, _ = cli(root, "status")
    assert "stale       rep  (never built in profile 'smoke')" in out
    run(root)
    code, out, _ = cli(root, "status", "--set", "p.n=4", "--explain")
    assert "stale       rep  (param p.n changed: 3 -> 4)" in out
    code, out, _ = cli(root, "status", "--json")
    data = json.loads(out)
    assert {v["state"] for v in data["stages"].values()} == {"up-to-date"}


def test_set_replaces_a_list_param_with_a_flow_list(tmp_path):
    write_spec(tmp_path, {
        "profiles": {"smoke": {"params": {"p": {"n": 1, "size": [128, 224]}}}},
        "stages": {"a": {"entry": "stages/s.py", "params": "p", "outputs": ["out"]}},
    })
    write(tmp_path, "stages/s.py", STAGE)
    run(tmp_path)
    code, out, _ = cli(tmp_path, "status", "--explain", "--set", "p.size=[256, 448]")
    assert code == 0 and "param p.size changed: [128, 224] -> [256, 448]" in out


def test_gc_sweeps_scratch_that_no_profile_would_resume(tmp_path):
    from palmcast.engine.project import Project

    root = make(tmp_path)
    run(root)
    write(root, "data/truth.txt", "changed")  # rep's smoke key changes: a new build would resume its scratch
    project = Project.open(root)
    current = project.keymaker.keys(project.plan("smoke"))["rep"].key
    scratch = root / "artifacts" / ".scratch"
    for k in (current, "0123456789abcdef0123456789abcdef"):  # the second: a key no plan has any more
        (scratch / k).mkdir(parents=True)
        (scratch / k / "train_state.pt").write_text("state")
    code, out, _ = cli(root, "gc", "--dry-run")
    assert code == 0 and "would remove scratch 0123456789abcdef0123456789abcdef" in out and current not in out
    assert (scratch / "0123456789abcdef0123456789abcdef").is_dir()
    code, out, _ = cli(root, "gc")
    assert "removed 0 artifacts and 1 orphaned scratch directories" in out
    assert sorted(p.name for p in scratch.iterdir()) == [current]


def test_explain_chain(tmp_path):
    write_spec(tmp_path, {
        "profiles": {"smoke": {"params": {"p": {"n": 1}}}},
        "stages": {"a": {"entry": "stages/s.py", "params": "p", "outputs": ["out"]},
                   "b": {"entry": "stages/t.py", "inputs": {"x": "a.out"}, "outputs": ["out"]}},
    })
    write(tmp_path, "stages/s.py", STAGE)
    write(tmp_path, "stages/t.py", "import shutil\n\ndef run(ctx):\n    shutil.copytree(ctx.inputs['x'], ctx.outputs['out'])\n")
    run(tmp_path)
    code, out, _ = cli(tmp_path, "status", "--explain", "--set", "p.n=2")
    assert "stale       b  (input 'x' changed: a has a new key)" in out
    assert "because a is stale:" in out and "param p.n changed: 1 -> 2" in out


def test_show_and_latest_links(tmp_path):
    root = make(tmp_path)
    run(root)
    code, out, _ = cli(root, "show", "var[y]", "--json")
    info = json.loads(out)["var[y]"]
    assert info["metrics"] == {"n": 2, "variant": "y"}
    code, out, _ = cli(root, "show", "var[*]", "--path")
    paths = out.split()
    assert len(paths) == 2 and all(Path(p).is_dir() for p in paths)
    assert (root / "artifacts/latest/smoke/rep/out/a.txt").read_text() == "AAA"
    code, out, err = cli(root, "show", "rep", "--path", "--set", "p.n=9")
    assert code == 1 and "no current output" in err


def test_dag_text_and_mermaid(tmp_path):
    root = make(tmp_path)
    code, out, _ = cli(root, "dag")
    assert "rep  <- data/truth.txt" in out and "var[x]" in out
    code, out, _ = cli(root, "dag", "--mermaid")
    assert out.startswith("flowchart TD") and '["var[y]"]' in out and "-->|truth|" in out


def test_verify_detects_a_flipped_byte(tmp_path):
    root = make(tmp_path)
    run(root)
    code, out, err = cli(root, "verify")
    assert code == 0 and "artifacts verified" in out
    st = Store(root)
    key = st.latest("smoke")["rep"]["key"]
    f = st.path(key) / "out" / "a.txt"
    os.chmod(f, 0o644)
    data = bytearray(f.read_bytes())
    data[1] ^= 0x01
    f.write_bytes(bytes(data))
    code, out, err = cli(root, "verify")
    assert code == 1 and f"CORRUPT  {f}: content differs from the manifest" in err


def test_verify_recompute_proves_determinism(tmp_path):
    root = make(tmp_path)
    run(root)
    code, out, err = cli(root, "verify", "--recompute", "rep")
    assert code == 0, err
    assert "deterministic  rep" in out
    write(root, "stages/s.py", "import time\n" + STAGE.replace('"A" * ctx.params["n"]', "str(time.time_ns())"))
    run(root)
    code, out, err = cli(root, "verify", "--recompute", "rep")
    assert code == 1 and "NOT DETERMINISTIC  rep: out/a.txt" in err


def test_gc_keeps_what_latest_runs_use(tmp_path):
    root = make(tmp_path)
    run(root)
    run(root, "--set", "p.n=5")
    run(root)
    st = Store(root)
    before = set(st.keys())
    code, out, _ = cli(root, "gc", "--dry-run")
    assert code == 0 and "would remove 0 artifacts" in out  # p.n=5 is a named run (smoke+n=5): kept
    code, out, _ = cli(root, "gc", "--dry-run", "--forget", "smoke+*")
    assert code == 0 and "would remove 1 artifacts and 0 orphaned scratch directories" in out  # p.n=5's rep
    assert set(st.keys()) == before
    code, out, _ = cli(root, "gc", "--forget", "smoke+n=5")
    assert "removed 1 artifacts" in out
    rec = run(root)
    assert {s["action"] for s in rec["stages"].values()} == {"reused"}
    code, out, _ = cli(root, "verify")
    assert code == 0


def test_status_and_noop_run_never_import_heavy_modules(tmp_path):
    root = make(tmp_path)
    write(root, "stages/s.py", "import torch, mujoco, cv2  # noqa\n" + STAGE)
    probe = (
        "import sys, runpy\n"
        "from palmcast.engine.cli import entry\n"
        "for a in (['status'], ['dag'], ['run', '--dry-run'], ['show', 'rep']):\n"
        "    entry(['-C', sys.argv[1], *a])\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'mujoco', 'cv2', 'numpy'))\n"
        "print('HEAVY', heavy)\n"
    )
    p = subprocess.run([sys.executable, "-c", probe, str(root)], capture_output=True, text=True, env=env(), cwd=REPO)
    assert "HEAVY []" in p.stdout, p.stdout + p.stderr
    code, out, _ = cli(root, "status")
    assert "stale       rep" in out  # torch etc. are third-party imports: versions enter the key


def test_noop_run_imports_neither_yaml_nor_pydantic(tmp_path):
    root = make(tmp_path)
    run(root)
    probe = (
        "import sys\n"
        "from palmcast.engine.cli import entry\n"
        "entry(['-C', sys.argv[1], 'run', '-q'])\n"
        "entry(['-C', sys.argv[1], 'status'])\n"
        "print('LOADED', sorted(m for m in ('yaml', 'pydantic', 'rich', 'subprocess', 'importlib.metadata') if m in sys.modules))\n"
    )
    p = subprocess.run([sys.executable, "-c", probe, str(root)], capture_output=True, text=True, env=env(), cwd=REPO)
    assert "LOADED []" in p.stdout, p.stdout + p.stderr


def test_noop_run_imports_no_build_machinery(tmp_path):
    # issue 19: a no-op run builds nothing, so it needs neither the execute loop nor dataclasses
    # (inspect, ast, dis: about 30 ms), threading, datetime, shutil (zlib, bz2, lzma) or selectors
    root = make(tmp_path)
    run(root)
    heavy = ("dataclasses", "inspect", "threading", "datetime", "shutil", "selectors", "signal", "socket")
    probe = (
        "import sys\n"
        f"before = {{m for m in {heavy!r} if m in sys.modules}}\n"
        "from palmcast.engine.cli import entry\n"
        "rc = entry(['-C', sys.argv[1], 'run', '-q'])\n"
        f"print('LOADED', rc, sorted(m for m in {heavy!r} if m in sys.modules and m not in before))\n"
    )
    p = subprocess.run([sys.executable, "-c", probe, str(root)], capture_output=True, text=True, env=env(), cwd=REPO)
    assert "LOADED 0 []" in p.stdout, p.stdout + p.stderr


def test_clock_strings_are_those_of_datetime():
    from datetime import UTC, datetime

    from palmcast.engine.clock import utc_iso_ms, utc_stamp_us

    for ns in (0, 1_781_712_345_678_901_234, 1_781_712_345_000_000_999):
        dt = datetime.fromtimestamp(ns // 1000 / 1e6, UTC).replace(microsecond=ns // 1000 % 1_000_000)
        assert utc_iso_ms(ns) == dt.isoformat(timespec="milliseconds")
        assert utc_stamp_us(ns) == dt.strftime("%Y%m%dT%H%M%S%fZ")


def test_docs_study_example_resolves_in_both_profiles(tmp_path):
    text = (REPO / "docs/engine.md").read_text()
    block = text.split("## A study-shaped pipeline.yaml")[1].split("```yaml\n")[1].split("```")[0]
    (tmp_path / "pipeline.yaml").write_text(block)
    from palmcast.engine.project import Project

    proj = Project.open(tmp_path)
    smoke = proj.plan("smoke")
    paper = proj.plan("paper")
    assert "synthesize" in smoke.instances and "synthesize" not in paper.instances
    assert set(smoke.instances["trials[scene_flow]"].inputs) == {"calibration"}
    assert smoke.instances["evaluate[goal-30]"].inputs["model"].stage == "train[goal-30]"
    assert smoke.instances["train[goal-30]"].params["fraction"] == 0.3
    assert "truth" not in paper.instances["labels"].inputs
    assert paper.instances["clip"].inputs["epic"].path == "data/epic"
    assert "trials[goal]" in smoke.instances["report"].inputs and "metrics[uncond]" in smoke.instances["report"].inputs
    assert smoke.instances["report"].publish == {"report": "reports/smoke"}
    assert paper.instances["train[goal]"].params["d_model"] == 512


def test_independent_stages_run_in_parallel_with_j2(tmp_path):
    # No wall-time bound (that is a benchmark's job, and fails on a loaded machine): each stage
    # records its own start, then waits up to 60 s for the other stage's start before it records
    # its end. Run in parallel, both see each other and their intervals overlap; run serially, the
    # first waits alone, gives up, and the assertions below fail.
    marks = tmp_path / "marks"
    marks.mkdir()
    stage = ("import json, time\nfrom pathlib import Path\n\n"
             f"MARKS = Path({str(marks)!r})\n\n"
             "def run(ctx):\n"
             "    me, other = ctx.name, {'a': 'b', 'b': 'a'}[ctx.name]\n"
             "    (MARKS / f'{me}.start').write_text(repr(time.time()))\n"
             "    deadline = time.monotonic() + 60\n"
             "    while not (MARKS / f'{other}.start').exists() and time.monotonic() < deadline:\n"
             "        time.sleep(0.01)\n"
             "    saw = (MARKS / f'{other}.start').exists()\n"
             "    (MARKS / f'{me}.json').write_text(json.dumps({'start': float((MARKS / f'{me}.start').read_text()),\n"
             "                                                'end': time.time(), 'saw_other': saw}))\n"
             "    ctx.outputs['out'].write_text(ctx.name)\n")
    # distinct params: two identical stages would share one key, and one unit would stand for both
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {"pa": {"n": 1}, "pb": {"n": 2}}}},
                          "stages": {"a": {"entry": "stages/s.py", "params": "pa", "outputs": ["out"]},
                                     "b": {"entry": "stages/s.py", "params": "pb", "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", stage)
    rec = run(tmp_path, "-j", "2")
    assert rec["stages"]["a"]["key"] != rec["stages"]["b"]["key"]
    assert rec["_code"] == 0 and {s["action"] for s in rec["stages"].values()} == {"built"}
    a, b = (json.loads((marks / f"{n}.json").read_text()) for n in ("a", "b"))
    assert a["saw_other"] and b["saw_other"]  # each was running while the other started
    assert a["start"] < b["end"] and b["start"] < a["end"]  # the stages' own intervals overlap
    st = Store(tmp_path)
    m = {n: st.manifest(s["key"]) for n, s in rec["stages"].items()}
    assert m["a"]["started"] < m["b"]["ended"] and m["b"]["started"] < m["a"]["ended"]  # and the engine's record says so


def test_dry_run_says_what_and_why_and_builds_nothing(tmp_path):
    root = make(tmp_path)
    code, out, _ = cli(root, "run", "--dry-run")
    assert code == 0 and "run      rep  (never built in profile 'smoke')" in out
    assert not Store(root).keys()


def test_stage_leaving_a_child_behind_does_not_hang_the_run(tmp_path):
    # No wall-time bound (a loaded machine breaks any): the child lives for 5 minutes and then
    # leaves a file. A run that waited for the child would end after that file exists.
    marks = tmp_path / "marks"
    marks.mkdir()
    stage = ("import os, time\n\n"
             f"MARKS = {str(marks)!r}\n\n"
             "def run(ctx):\n    if os.fork() == 0:\n"
             "        open(os.path.join(MARKS, 'child.pid'), 'w').write(str(os.getpid()))\n"
             "        time.sleep(300)\n"
             "        open(os.path.join(MARKS, 'child.done'), 'w').close()\n"
             "        os._exit(0)\n"
             "    while not os.path.exists(os.path.join(MARKS, 'child.pid')):\n        time.sleep(0.01)\n"
             "    ctx.outputs['out'].write_text('x')\n")
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}}, "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", stage)
    rec = run(tmp_path)
    pid = int((marks / "child.pid").read_text())
    try:
        assert rec["_code"] == 0 and rec["stages"]["a"]["action"] == "built"
        assert not (marks / "child.done").exists()  # the run returned before the child's end
    finally:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
