"""What a full ``status`` or ``run`` looked at, kept as the stamp that lets the next identical
command skip the engine (``fastpath.py`` replays it).

While the command runs, every path it opens or lists is noted by an audit hook
(``sys.addaudithook``: ``open``, ``os.listdir``, ``os.scandir``), every path it ``stat``-s by
wrapping ``os.stat`` and ``os.lstat`` (and so ``pathlib`` and ``os.path``), and every batch that
``statmany`` signs, in this process or in forked children, by ``statmany`` itself (it is the one
caller of ``stat`` relative to a directory descriptor). A stamp is written only when the command
offered its answer (``offer``), exited 0, printed nothing on stderr, started no other program and
kept its working directory. It holds, with its (size, mtime_ns, inode, ctime_ns) or as absent:
every noted path, each name in every listed directory, every imported module's file and every
``sys.path`` entry. Left out: the files the command wrote, ``__pycache__``, the project's
``.palmcast/`` (caches that are disposable by design, and the stamps) and ``runs/`` (each run adds
its record there), ``/proc``, ``/sys`` and ``/dev``. No stamp is written if any signature is younger
than the stat cache's racy window before the command started: an edit within one timestamp tick
of the command could otherwise go unseen.
"""

from __future__ import annotations

import marshal
import os
import sys
import time
from typing import Any

from palmcast.engine import fastpath, statmany
from palmcast.engine.hashing import RACY_NS

MAX_STAMPS = 64  # per project; the oldest go first
# Beyond this many paths a stamp saves nothing: at 4-5 us a stat, 20,000 cost more than the
# 20-40 ms of imports it skips, and recording and loading it cost more still (the EPIC
# rehearsal's 145,000 files: 10 MB, answered no faster than the engine)
MAX_PATHS = 20_000
_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
# audit events that change paths: (positions of the paths, positions of their dir_fd arguments)
_MODIFY = {"os.rename": ((0, 1), (2, 3)), "os.remove": ((0,), (1,)), "os.rmdir": ((0,), (1,)), "os.mkdir": ((0,), (2,)),
           "os.symlink": ((1,), (2,)), "os.link": ((1,), (2, 3)), "os.chmod": ((0,), (2,)), "os.chown": ((0,), (3,)),
           "os.utime": ((0,), (3,)), "os.truncate": ((0,), ()), "shutil.rmtree": ((0,), (1,)),
           "shutil.copyfile": ((1,), ()), "shutil.copymode": ((1,), ()), "shutil.copystat": ((1,), ()),
           "shutil.move": ((0, 1), ())}
_FOREIGN = {"subprocess.Popen", "os.system", "os.exec", "os.posix_spawn", "os.spawn", "os.startfile"}
_SYSTEM = ("/proc/", "/sys/", "/dev/")

_real_stat, _real_lstat = os.stat, os.lstat


class _Recorder:
    def __init__(self, kind: str, key: str) -> None:
        self.kind, self.key = kind, key  # as fastpath.main took them, before the engine ran
        self.cwd = os.getcwd()
        self.t0 = time.time_ns()
        self.seen: set[str] = set()
        self.listed: set[str] = set()
        self.written: set[str] = set()
        self.batches: list[tuple[str, tuple[str, ...]]] = []
        self.refused: str | None = None
        self.offered: dict[str, Any] | None = None
        self.stderr = sys.stderr


class _Watched:
    """sys.stderr while recording: a command that warned is not replayed (it would not warn again)."""

    def __init__(self, stream: Any, rec: _Recorder) -> None:
        self._stream, self._rec = stream, rec

    def write(self, text: str) -> int:
        if text:
            self._rec.refused = "it wrote to stderr"
        return self._stream.write(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


_rec: _Recorder | None = None
_hooked = False


def _abs(p: Any) -> str | None:
    if p is None or isinstance(p, int):
        return None
    try:
        return os.path.abspath(os.fsdecode(p))
    except (TypeError, ValueError):
        return None


def _hook(event: str, args: tuple[Any, ...]) -> None:
    r = _rec
    if r is None:
        return
    if event == "open":
        path, mode, flags = args
        p = _abs(path)
        if p is not None:
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (flags or 0) & _WRITE_FLAGS
            (r.written if writing else r.seen).add(p)
    elif event in ("os.listdir", "os.scandir"):
        p = _abs(args[0] if args and args[0] is not None else ".")
        if p is not None:
            r.listed.add(p)
    elif event in _MODIFY:
        paths, fds = _MODIFY[event]
        if any(i < len(args) and args[i] not in (None, -1) for i in fds):  # -1: none given
            r.refused = f"{event} relative to a directory descriptor"  # its path cannot be told here
        for i in paths:
            if (p := _abs(args[i] if i < len(args) else None)) is not None:
                r.written.add(p)
    elif event in _FOREIGN:
        r.refused = f"it ran another program ({event})"


def _noting(real: Any) -> Any:
    def stat(path: Any, **kw: Any) -> os.stat_result:
        r = _rec
        if r is not None and kw.get("dir_fd") is None and (p := _abs(path)) is not None:
            r.seen.add(p)
        return real(path, **kw)
    return stat


def _note_batch(batch: list[tuple[str, tuple[str, ...]]]) -> None:
    if _rec is not None:
        _rec.batches.extend(batch)


def start(kind: str, key: str) -> None:
    """Note what this process looks at from now on, for the status or run command ``kind`` whose
    ``fastpath.key_text`` is ``key``."""
    global _rec, _hooked
    _rec = _Recorder(kind, key)
    if not _hooked:
        sys.addaudithook(_hook)  # cannot be removed: it does nothing while no command is recorded
        _hooked = True
    os.stat, os.lstat = _noting(_real_stat), _noting(_real_lstat)
    statmany.observe = _note_batch
    sys.stderr = _Watched(sys.stderr, _rec)


def offer(root: os.PathLike[str] | str, stdout: str, record: str | None = None, runs: str | None = None) -> None:
    """The command's whole answer, for replay: its stdout and, for a no-op run, its record's text
    (with ``fastpath``'s stand-ins for the id and times) and the record's directory."""
    if _rec is not None:
        _rec.offered = {"root": os.fspath(root), "stdout": stdout, "record": record, "runs": runs}


def finish(code: int) -> str:
    """Stop noting; write the stamp if the command qualifies (never fails the command). Says what
    was kept, or why nothing was."""
    global _rec
    r, _rec = _rec, None
    os.stat, os.lstat = _real_stat, _real_lstat
    statmany.observe = None
    if r is None:
        return "nothing was recorded"
    sys.stderr = r.stderr
    why = (f"it exited with {code}" if code != 0 else "its answer is not one to replay" if r.offered is None
           else r.refused or ("it changed directory" if os.getcwd() != r.cwd else None))
    if why:
        return f"no stamp kept: {why}"
    try:
        stamp = _stamp(r)
    except (OSError, OverflowError, ValueError) as e:
        return f"no stamp kept: {e}"
    if isinstance(stamp, str):
        return f"no stamp kept: {stamp}"
    return "stamp kept" if _save(r, stamp) else "no stamp kept: it could not be written"


def _by_directory(r: _Recorder, root: str) -> dict[str, set[str]]:
    """Every path to vouch for, as directory -> names (kept apart: 10,000 joins and splits cost
    more than the stats)."""
    dirs: dict[str, set[str]] = {}

    def add(path: str) -> None:
        d, n = os.path.split(path)
        if n:
            dirs.setdefault(d, set()).add(n)

    for p in r.seen | r.listed:
        add(p)
    for d in r.listed:
        try:
            dirs.setdefault(d, set()).update(os.listdir(d))
        except OSError:
            pass  # gone or not a directory: its own entry says so
    for d, names in r.batches:
        dirs.setdefault(d, set()).update(names)
    for m in list(sys.modules.values()):
        if isinstance(f := getattr(m, "__file__", None), str):
            add(os.path.abspath(f))
    for p in sys.path:
        add(os.path.abspath(p))
    for p in r.written:
        d, n = os.path.split(p)
        dirs.get(d, set()).discard(n)
    own = tuple(os.path.join(root, d) for d in (".palmcast", "runs"))
    # the root's ancestors were only walked through on the way to it (pathlib's resolve stats each
    # one); their listings are not the project's, and a different path to the root shows in its own signature
    d = os.path.dirname(root)
    while (up := os.path.dirname(d)) != d:
        dirs.get(up, set()).discard(os.path.basename(d))
        d = up
    for o in own:
        dirs.get(os.path.dirname(o), set()).discard(os.path.basename(o))
    for names in dirs.values():
        names.discard("__pycache__")
    return {d: names for d, names in dirs.items() if names and not (d + os.sep).startswith(_SYSTEM)
            and "__pycache__" not in d and not any(d == o or d.startswith(o + os.sep) for o in own)}


def _stamp(r: _Recorder) -> dict[str, Any] | str:
    """The stamp's content, or why there is none (a signature too young to vouch for anything)."""
    from array import array

    assert r.offered is not None
    if (n := len(r.seen) + sum(len(names) for _, names in r.batches)) > MAX_PATHS:
        return f"it looked at {n:,} paths (beyond {MAX_PATHS:,}, their stats cost more than the imports a stamp saves)"
    batch = [(d, tuple(sorted(names))) for d, names in sorted(_by_directory(r, r.offered["root"]).items())]
    present: list[tuple[str, tuple[str, ...], bytes]] = []
    absent: list[str] = []
    newest = r.t0 - RACY_NS
    for (d, names), sig in zip(batch, statmany.many(batch), strict=True):
        if sig is None:  # some name is absent (or the directory is): sort them out one by one
            there = []
            for n in names:
                try:
                    _real_stat(os.path.join(d, n))
                    there.append(n)
                except (FileNotFoundError, NotADirectoryError):
                    absent.append(os.path.join(d, n))
            names = tuple(there)
            if not names:
                continue
            sig = statmany.sig_bytes(d, names)
        q = array("q", sig)
        if max(max(q[1::4]), max(q[3::4])) > newest:  # (size, mtime_ns, inode, ctime_ns) per name
            i = max(range(len(names)), key=lambda i: max(q[4 * i + 1], q[4 * i + 3]))
            return f"{os.path.join(d, names[i])} changed just before or during the command"
        present.append((d, names, sig))
    return {"format": fastpath.FORMAT, "key": r.key, "present": present, "absent": absent, "code": 0, **r.offered}


def _save(r: _Recorder, stamp: dict[str, Any]) -> bool:
    from pathlib import Path

    from palmcast.engine.atomic import write_atomic

    path = Path(fastpath.stamp_path(stamp["root"], r.kind, r.key))
    try:  # silent on failure: the command has said all it had to, and a stamp only saves time
        olds = sorted(path.parent.glob("*.bin"), key=lambda p: p.stat().st_mtime_ns)  # none before the first
        for old in olds[:max(0, len(olds) - MAX_STAMPS + 1)]:
            old.unlink(missing_ok=True)
        from palmcast.engine.framed import frame

        write_atomic(path, frame(marshal.dumps(stamp)))
    except OSError:
        return False
    return True
