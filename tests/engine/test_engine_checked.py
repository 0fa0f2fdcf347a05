"""The damage check remembers artifacts that passed it (``checked``): an unchanged artifact
passes without its manifest being read, and any change to one of its files is checked in full."""

from __future__ import annotations

import json
import os
import time

import pytest
from engine_helpers import built, cli, run

from palmcast.engine.checked import CheckedArtifacts
from palmcast.engine.errors import StoreError
from palmcast.engine.hashing import RACY_NS
from palmcast.engine.store import Store


def _settle() -> None:
    time.sleep(RACY_NS / 1e9 + 0.05)  # signatures younger than RACY_NS are never remembered


def _store(root):
    return Store(root, root / ".palmcast")


def _key(root, stage):
    return Store(root).latest("smoke")[stage]["key"]


def _passed(root, stage):
    """(key, store) of ``stage`` after a full damage check that passed and was saved."""
    _settle()
    key = _key(root, stage)
    st = _store(root)
    assert st.damage(key) is None
    st.save()
    return key, st


def _no_manifest_reads(monkeypatch):
    def refuse(self, key):
        raise AssertionError(f"manifest of {key} read")

    monkeypatch.setattr(Store, "manifest", refuse)


def test_a_passed_artifact_passes_again_without_its_manifest(proj, monkeypatch):
    key, _ = _passed(proj, "shardy")  # a merge: its manifest names shard outputs too
    assert (proj / ".palmcast/checked.bin").is_file()
    again = _store(proj)
    _no_manifest_reads(monkeypatch)
    again.prefetch_checks([key])
    assert again.damage(key) is None


@pytest.mark.parametrize("how", ["resize", "remove", "manifest"])
def test_a_change_after_a_pass_is_checked_in_full(proj, how):
    key, st = _passed(proj, "mid")
    art = st.path(key)
    if how == "resize":
        os.chmod(art / "out", 0o644)
        with open(art / "out", "a") as f:
            f.write("tampered")
        want = "size differs from the manifest"
    elif how == "remove":
        os.unlink(art / "out")
        want = "missing"
    else:
        m = art / "manifest.json"
        os.chmod(m, 0o644)
        m.write_text("[]")
        want = "corrupt manifest"
    got = _store(proj).damage(key)
    assert got is not None and want in got, got


def test_same_bytes_touched_passes_and_is_remembered_anew(proj, monkeypatch):
    key, st = _passed(proj, "leaf")
    os.utime(st.path(key) / "out", ns=(1_000_000_000, 1_000_000_000))  # mtime differs from the manifest
    _settle()
    st2 = _store(proj)
    assert st2.damage(key) is None  # hashed, same digest
    st2.save()
    _no_manifest_reads(monkeypatch)
    assert _store(proj).damage(key) is None


def test_racy_artifacts_are_not_remembered(proj):
    key = _key(proj, "gen")
    art = _store(proj).path(key) / "out"
    os.chmod(art, 0o644)
    os.utime(art)  # its ctime is now: too young to vouch for
    os.chmod(art, 0o444)
    st = _store(proj)
    # the mtime now differs from the manifest: a full check hashes the file, same bytes
    assert st.damage(key) is None
    assert key not in st.checked.table


def test_damaged_cache_file_is_discarded_with_one_warning(proj, capfd):
    _settle()
    key = _key(proj, "gen")
    (proj / ".palmcast").mkdir(exist_ok=True)
    (proj / ".palmcast/checked.bin").write_bytes(b"\x00not marshal")
    assert _store(proj).damage(key) is None
    err = capfd.readouterr().err
    assert err.count("palmcast: warning:") == 1 and "checked.bin: damaged cache discarded" in err


def test_wrong_shaped_entry_falls_back_to_the_full_check():
    c = CheckedArtifacts(None, RACY_NS)
    c.table["k" * 64] = ("not", "an entry")
    assert not c.passes("/nonexistent", "k" * 64)
    c.prefetch("/nonexistent", ["k" * 64])
    assert c.previous("k" * 64) == {}  # no remembered (inode, ctime) from a wrong-shaped entry


def test_status_and_run_agree_through_the_cache(proj):
    _settle()
    for _ in range(2):  # the first status records, the second reads the cache
        code, out, err = cli(proj, "status", "--json")
        assert code == 0 and {s["state"] for s in json.loads(out)["stages"].values()} == {"up-to-date"}, err
    assert (proj / ".palmcast/checked.bin").is_file()
    f = _store(proj).path(_key(proj, "mid")) / "out"
    os.chmod(f, 0o644)
    with open(f, "a") as fh:
        fh.write("x")
    code, out, err = cli(proj, "status", "--json")
    assert json.loads(out)["stages"]["mid"]["state"] == "stale"
    rec = run(proj)
    assert "mid" in built(rec) and "damaged" in rec["stages"]["mid"]["reason"]


def test_entries_of_removed_artifacts_are_dropped_on_save(proj):
    _settle()
    st = _store(proj)
    keys = [_key(proj, s) for s in ("gen", "mid")]
    for k in keys:
        assert st.damage(k) is None
    from palmcast.engine.store import rmtree

    rmtree(st.path(keys[0]))
    st.save()
    assert set(_store(proj).checked.table) == {keys[1]}
    with pytest.raises(StoreError):
        _store(proj).manifest(keys[0])


def test_metrics_come_from_the_cache_once_an_artifact_passed_there(proj, monkeypatch):
    key = _key(proj, "shardy")
    m = _store(proj).path(key) / "manifest.json"
    data = json.loads(m.read_text())
    data["metrics"] = want = {"ade": 0.25, "cells": {"open": [3, 20]}, "n": 7}
    os.chmod(m, 0o644)
    m.write_text(json.dumps(data))
    _settle()
    st = _store(proj)
    assert st.damage(key) is None and st.metrics(key) == want  # full check: the manifest was read
    st.save()
    again = _store(proj)
    _no_manifest_reads(monkeypatch)
    again.prefetch_checks([key])
    assert again.damage(key) is None
    assert again.metrics(key) == want


def test_a_change_while_the_check_runs_is_not_vouched_for(proj, monkeypatch):
    """What is remembered is what the check saw: a manifest edited while the check hashed a
    file is read again next time (remembering signatures taken after the check would skip it)."""
    from palmcast.engine.hashing import hash_file

    key = _key(proj, "leaf")
    st = _store(proj)
    st.checked.racy_ns = 0  # nothing is too young here: the order of events is what is tested
    art = st.path(key)
    os.utime(art / "out", ns=(1_000_000_000, 1_000_000_000))  # mtime differs: the check hashes it
    m = art / "manifest.json"
    os.chmod(m, 0o644)

    def digest(p, s):  # noqa: ANN001, ANN202
        with open(m, "a") as f:
            f.write("  ")  # still valid JSON, but another file than the one the check read
        return hash_file(p, s.st_size)

    assert st.damage(key, digest) is None
    st.save()
    reads, real = [], Store.manifest

    def manifest(self, k):  # noqa: ANN001, ANN202
        reads.append(k)
        return real(self, k)

    monkeypatch.setattr(Store, "manifest", manifest)
    again = _store(proj)
    again.checked.racy_ns = 0
    assert again.damage(key) is None
    assert reads == [key]


def test_an_output_rewritten_in_place_with_its_mtime_put_back_is_hashed(proj):
    key, st = _passed(proj, "mid")
    out = st.path(key) / "out"
    before = out.stat()
    os.chmod(out, 0o644)
    out.write_text(out.read_text()[::-1])  # same size
    os.utime(out, ns=(before.st_atime_ns, before.st_mtime_ns))  # the mtime the manifest holds
    os.chmod(out, 0o444)
    got = _store(proj).damage(key)
    assert got is not None and "content differs from the manifest" in got, got


def test_a_chmod_alone_is_hashed_once_and_passes(proj, monkeypatch):
    key, st = _passed(proj, "leaf")
    out = st.path(key) / "out"
    os.chmod(out, 0o644)
    os.chmod(out, 0o444)  # the ctime moved, the bytes did not
    _settle()
    st2 = _store(proj)
    assert st2.damage(key) is None
    st2.save()
    _no_manifest_reads(monkeypatch)
    assert _store(proj).damage(key) is None  # remembered with the new signature


def test_a_signature_exactly_racy_ns_old_is_remembered_and_one_ns_younger_is_not(monkeypatch):
    now = 1_800_000_000 * 10**9
    monkeypatch.setattr(time, "time_ns", lambda: now)
    c = CheckedArtifacts(None, RACY_NS)
    edge = now - RACY_NS  # (size, mtime_ns, inode, ctime_ns) of one file
    c.record("a" * 64, [(".", ("f",), [5, edge, 7, edge])], {})
    c.record("b" * 64, [(".", ("f",), [5, edge + 1, 7, edge])], {})
    c.record("c" * 64, [(".", ("f",), [5, edge, 7, edge + 1])], {})
    assert set(c.table) == {"a" * 64}


@pytest.mark.parametrize("group", [[".", ("f",)], (".", ("f",), 1), (1, ("f",)), (".", ["f"])])
def test_an_entry_whose_directory_group_has_the_wrong_shape_is_not_valid(group):
    from palmcast.engine.checked import _valid

    assert _valid((((".", ("f",)),), (b"",), {}))
    assert not _valid(((group,), (b"",), {}))


def test_metrics_that_are_not_plain_data_keep_no_entry():
    c = CheckedArtifacts(None, RACY_NS)
    old = time.time_ns() - 10 * RACY_NS
    c.record("a" * 64, [(".", ("f",), [5, old, 7, old])], {"loss": 0.5})
    c.record("b" * 64, [(".", ("f",), [5, old, 7, old])], {"loss": object()})
    assert set(c.table) == {"a" * 64}


def test_an_entry_with_fewer_signature_values_than_files_remembers_nothing():
    from array import array

    c = CheckedArtifacts(None, RACY_NS)
    c.table["k" * 64] = (((".", ("f", "g")),), (array("q", [1, 2, 3, 4]).tobytes(),), {})
    assert c.previous("k" * 64) == {}
