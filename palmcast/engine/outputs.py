"""What a build wrote: its declared outputs checked, hashed and timed for the manifest.

An output is a regular file or a directory of regular files and directories. Refused, each
with one line naming the output and the path: a missing or undeclared output, a symlink, a
special file (FIFO, socket, device: a FIFO output failed as ``NotADirectoryError``, and one
inside a directory was left out of the manifest but kept in the store), and a hard link to a
file outside the build (the engine makes outputs read-only, so it made that outside file
read-only too). A hard link to a file of one of the build's store inputs is accepted (the
synthesize merge links its shards' files): that file is in the store already, read-only and
listed by its own manifest.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISLNK, "a symlink"))


def kind(mode: int) -> str:
    """What a non-regular, non-directory file is, in words."""
    return next((w for test, w in _KINDS if test(mode)), "not a regular file")


def hash_outputs(tmp: Path, outputs: list[str], unit: str, store_inodes: frozenset[int] = frozenset()) -> dict[str, Any]:
    """Digests of the declared outputs; raises ``StageError`` on missing, undeclared or refused ones.
    ``store_inodes``: the inodes of the build's store inputs, which an output may hard-link."""
    from palmcast.engine.errors import StageError
    from palmcast.engine.hashing import digest_json, hash_file

    present = {e.name for e in os.scandir(tmp)} - {".work"}
    missing = [o for o in outputs if o not in present]
    extra = sorted(present - set(outputs))
    if missing:
        raise StageError(f"{unit}: declared output(s) {missing} were not written (declared: {outputs})")
    if extra:
        raise StageError(f"{unit}: wrote undeclared output(s) {extra} (declared: {outputs}); declare them under 'outputs:' or write them elsewhere")
    out: dict[str, Any] = {}
    links: dict[int, list[tuple[str, int]]] = {}  # inode -> (path, nlink) of each hard-linked output file
    for o in outputs:
        p = tmp / o
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            raise StageError(f"{unit}: output '{o}' is a symlink; outputs must be regular files or directories")
        if stat.S_ISREG(st.st_mode):
            if st.st_nlink > 1:
                links.setdefault(st.st_ino, []).append((os.fspath(p), st.st_nlink))
            out[o] = {"type": "file", "size": st.st_size, "digest": hash_file(p, st.st_size)}
            continue
        if not stat.S_ISDIR(st.st_mode):
            raise StageError(f"{unit}: output '{o}' is {kind(st.st_mode)}; outputs must be regular files or directories")
        files: dict[str, list[Any]] = {}
        for dirpath, dirnames, filenames in os.walk(p):
            for n in dirnames + filenames:
                full = os.path.join(dirpath, n)
                fst = os.lstat(full)
                if stat.S_ISDIR(fst.st_mode):
                    continue
                if stat.S_ISLNK(fst.st_mode):
                    raise StageError(f"{unit}: output '{o}' contains a symlink {full}; outputs must be regular files")
                if not stat.S_ISREG(fst.st_mode):
                    raise StageError(f"{unit}: output '{o}' contains {kind(fst.st_mode)} {full}; outputs must be regular files")
                if fst.st_nlink > 1:
                    links.setdefault(fst.st_ino, []).append((full, fst.st_nlink))
                files[Path(full).relative_to(p).as_posix()] = [fst.st_size, None]
        for rel in sorted(files):
            files[rel][1] = hash_file(p / rel, files[rel][0])
        files = dict(sorted(files.items()))
        out[o] = {"type": "dir", "digest": digest_json([[r, s, d] for r, (s, d) in files.items()]), "files": files}
    for ino, seen in links.items():
        path, nlink = seen[0]
        if ino not in store_inodes and nlink > len(seen):
            raise StageError(f"{unit}: output {path} is a hard link to a file outside the build ({nlink} links, "
                             f"{len(seen)} of them in its outputs); write a copy")
    return out


def output_mtimes(tmp: Path, outputs: dict[str, Any]) -> dict[str, int]:
    """``{"out" or "out/rel": mtime_ns}``: what a reuse checks cheaply (``Store.damage``)."""
    out: dict[str, int] = {}
    for o, rec in outputs.items():
        for rel in [""] if rec["type"] == "file" else rec["files"]:
            name = f"{o}/{rel}" if rel else o
            out[name] = os.stat(tmp / name).st_mtime_ns
    return out
