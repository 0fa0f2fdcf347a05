"""The front door of every ``palmcast`` command: ``status`` and a no-op ``run`` answered from a
stamp, before argparse, json, pathlib, typing or any engine module is imported.

Those imports alone cost more than the command's own work when nothing is to be done (tens of
milliseconds on a small VM; docs/engine.md, "Speed"). So when ``status`` or ``run`` has just
answered "everything up to date", the full command leaves a stamp (``evidence.py``): the exact
command (argv, working directory, the whole environment, interpreter, ``sys.path``, terminal or
not, host, kernel, CPUs) and every file and directory the command looked at, with its
(size, mtime_ns, inode, ctime_ns), and which paths it found absent. The next identical command
``stat``-s the same paths (``statmany``, on both cores for large sets); if each signature is the
same and each absent path still absent, nothing the full command could see has changed, so it
would give the same answer: the stamp replays it. ``status`` prints the stored text; a no-op
``run`` writes its run record (the stored record with this run's id and times) and prints its
lines. Anything else, or any doubt, and the full command runs as if there were no stamp.

``PALMCAST_FASTPATH=0`` turns this off; ``PALMCAST_FASTPATH=why`` says on stderr, in one line,
whether the stamp answered and if not why. Only ``os``, ``sys``, ``marshal`` and ``time`` are
imported here (all already loaded or built in), plus ``statmany`` when a stamp is
checked and ``clock`` and ``atomic`` when a run is replayed.
"""

from __future__ import annotations

import marshal
import os
import sys
import time

FORMAT = 1
STAMPS = (".palmcast", "fast")  # under the project root
KINDS = ("status", "run")
SPEC_FILE = "pipeline.yaml"
# stand-ins the full command writes into a run stamp's record and lines, replaced on replay
RUN_ID = "@@palmcast-fast:run-id@@"
STARTED = "@@palmcast-fast:started@@"
ENDED = "@@palmcast-fast:ended@@"
DURATION = "@@palmcast-fast:duration@@"  # a JSON string in the record: replaced with its quotes
DURATION_2F = "@@palmcast-fast:duration-2f@@"
HMS = "@@palmcast-fast:hh:mm:ss@@"

_started = (time.monotonic(), time.time_ns())  # this command's start, for a replayed run's record


def split_argv(argv: list[str]) -> tuple[str | None, str]:
    """(the first word that is not ``-C DIR``, or None; the ``-C`` directory or "."): the command
    word where the command line has one (``cli`` builds only that command's parser from it)."""
    i, root = 0, "."
    while i < len(argv):
        t = argv[i]
        if t == "-C":
            if i + 1 >= len(argv):
                return None, root
            root = argv[i + 1]
            i += 2
        elif t.startswith("-C"):
            root = t[2:]
            i += 1
        else:
            return t, root
    return None, root


def command_of(argv: list[str]) -> tuple[str | None, str]:
    """(the command word if it is one this door answers, the ``-C`` directory or ".")."""
    word, root = split_argv(argv)
    return (word if word in KINDS else None), root


def key_text(argv: list[str]) -> str:
    """Everything outside the file system that the command's answer could depend on, as one string."""
    try:
        cpus = tuple(sorted(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        cpus = ()
    return repr((FORMAT, sys.executable, sys.version, tuple(sys.path), sys.flags, os.getcwd(), tuple(argv),
                 tuple(sorted(os.environ.items())), os.isatty(0), os.isatty(1), os.isatty(2), tuple(os.uname()),
                 os.cpu_count(), cpus))


def find_root(start: str) -> str | None:
    """The project root as ``project.find_root`` finds it (the nearest directory holding pipeline.yaml)."""
    d = os.path.realpath(start)
    while True:
        if os.path.isfile(os.path.join(d, SPEC_FILE)):
            return d
        up = os.path.dirname(d)
        if up == d:
            return None
        d = up


def stamp_path(root: str, kind: str, key: str) -> str:
    # hash() of an int is not salted per process (that of a str is), so the name is stable
    h = hash(int.from_bytes(key.encode("utf-8", "surrogatepass"), "little")) & 0xFFFF_FFFF_FFFF
    return os.path.join(root, *STAMPS, f"{kind}-{h:012x}.bin")


def load(path: str) -> dict | None:
    from palmcast.engine.framed import unframe

    try:
        with open(path, "rb") as f:
            payload = unframe(f.read())  # a damaged stamp is never decoded (framed.py)
        stamp = marshal.loads(payload) if payload is not None else None
    except (OSError, EOFError, ValueError, TypeError):
        return None
    return stamp if isinstance(stamp, dict) and stamp.get("format") == FORMAT else None


def unchanged(stamp: dict) -> str | None:
    """None if every recorded signature holds, else what changed (the first difference found)."""
    from palmcast.engine.statmany import many

    try:
        batch = [(d, names) for d, names, _ in stamp["present"]]
        for (d, names, want), got in zip(stamp["present"], many(batch), strict=True):
            if got is None:
                return f"a file in {d} is gone or cannot be looked at"
            if got != want:
                i = next(i for i in range(len(names)) if got[32 * i:32 * i + 32] != want[32 * i:32 * i + 32])
                return f"{os.path.join(d, names[i])} changed"  # 32 bytes: four int64 per name
        for p in stamp["absent"]:
            try:
                os.stat(p)
            except (FileNotFoundError, NotADirectoryError):
                continue
            except OSError:
                return f"{p} cannot be looked at"
            return f"{p} appeared"
    except (KeyError, TypeError, ValueError, StopIteration):
        return "the stamp is damaged"
    return None


def replay_run(stamp: dict) -> str:
    """Write the no-op run's record under this run's id and times; returns the lines to print."""
    from palmcast.engine.atomic import write_atomic
    from palmcast.engine.clock import utc_iso_ms, utc_stamp_us

    t0, ns0 = _started
    rid = utc_stamp_us(ns0) + f"-{os.getpid()}"
    duration = round(time.monotonic() - t0, 4)
    record = (stamp["record"].replace(RUN_ID, rid).replace(STARTED, utc_iso_ms(ns0)).replace(ENDED, utc_iso_ms())
              .replace(f'"{DURATION}"', repr(duration)))
    write_atomic(os.path.join(stamp["runs"], f"{rid}.json"), record)
    return stamp["stdout"].replace(HMS, time.strftime("%H:%M:%S")).replace(RUN_ID, rid).replace(DURATION_2F, f"{duration:.2f}")


def answer(kind: str | None, start: str, key: str) -> tuple[int | None, str]:
    """(the exit code if a stamp answered the command, else None; why, in a few words)."""
    if kind is None:
        return None, "not a status or run command"
    root = find_root(start)
    if root is None:
        return None, "no project"
    stamp = load(stamp_path(root, kind, key))
    if stamp is None:
        return None, "no stamp for this command"
    if stamp.get("key") != key:
        return None, "the stamp is another command's"
    why = unchanged(stamp)
    if why is not None:
        return None, why
    try:
        if not isinstance(stamp["stdout"], str) or stamp["code"].__class__ is not int:
            return None, "the stamp is damaged"
        out = replay_run(stamp) if kind == "run" else stamp["stdout"]
        code = stamp["code"]
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return None, "the stamp could not be replayed"  # e.g. runs/ removed: the full command says what is wrong
    sys.stdout.write(out)
    sys.stdout.flush()
    return code, "answered from the stamp"


def main() -> None:
    """Entry point of the ``palmcast`` console script and ``python -m palmcast.engine``."""
    argv = sys.argv[1:]
    mode = os.environ.get("PALMCAST_FASTPATH", "1")
    kind, start = command_of(argv)
    key = key_text(argv) if kind is not None and mode != "0" else ""  # before the engine sets anything
    if mode != "0":
        try:
            code, why = answer(kind, start, key)
        except BrokenPipeError:  # `palmcast status | head`, as cli.entry handles it
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(0)
        except KeyboardInterrupt:
            print("palmcast: interrupted", file=sys.stderr)
            sys.exit(130)
        except Exception as e:  # noqa: BLE001 - a stamp only saves time: in any doubt the engine answers
            code, why = None, f"the stamp could not be used ({type(e).__name__}: {e})"
        if mode == "why":
            print(f"palmcast: fast path: {why}", file=sys.stderr)
        if code is not None:
            sys.exit(code)
    from palmcast.engine import evidence
    from palmcast.engine.cli import entry

    recording = kind is not None and mode != "0"
    if recording:
        evidence.start(kind, key)
    code = entry()
    if recording:
        kept = evidence.finish(code)
        if mode == "why":
            print(f"palmcast: fast path: {kept}", file=sys.stderr)
    sys.exit(code)
