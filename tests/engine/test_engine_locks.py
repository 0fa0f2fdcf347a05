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
