"""statmany: file signatures in one batch, split between forked children for large batches."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from palmcast.engine import statmany


def _tree(root: Path, dirs: int = 4, files: int = 25) -> list[tuple[str, tuple[str, ...]]]:
    batch = []
    for d in range(dirs):
        p = root / f"d{d}"
        p.mkdir()
        names = tuple(f"f{i:03d}" for i in range(files))
        for n in names:
            (p / n).write_bytes(b"x" * (d + len(n)))
        batch.append((str(p), names))
    return batch


@pytest.fixture
def forking(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Batches of 10 files or more are split (pytest-xdist's worker has threads of its own:
    the child here only stats and writes, so the check is waived), and forks are counted."""
    monkeypatch.setattr(statmany, "PARALLEL_MIN_FILES", 10)
    monkeypatch.setattr(statmany, "_single_threaded", lambda: True)
    monkeypatch.delenv("PALMCAST_STAT_WORKERS", raising=False)
    forks: list[int] = []
    real = os.fork

    def fork() -> int:
        forks.append(1)
        return real()

    monkeypatch.setattr(os, "fork", fork)
    return forks


def test_parallel_equals_serial(tmp_path: Path, forking: list[int]) -> None:
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores to split a batch")
    batch = _tree(tmp_path)
    want = [statmany.sig_bytes(d, n) for d, n in batch]
    assert statmany.many(batch) == want
    assert forking, "a batch above the threshold was not split"
    assert len(want[0]) == 25 * 4 * 8  # four int64 per file


def test_missing_file_reads_as_none(tmp_path: Path, forking: list[int]) -> None:
    batch = _tree(tmp_path)
    os.unlink(os.path.join(batch[2][0], batch[2][1][7]))
    got = statmany.many(batch)
    assert got[2] is None
    assert got[:2] == [statmany.sig_bytes(d, n) for d, n in batch[:2]]


def _in_children(monkeypatch: pytest.MonkeyPatch, act) -> None:  # noqa: ANN001
    """Run ``act()`` in each child before it stats its share."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores to split a batch")
    parent, real = os.getpid(), statmany._serial

    def serial(share):  # noqa: ANN001, ANN202
        if os.getpid() != parent:
            act()
        return real(share)

    monkeypatch.setattr(statmany, "_serial", serial)


def test_dead_child_share_done_again(tmp_path: Path, forking: list[int], monkeypatch: pytest.MonkeyPatch) -> None:
    batch = _tree(tmp_path)
    want = [statmany.sig_bytes(d, n) for d, n in batch]
    _in_children(monkeypatch, lambda: os._exit(3))  # the child dies before it sends anything
    assert statmany.many(batch) == want
    assert forking


def test_a_change_shows(tmp_path: Path, forking: list[int]) -> None:
    batch = _tree(tmp_path)
    before = statmany.many(batch)
    p = os.path.join(batch[3][0], batch[3][1][0])
    st = os.stat(p)
    with open(p, "r+b") as f:  # same size, mtime restored: only ctime changes
        f.write(b"y")
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = statmany.many(batch)
    assert after[:3] == before[:3] and after[3] != before[3]


def test_when_not_to_fork(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(statmany, "_single_threaded", lambda: True)
    monkeypatch.setenv("PALMCAST_STAT_WORKERS", "1")
    assert statmany.workers_for(10**6) == 1
    monkeypatch.delenv("PALMCAST_STAT_WORKERS")
    assert statmany.workers_for(statmany.PARALLEL_MIN_FILES - 1) == 1
    if len(os.sched_getaffinity(0)) >= 2:
        assert statmany.workers_for(10**6) >= 2
    monkeypatch.undo()
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not statmany._single_threaded()
        assert statmany.workers_for(10**6) == 1
    finally:
        stop.set()
        t.join()


def test_a_signal_ends_the_child_and_never_runs_the_callers_cleanup(tmp_path, forking, monkeypatch):
    """A SIGINT delivered to the child (as Ctrl-C reaches the whole process group) ends it by the
    default action; its share is done in the parent, and no KeyboardInterrupt is raised there."""
    import signal

    batch = _tree(tmp_path)
    want = [statmany.sig_bytes(d, n) for d, n in batch]
    _in_children(monkeypatch, lambda: os.kill(os.getpid(), signal.SIGINT))

    def cleanup(signum, frame):  # noqa: ANN001, ANN202
        (tmp_path / f"cleanup-ran-in-{os.getpid()}").touch()  # what a caller's handler might do

    previous = signal.signal(signal.SIGINT, cleanup)
    try:
        assert statmany.many(batch) == want
        assert signal.getsignal(signal.SIGINT) is cleanup
    finally:
        signal.signal(signal.SIGINT, previous)
    assert not list(tmp_path.glob("cleanup-ran-in-*"))
    assert not signal.pthread_sigmask(signal.SIG_BLOCK, set())  # nothing left blocked here


@pytest.mark.parametrize("shape", [(1, 60), (2, 1), (3, 0), (5, 13)])
def test_shares_cover_every_file_once_in_order(shape):
    dirs, files = shape
    batch = [(f"/d{i}", tuple(f"f{j}" for j in range(files + i))) for i in range(dirs)]
    for n in (2, 3, 4):
        shares, owner = statmany._shares(batch, n)
        assert 1 <= len(shares) <= n and all(shares)
        pieces = [p for sh in shares for p in sh]
        assert len(pieces) == len(owner)
        for i, (d, names) in enumerate(batch):
            assert [x for (pd, ns), o in zip(pieces, owner, strict=True) if o == i for x in ns] == list(names)
            assert all(pd == d for (pd, _), o in zip(pieces, owner, strict=True) if o == i)


def test_one_large_directory_is_split_too(tmp_path, forking):
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores to split a batch")
    batch = _tree(tmp_path, dirs=1, files=40)
    assert statmany.many(batch) == [statmany.sig_bytes(*batch[0])]
    assert forking
