"""Issue 34, property: whatever is done to a built store's files, ``run`` never publishes a result
other than a clean build's, and ``verify`` names every change.

Hypothesis picks, for distinct output files of the built artifacts, one mutation each (flip a
byte, truncate, add a file beside it, remove it, replace it by a symlink to a copy of the same
bytes, replace it by a hard link to a same-size file of other bytes) and whether to put the
mtimes back afterwards (``touch -r``, the file's and its directory's), on a store that a check
has vouched for or not. Then ``verify`` must exit 1 naming every mutated path, ``run`` must
publish exactly the clean report, and a second ``verify`` must find the store whole again."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest
from engine_helpers import cli, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mini_project import write_mini

from palmcast.engine.store import Store

pytestmark = pytest.mark.timeout(600)

OPS = ["flip", "truncate", "add", "remove", "symlink", "hardlink"]


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes, list[str]]:
    """A built mini project, its published report, and every output file of its artifacts (relative to the root)."""
    root = write_mini(tmp_path_factory.mktemp("clean") / "proj")
    assert run(root)["_code"] == 0
    store = Store(root)
    files = []
    for stage in ("make", "use", "report"):
        base = store.path(store.latest("smoke")[stage]["key"])
        files += sorted(os.path.relpath(p, root) for p in base.rglob("*") if p.is_file() and p.name != "manifest.json")
    return root, (root / "reports/smoke/out.txt").read_bytes(), files


def _writable(p: Path) -> None:
    os.chmod(p.parent, 0o755)
    if p.exists() and not p.is_symlink():
        os.chmod(p, 0o644)


def mutate(p: Path, op: str, aside: Path, restore: bool) -> Path:
    """Apply ``op`` to file ``p``; returns the path verify must name."""
    st, dst = p.stat(), p.parent.stat()
    _writable(p)
    named = p
    if op == "flip":
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 0x20
        p.write_bytes(bytes(data))
    elif op == "truncate":
        p.write_bytes(p.read_bytes()[: st.st_size // 2])
    elif op == "add":
        named = p.parent / f"{p.name}.extra"
        named.write_text("zz\n")
    elif op == "remove":
        p.unlink()
    elif op == "symlink":
        copy = aside / f"copy-{p.name}"
        shutil.copyfile(p, copy)
        p.unlink()
        p.symlink_to(copy)
    elif op == "hardlink":
        other = aside / f"other-{p.name}"
        data = bytearray(p.read_bytes())
        data[0] ^= 0x01
        other.write_bytes(bytes(data))
        p.unlink()
        os.link(other, p)
    if restore:
        if op in ("flip", "truncate", "hardlink"):
            os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
        os.utime(p.parent, ns=(dst.st_atime_ns, dst.st_mtime_ns))
    return named


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), vouched=st.booleans(), restore=st.booleans())
def test_no_mutation_of_the_store_is_published_or_unreported(clean, tmp_path_factory, data, vouched, restore):
    src, report, files = clean
    work = tmp_path_factory.mktemp("mut")
    root = work / "proj"
    shutil.copytree(src, root, symlinks=True)
    aside = work / "aside"
    aside.mkdir()
    if vouched:  # a check has passed and remembered every signature: the cheap path must still see the change
        time.sleep(0.15)
        assert cli(root, "status")[0] == 0
    picked = data.draw(st.lists(st.sampled_from(files), min_size=1, max_size=3, unique=True), label="files")
    ops = [data.draw(st.sampled_from(OPS), label=f"op on {f}") for f in picked]
    named = [mutate(root / f, op, aside, restore) for f, op in zip(picked, ops, strict=True)]

    code, out, err = cli(root, "verify")
    assert code == 1, (ops, out, err)
    for n in named:
        assert str(n) in out + err, (n, ops, out + err)

    rec = run(root)
    assert rec["_code"] == 0, (ops, rec["_err"], {s: a.get("error") for s, a in rec["stages"].items()})
    assert (root / "reports/smoke/out.txt").read_bytes() == report, ops
    code, out, err = cli(root, "verify")
    assert code == 0, (ops, out, err)
    shutil.rmtree(work, ignore_errors=True)
