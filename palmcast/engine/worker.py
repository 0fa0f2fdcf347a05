"""Build one unit (a stage, one shard of it, or its merge) in this process.

Run as ``python -m palmcast.engine.worker`` by the runner, one process per
unit, with a JSON job on stdin; the result is one JSON line on the original
stdout, while the stage's own stdout/stderr go to its log file. Steps:

1. take the key's lock (waiting if another run builds it); if the artifact
   appeared meanwhile, report ``reused``;
2. remove leftovers of earlier crashed builds of the key;
3. call the stage function with a ``StageContext`` whose outputs point into
   ``artifacts/.tmp/<key>.<pid>.<nonce>/``;
4. check that exactly the declared outputs exist, hash them, write
   ``manifest.json``, make files read-only, fsync, rename into place.

``PALMCAST_TEST_KILL_AT=<point>`` makes the worker SIGKILL itself at that
point (tests of crash safety); the points are listed in ``KILL_POINTS``.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import sys
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from palmcast.engine.outputs import hash_outputs, output_mtimes

_STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS})
KILL_POINTS = ("locked", "tmp", "stage", "outputs", "hashed", "manifest", "fsynced", "published")


def preload() -> None:
    """Import what every build needs, once, in the runner (forked workers inherit it, and a pool
    worker that imports nothing beyond these stays reusable: ``pool.Baseline``)."""
    import importlib.util  # noqa: F401
    import shutil  # noqa: F401

    from palmcast.engine import context, errors, flock, hashing, integrity, outputs, progress, store  # noqa: F401


def _hook(point: str) -> None:
    if os.environ.get("PALMCAST_TEST_KILL_AT") == point:
        os.kill(os.getpid(), signal.SIGKILL)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    from palmcast.engine.atomic import named

    try:
        path.write_text(json.dumps(manifest, sort_keys=True, indent=1))
    except OSError as e:  # a full disk: the line names the file
        raise named(e, path) from None


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Build the unit described by ``job`` (see runner.unit_job) and return the result record."""
    root = Path(job["root"])
    from palmcast.engine.platform_info import platform_info
    from palmcast.engine.store import Store, make_read_only, rmtree

    store = Store(root)
    key = job["key"]
    if job.get("verify_into"):
        return _verify_build(job, store)
    if not job.get("force") and store.complete(key) and store.damage(key) is None:
        return {"status": "reused", "key": key}
    lock = store.lock(key)
    t_wait = time.monotonic()
    lock.acquire()
    waited = time.monotonic() - t_wait
    tmp: Path | None = None
    try:
        _hook("locked")
        if not job.get("force") and store.complete(key) and store.damage(key) is None:
            return {"status": "reused", "key": key, "waited_s": round(waited, 3)}
        replace = bool(job.get("force")) or store.complete(key)  # a damaged artifact is swapped out
        store.clean_tmp(key)
        tmp = store.new_tmp(key)
        _hook("tmp")
        # Scratch survives a failed or killed build of this key, so a stage can resume
        # (training checkpoints each epoch there); it goes once the key is published.
        work = store.scratch(key)
        started, t0 = _now(), time.monotonic()
        from palmcast.engine.integrity import InputSnapshot

        given = dict(job["inputs"])
        for i, so in enumerate(job.get("shard_outputs") or []):
            given.update({f"shard {i} {o}": p for o, p in so.items()})
        snapshot = InputSnapshot(given)
        metrics = run_stage(job, tmp, work)
        changed = snapshot.modified(job.get("input_sources") or {}, store)
        if changed:
            from palmcast.engine.errors import StageError

            raise StageError(f"{job['unit']}: the stage modified its {changed}; stages must not write their inputs "
                             "(a damaged upstream artifact is rebuilt by the next run)")
        _hook("outputs")
        outputs = hash_outputs(tmp, job["outputs"], job["unit"], snapshot.store_inodes(job.get("input_sources") or {}))
        _hook("hashed")
        manifest = dict(job["manifest"])
        manifest.update(
            key=key,
            outputs=outputs,
            mtimes=output_mtimes(tmp, outputs),
            metrics=metrics,
            started=started,
            ended=_now(),
            duration_s=round(time.monotonic() - t0, 6),
            host=os.uname().nodename,  # = gethostname(), without importing socket into the runner
            platform=platform_info(),  # the machine that built it (a Ray node's own, not the runner's)
            pid=os.getpid(),
            log=job["log"],
        )
        _write_manifest(tmp / "manifest.json", manifest)
        _hook("manifest")
        make_read_only(tmp)
        _hook("fsynced")
        store.publish(tmp, key, replace=replace)
        tmp = None
        _hook("published")
        try:
            os.rmdir(work)  # the usual case, an empty scratch directory: one call
        except OSError:
            rmtree(work)
        return {"status": "built", "key": key, "duration_s": manifest["duration_s"], "waited_s": round(waited, 3)}
    finally:
        # a second Ctrl-C / SIGTERM must not interrupt the cleanup
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if tmp is not None:
            rmtree(tmp)
        lock.release()


def _verify_build(job: dict[str, Any], store: Any) -> dict[str, Any]:
    """Build into ``job["verify_into"]`` (outside the store) for ``palmcast verify --recompute``."""
    from palmcast.engine.store import rmtree

    dest = Path(job["verify_into"])
    tmp = store.new_tmp(job["key"] + "-verify")
    try:
        work = tmp / ".work"
        work.mkdir()
        metrics = run_stage(job, tmp, work)
        rmtree(work)
        manifest = {"key": job["key"], "outputs": hash_outputs(tmp, job["outputs"], job["unit"]), "metrics": metrics}
        (tmp / "manifest.json").write_text(json.dumps(manifest, sort_keys=True, indent=1))
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.rename(tmp, dest)
        tmp = None  # type: ignore[assignment]
        return {"status": "built", "key": job["key"]}
    finally:
        if tmp is not None:
            rmtree(tmp)


def run_stage(job: dict[str, Any], tmp: Path, work: Path) -> dict[str, Any]:
    """Import the stage module and call its function with stdout/stderr sent to the log."""
    import importlib.util

    from palmcast.engine.context import Shard, StageContext
    from palmcast.engine.progress import progress_path

    root = Path(job["root"])
    log_path = Path(job["log"])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    # No flush of the inherited streams: in a forked worker their buffers hold the runner's output.
    with open(log_path, "ab", buffering=0) as logf:  # fds 1 and 2 keep it open (a pool worker must not leak it)
        os.dup2(logf.fileno(), 1)
        os.dup2(logf.fileno(), 2)
    # fresh stream objects: never share buffers or locks with the parent's (forked) ones
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.stdin = open(os.devnull)  # noqa: SIM115
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)
    if os.fspath(root) not in sys.path:
        sys.path.insert(0, os.fspath(root))
    os.chdir(root)
    entry = root / job["entry_file"]
    modname = ".".join(Path(job["entry_file"]).with_suffix("").parts)
    spec = importlib.util.spec_from_file_location(modname, entry)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    spec.loader.exec_module(module)
    fn = getattr(module, job["function"], None)
    if not callable(fn):
        from palmcast.engine.errors import StageError

        raise StageError(f"{job['entry_file']}: no function {job['function']}(ctx) (needed by {job['unit']})")
    shard = Shard(*job["shard"]) if job.get("shard") else None
    ctx = StageContext(
        name=job["instance"],
        params=job["params"],
        inputs={k: Path(v) for k, v in job["inputs"].items()},
        outputs={o: tmp / o for o in job["outputs"]},
        input_keys=dict(job.get("input_keys", {})),
        input_params=dict(job.get("input_params", {})),
        workdir=work,
        shard=shard,
        shard_outputs=[{k: Path(v) for k, v in so.items()} for so in job.get("shard_outputs", [])],
        variant=job.get("variant"),
        log=logging.getLogger(f"palmcast.stage.{job['instance']}"),
        show_progress=False,
        progress_to=progress_path(log_path),
    )
    print(f"[palmcast] {_now()} start {job['unit']} key={job['key']}", flush=True)
    _hook("stage")
    fn(ctx)
    sys.stdout.flush()
    sys.stderr.flush()
    print(f"[palmcast] {_now()} end {job['unit']}", flush=True)
    return ctx.metrics


def _on_term(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def serve(job: dict[str, Any], result_fd: int) -> int:
    """Build ``job`` and write its result line to ``result_fd``; returns the exit code."""
    code, res = build(job)
    os.write(result_fd, (json.dumps(res) + "\n").encode())
    return code


def build(job: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    """Build ``job``: (exit code: 0 built or reused, 1 failed, 130 interrupted; the result record)."""
    signal.signal(signal.SIGTERM, _on_term)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        res = execute(job)
        code = 0
    except KeyboardInterrupt:
        res, code = {"status": "interrupted", "key": job["key"]}, 130
    except BaseException as e:  # the stage may raise anything; report it, never crash silently
        tb = traceback.format_exc()
        from palmcast.engine.errors import EngineError

        full = isinstance(e, OSError) and e.errno in _STORAGE_ERRNOS
        if not full:  # a full disk is one line, not a traceback in the log's tail
            try:
                with open(job["log"], "a") as f:
                    f.write(tb)
            except OSError:
                pass
        # bad input, said by the stage in one line (a ValueError class of its own, or the engine's
        # contract check): reported as that line; anything else is a crash and keeps the traceback tail
        bad_input = isinstance(e, EngineError) or (isinstance(e, ValueError) and type(e).__module__ != "builtins")
        if bad_input:
            msg = str(e)
        elif full:
            msg = f"{e.filename}: {e.strerror}" if e.filename else \
                f"{e.strerror} (while {job['unit']} wrote its outputs below {os.path.join(job['root'], 'artifacts', '.tmp')})"
        else:
            msg = f"{type(e).__name__}: {e}"
        res = {"status": "failed", "key": job["key"], "error": msg, "bad_input": bad_input or full,
               "traceback": tb[-4000:]}
        code = 1
    return code, res


def main() -> None:
    """Entry point: job JSON on stdin, result JSON on stdout; exit 0 built/reused, 1 failed, 130 interrupted."""
    job = json.loads(sys.stdin.buffer.read())
    result_fd = os.dup(1)
    os._exit(serve(job, result_fd))


if __name__ == "__main__":
    main()
