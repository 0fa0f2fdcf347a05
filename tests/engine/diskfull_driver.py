"""Fault injection: run the engine on a small pipeline with the disk full at many points.

Run by ``test_engine_diskfull.py`` as ``unshare --user --map-root-user --mount python
diskfull_driver.py WORKDIR``: it mounts a small tmpfs (private to this process's mount
namespace), and for each fill level copies a fresh project in, fills the disk until only
that many bytes are free and runs ``status``, ``run``, ``verify`` and ``gc`` through the
CLI. Each command must exit 0, or non-zero with one ``palmcast:`` line per failure (not
a warning) that says the disk is full, and never print a traceback. Then the filler
is removed and the store must verify, hold no half-written file, and a plain run must
produce the outputs of a clean run. Prints one JSON line: {"tried", "passed", "failures"}.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from engine_helpers import write, write_spec  # noqa: E402

from palmcast.engine.cli import entry  # noqa: E402

STAGE = """
def run(ctx):
    src = ctx.inputs["x"].read_text() if "x" in ctx.inputs else ""
    d = ctx.outputs["out"]
    d.mkdir()
    for i in range(ctx.params["files"]):
        (d / f"{i}.txt").write_text((src[:64] + ctx.name) * ctx.params["rep"])
    ctx.log_metrics(files=ctx.params["files"])
"""


def make(root: Path) -> None:
    root.mkdir(parents=True, exist_ok=True)
    write_spec(root, {
        "profiles": {"smoke": {"params": {"p": {"files": 3, "rep": 600}}}},
        "stages": {
            "a": {"entry": "stages/s.py", "params": "p", "inputs": {"src": "data/in.txt"}, "outputs": ["out"]},
            "b": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "data/in.txt"}, "outputs": ["out"], "shards": 2},
            "c": {"entry": "stages/t.py", "inputs": {"a": "a.out", "b": "b.out"}, "outputs": ["out"], "publish": "reports/{profile}"},
        },
    })
    write(root, "data/in.txt", "input\n" * 200)
    write(root, "stages/s.py", STAGE)
    write(root, "stages/t.py", "import shutil\n\ndef run(ctx):\n    shutil.copytree(ctx.inputs['a'], ctx.outputs['out'])\n"
          "\ndef merge(ctx):\n    pass\n")
    (root / "stages/s.py").write_text((root / "stages/s.py").read_text() +
                                      "\n\ndef merge(ctx):\n    import shutil\n    shutil.copytree(ctx.shard_outputs[0]['out'], ctx.outputs['out'])\n")


def cli(root: Path, *args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = entry(["-C", str(root), *args])
        except BaseException:  # noqa: BLE001 - a crash is what this looks for
            import traceback

            err.write("Traceback (crash)\n" + traceback.format_exc())
            code = -1
    return code, out.getvalue(), err.getvalue()


def outputs(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted((root / "reports").rglob("*")) if p.is_file()}


def free(mnt: Path) -> int:
    s = os.statvfs(mnt)
    return s.f_bavail * s.f_frsize


def fill(mnt: Path, leave: int) -> None:
    n = max(0, free(mnt) - leave)
    with open(mnt / "filler", "wb") as f:
        while n > 0:
            k = min(n, 1 << 20)
            try:
                f.write(b"\0" * k)
                f.flush()
            except OSError:
                break
            n -= k


def check_command(name: str, code: int, err: str) -> str | None:
    if "Traceback" in err:
        return f"{name}: traceback:\n{err[-1500:]}"
    lines = [ln for ln in err.splitlines() if ln.startswith("palmcast: ") and not ln.startswith("palmcast: warning: ")]
    if code == 0:
        return None if not lines else f"{name}: exit 0 but error lines {lines}"
    # one line per failure (with -j 2 two units can fail at once), each saying why
    if code not in (1, 2) or not lines or len(lines) > 2 or not all("No space left on device" in ln for ln in lines):
        return f"{name}: exit {code}, expected one 'No space left on device' line per failure, got:\n{err[-1500:]}"
    return None


def half_written(root: Path) -> list[str]:
    tmp = root / "artifacts" / ".tmp"
    bad = [str(p) for p in root.rglob("*.tmp") if p != tmp] + [str(p) for p in root.rglob("*.old")]
    if tmp.is_dir():
        bad += [str(p) for p in tmp.iterdir()]
    return bad


def main() -> None:
    work = Path(sys.argv[1])
    mnt = work / "mnt"
    mnt.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], check=True)
    template = work / "template"
    make(template)
    clean = work / "clean"
    shutil.copytree(template, clean)
    code, _, err = cli(clean, "run", "-q")
    assert code == 0, err
    reference = outputs(clean)
    # how much a full run writes in the tmpfs: the fill levels span it
    probe = mnt / "probe"
    shutil.copytree(template, probe)
    before = free(mnt)
    assert cli(probe, "run", "-q")[0] == 0
    need = before - free(mnt)
    shutil.rmtree(probe)
    points = int(sys.argv[2]) if len(sys.argv) > 2 else 40
    levels = sorted({need * i // (points - 1) for i in range(points)})
    if os.environ.get("DISKFULL_LEVELS"):  # reproduce given points
        levels = [int(x) for x in os.environ["DISKFULL_LEVELS"].split(",")]
    failures: list[str] = []
    passed = 0
    for leave in levels:
        proj = mnt / "proj"
        shutil.rmtree(proj, ignore_errors=True)
        shutil.copytree(template, proj)
        fill(mnt, leave)
        problems = []
        for args in (["status"], ["run", "-q", "-j", "2"], ["verify"], ["gc"], ["run", "-q"]):
            code, _, err = cli(proj, *args)
            p = check_command(" ".join(args), code, err)
            if p:
                problems.append(p)
        os.unlink(mnt / "filler")
        code, _, err = cli(proj, "verify")
        if code != 0:
            problems.append(f"verify after freeing space: {err[-800:]}")
        hw = half_written(proj)
        if hw:
            problems.append(f"half-written files left: {hw[:5]}")
        code, _, err = cli(proj, "run", "-q")
        if code != 0 or outputs(proj) != reference:
            problems.append(f"run after freeing space: exit {code}, outputs { {k: len(v) for k, v in outputs(proj).items()} } != { {k: len(v) for k, v in reference.items()} }, {err[-800:]}")
        if problems:
            failures.append(f"{leave} bytes free: " + "\n".join(problems))
        else:
            passed += 1
    print(json.dumps({"tried": len(levels), "passed": passed, "need_bytes": need, "failures": failures[:5]}))


if __name__ == "__main__":
    main()
