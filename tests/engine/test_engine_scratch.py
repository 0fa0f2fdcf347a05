"""A stage's scratch directory survives a failed build of its key (so training can resume)."""

from __future__ import annotations

from pathlib import Path

from engine_helpers import cli, write, write_spec


def test_scratch_survives_failure_and_goes_after_success(tmp_path: Path) -> None:
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {"s": {"fail": 1}}}},
                          "stages": {"s": {"params": "s", "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", """
        import os

        def run(ctx):
            seen = sorted(os.listdir(ctx.workdir))
            (ctx.workdir / f"attempt{len(seen)}").write_text("x")
            if not seen:
                raise RuntimeError("first attempt fails after writing its scratch")
            ctx.outputs["out"].write_text(",".join(seen))
        """)
    code, _, _ = cli(tmp_path, "run", "-q")
    assert code == 1
    scratch = list((tmp_path / "artifacts" / ".scratch").iterdir())
    assert len(scratch) == 1 and (scratch[0] / "attempt0").is_file()
    code, _, err = cli(tmp_path, "run", "-q")
    assert code == 0, err
    code, out, _ = cli(tmp_path, "show", "s", "--path")
    assert (Path(out.strip()) / "out").read_text() == "attempt0"  # the retry saw the first scratch
    assert not scratch[0].exists()


def test_gc_drops_the_stat_cache_entries_of_files_that_are_gone(tmp_path: Path) -> None:
    import json

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"s": {"inputs": {"x": "data/in.txt"}, "outputs": ["out"]}}})
    write(tmp_path, "data/in.txt", "x")
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text(ctx.inputs['x'].read_text())\n")
    assert cli(tmp_path, "run", "-q")[0] == 0
    cache = tmp_path / ".palmcast" / "statcache.json"
    here, gone = str(tmp_path / "data" / "in.txt"), str(tmp_path / "data" / "removed.txt")
    cache.write_text(json.dumps({"v": 2, "entries": {here: [1, 2, 3, 4, "d"], gone: [1, 2, 3, 4, "d"]}}))
    code, out, err = cli(tmp_path, "gc")
    assert code == 0, err
    assert set(json.loads(cache.read_text())["entries"]) == {here}


def test_gc_removes_the_stores_crash_leftovers_but_not_a_build_that_holds_its_lock(tmp_path: Path) -> None:
    from palmcast.engine.store import Store

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}}, "stages": {"s": {"outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n")
    assert cli(tmp_path, "run", "-q")[0] == 0
    store = Store(tmp_path)
    left, held = (store.base / ".tmp" / f"{c * 64}.123.0a0b0c0d.gone" for c in "ab")
    for d in (left, held):
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "f").write_text("leftover")
    with store.lock("b" * 64).acquire(timeout=0):  # a build of key b*64 under way
        code, out, err = cli(tmp_path, "gc")
    assert code == 0, err
    assert not left.exists() and (held / "sub" / "f").read_text() == "leftover"


def test_gc_keeps_what_the_last_run_of_a_profile_used_and_not_the_run_before(tmp_path: Path) -> None:
    from palmcast.engine.store import Store

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}}, "stages": {"s": {"outputs": ["out"]}}})
    keys = []
    for v in "12":  # two runs of one profile and settings; the code changed between them
        write(tmp_path, "stages/s.py", f"def run(ctx):\n    ctx.outputs['out'].write_text('{v}')\n")
        assert cli(tmp_path, "run", "-q")[0] == 0
        keys.append(Store(tmp_path).latest("smoke")["s"]["key"])
    first, second = keys
    assert first != second
    assert cli(tmp_path, "gc", "--keep-last", "2")[0] == 0 and Store(tmp_path).complete(first)
    code, out, err = cli(tmp_path, "gc")  # --keep-last 1
    assert code == 0, err
    assert not Store(tmp_path).complete(first) and Store(tmp_path).complete(second)


def test_gc_of_a_store_without_a_scratch_directory(tmp_path: Path) -> None:
    import shutil

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}}, "stages": {"s": {"outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n")
    assert cli(tmp_path, "run", "-q")[0] == 0
    shutil.rmtree(tmp_path / "artifacts" / ".scratch", ignore_errors=True)
    code, out, err = cli(tmp_path, "gc")
    assert code == 0, err
    assert "removed 0 artifacts and 0 orphaned scratch directories" in out


def test_gc_keeps_an_orphaned_scratch_directory_while_a_build_holds_its_lock(tmp_path: Path) -> None:
    from palmcast.engine.store import Store

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}}, "stages": {"s": {"outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n")
    assert cli(tmp_path, "run", "-q")[0] == 0
    store = Store(tmp_path)
    orphan = store.scratch("c" * 64)  # no plan builds key c*64: gc removes it unless a build holds it
    (orphan / "resume.bin").write_text("state")
    with store.lock("c" * 64).acquire(timeout=0):
        assert cli(tmp_path, "gc")[0] == 0
        assert (orphan / "resume.bin").read_text() == "state"
    code, out, err = cli(tmp_path, "gc")
    assert code == 0, err
    assert not orphan.exists() and "1 orphaned scratch director" in out
