"""The engine's own flock locks (palmcast/engine/flock.py), and a runner that never imports filelock."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from engine_helpers import env, write, write_spec


def test_the_runner_does_not_import_filelock(tmp_path):
    # filelock's at-fork handlers cost every fork of the runner about 4 ms of CPU
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"], "shards": 2}}})
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n\n\n"
          "def merge(ctx):\n    ctx.outputs['out'].write_text('m')\n")
    code = ("import sys; from palmcast.engine.cli import entry; "
            f"rc = entry(['-C', {str(tmp_path)!r}, 'run', '-q']); print(rc, 'filelock' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], env=env(), capture_output=True, text=True, timeout=120)
    assert p.stdout.split()[-2:] == ["0", "False"], p.stderr


def test_engine_lock_and_filelock_exclude_each_other(tmp_path):
    from filelock import FileLock
    from filelock import Timeout as FileLockTimeout

    from palmcast.engine.flock import Lock, LockTimeout

    path = str(tmp_path / "k.lock")
    mine = Lock(path).acquire()
    with pytest.raises(FileLockTimeout):
        FileLock(path).acquire(timeout=0)
    mine.release()
    theirs = FileLock(path)
    theirs.acquire(timeout=0)
    with pytest.raises(LockTimeout):
        Lock(path).acquire(timeout=0)
    theirs.release()
    with Lock(path).acquire(timeout=0):
        pass


def test_engine_lock_is_released_when_its_holder_dies(tmp_path):
    from palmcast.engine.flock import Lock, LockTimeout

    path = str(tmp_path / "k.lock")
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; sys.path.insert(0, sys.argv[2]); "
                               "from palmcast.engine.flock import Lock; Lock(sys.argv[1]).acquire(); "
                               "print('held', flush=True); time.sleep(60)", path, str(os.getcwd())],
                              env=env(), stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(LockTimeout):
        Lock(path).acquire(timeout=0.1)
    holder.kill()
    holder.wait()
    Lock(path).acquire(timeout=5).release()


def _blocked_on(path: str) -> bool:
    """Whether some process waits in flock(2) on ``path`` (the kernel's /proc/locks lists it with '->')."""
    ino = str(os.stat(path).st_ino)
    with open("/proc/locks") as f:
        return any("->" in ln.split() and ln.split()[-3].split(":")[-1] == ino for ln in f)


def test_engine_lock_is_exclusive_not_reentrant_and_released_once(tmp_path):
    from palmcast.engine.flock import Lock, LockTimeout

    path = str(tmp_path / "k.lock")
    a = Lock(path)
    assert not a.is_locked
    assert a.acquire(timeout=0) is a and a.is_locked
    with pytest.raises(RuntimeError, match="already held by this object"):
        a.acquire(timeout=0)  # the same object twice: refused, the lock still held
    assert a.is_locked
    with pytest.raises(LockTimeout, match="held by another process"):
        Lock(path).acquire(timeout=0)  # another open file, same process: excluded (flock)
    a.release()
    assert not a.is_locked
    a.release()  # a no-op when not held
    b = Lock(path)
    with b as held:  # __enter__ takes it
        assert held is b and b.is_locked
        with pytest.raises(LockTimeout):
            Lock(path).acquire(timeout=0)
    assert not b.is_locked  # __exit__ drops it
    b.acquire(timeout=0)
    with b:  # already held: __enter__ does not take it twice
        assert b.is_locked
    assert not b.is_locked
    Lock(path).acquire(timeout=0).release()


@pytest.mark.timeout(60)  # a hang guard
@pytest.mark.parametrize("timeout", [None, 30.0], ids=["blocking", "polling"])
def test_engine_lock_waits_for_the_holder(tmp_path, timeout):
    from palmcast.engine.flock import Lock

    path = str(tmp_path / "k.lock")
    held = Lock(path).acquire()
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from palmcast.engine.flock import Lock; "
            "t = None if sys.argv[3] == 'None' else float(sys.argv[3]); "
            "Lock(sys.argv[1]).acquire(timeout=t, poll=0.01); print('got it', flush=True)")
    waiter = subprocess.Popen([sys.executable, "-c", code, path, str(os.getcwd()), str(timeout)],
                              env=env(), stdout=subprocess.PIPE, text=True)
    if timeout is None:
        while not _blocked_on(path):  # the waiter is blocked in flock(2)
            assert waiter.poll() is None
    # (a polling waiter never blocks in the kernel: it gets the lock once released, within its timeout)
    held.release()
    assert waiter.stdout.readline().strip() == "got it"
    assert waiter.wait() == 0


def test_a_lease_protects_its_keys_until_released_and_a_dead_runs_lease_is_swept(tmp_path):
    import gc as pygc

    from palmcast.engine.lease import leased_keys, protected, take_lease
    from palmcast.engine.store import Store

    store = Store(tmp_path)

    class Owner:
        pass

    owner, other = Owner(), Owner()
    release = take_lease(owner, store, {"k1", "k2"})
    take_lease(other, store, {"k3"})
    (store.base / ".leases" / "notes.txt").write_text("not a lease")
    with protected(store) as keys:
        assert keys == {"k1", "k2", "k3"}
    release()
    with leased_keys(store) as keys:
        assert keys == {"k3"}
    del other  # the owner gone: its lease goes with it
    pygc.collect()
    with leased_keys(store) as keys:
        assert keys == set()
    # a lease file nobody holds (its run was SIGKILLed): not trusted, and removed
    stale = store.base / ".leases" / "999999.dead.json"
    stale.write_text('["k9"]')
    with leased_keys(store) as keys:
        assert keys == set()
    assert not stale.exists()
    assert sorted(p.name for p in (store.base / ".leases").iterdir()) == ["gc.lock", "notes.txt"]
    del owner


def test_an_unreadable_lease_of_a_live_run_makes_gc_keep_everything(tmp_path, capsys):
    import fcntl

    from palmcast.engine.lease import protected
    from palmcast.engine.store import Store

    store = Store(tmp_path)
    d = store.base / ".leases"
    d.mkdir(parents=True)
    for name, text in (("1.a.json", '{"not": "a list"}'), ("2.b.json", "{not json")):
        path = d / name
        path.write_text(text)
        fd = os.open(path, os.O_RDONLY)
        fcntl.flock(fd, fcntl.LOCK_EX)  # held, as by a live run
        try:
            with protected(store) as keys:
                assert keys is None  # gc keeps everything
            assert "unreadable lease of a running plan" in capsys.readouterr().err
        finally:
            os.close(fd)
            path.unlink()


@pytest.mark.timeout(60)  # a hang guard
def test_a_run_cannot_write_its_lease_while_gc_collects(tmp_path):
    from palmcast.engine.lease import leased_keys
    from palmcast.engine.store import Store

    store = Store(tmp_path)
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from palmcast.engine.lease import take_lease; "
            "from palmcast.engine.store import Store; from pathlib import Path\n"
            "class O: pass\n"
            "o = O(); take_lease(o, Store(Path(sys.argv[1])), {'new'}); print('leased', flush=True); sys.stdin.read()")
    with leased_keys(store) as keys:  # gc's lock, exclusively
        assert keys == set()
        run = subprocess.Popen([sys.executable, "-c", code, str(tmp_path), str(os.getcwd())], env=env(),
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        gc_lock = str(store.base / ".leases" / "gc.lock")
        while not _blocked_on(gc_lock):  # the run waits for gc (its shared lock on gc.lock)
            assert run.poll() is None
        assert not list((store.base / ".leases").glob("*.json"))
    assert run.stdout.readline().strip() == "leased"
    with leased_keys(store) as keys:
        assert keys == {"new"}
    run.stdin.close()
    assert run.wait() == 0
    with leased_keys(store) as keys:
        assert keys == set()


def test_a_run_leaves_no_descriptor_open(tmp_path):
    from engine_helpers import cli, write, write_spec

    write_spec(tmp_path, {"profiles": {"smoke": {"params": {"s": {"v": 1}}}},
                          "stages": {"s": {"params": "s", "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", "def run(ctx):\n    ctx.outputs['out'].write_text(str(ctx.params['v']))\n")
    assert cli(tmp_path, "run", "-q")[0] == 0  # imports and caches opened once
    before = sorted(os.listdir("/proc/self/fd"))
    for v in (2, 3):
        assert cli(tmp_path, "run", "-q", "--set", f"s.v={v}")[0] == 0
    assert sorted(os.listdir("/proc/self/fd")) == before  # the lease's descriptor closed with it
