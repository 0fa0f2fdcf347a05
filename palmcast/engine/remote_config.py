"""The remotes this machine's clone knows: ``palmcast remote add/list/remove``.

Kept in ``.palmcast/remotes.json`` (per machine, beside the caches but not one: nothing the
engine discards). A remote is a name, a URL and, for an S3-compatible store that is not AWS, an
endpoint URL. No remote ever enters a key, a manifest or a run record, and no credential is
ever written here: a URL or endpoint carrying ``user:secret@`` is refused (credentials come from
the environment or the AWS config files, as botocore looks for them).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from palmcast.engine.errors import UsageError
from palmcast.engine.jsonio import write_atomic

FILE = "remotes.json"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class RemoteSpec:
    name: str
    url: str  # an absolute directory path, or scheme://...
    endpoint_url: str | None = None

    @property
    def scheme(self) -> str:
        return self.url.split("://", 1)[0] if "://" in self.url else "file"

    def describe(self) -> str:
        at = f" at {self.endpoint_url}" if self.endpoint_url else ""
        return f"remote '{self.name}' ({self.url}{at})"


def _path(cache_dir: Path) -> Path:
    return cache_dir / FILE


def load(cache_dir: Path) -> dict[str, Any]:
    """``{"default": name or None, "remotes": {name: {"url": ..., "endpoint_url": ...}}}``."""
    p = _path(cache_dir)
    try:
        d = json.loads(p.read_bytes())
    except FileNotFoundError:
        return {"default": None, "remotes": {}}
    except (OSError, ValueError) as e:
        raise UsageError(f"{p}: unreadable remote configuration ({e}); fix or delete it and `palmcast remote add` again") from None
    ok = (isinstance(d, dict) and isinstance(d.get("remotes"), dict)
          and all(isinstance(v, dict) and isinstance(v.get("url"), str) for v in d["remotes"].values())
          and (d.get("default") is None or d.get("default") in d["remotes"]))
    if not ok:
        raise UsageError(f"{p}: remote configuration of the wrong shape; fix or delete it and `palmcast remote add` again")
    return d


def _save(cache_dir: Path, d: dict[str, Any]) -> None:
    cache_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(_path(cache_dir), json.dumps(d, indent=1, sort_keys=True) + "\n")


def _no_secret(what: str, url: str) -> None:
    rest = url.split("://", 1)[1] if "://" in url else ""
    host = rest.split("/", 1)[0]
    if "@" in host:
        raise UsageError(f"{what}: credentials in a URL would be written to {FILE}; give them through "
                         "the environment (AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY) or ~/.aws/credentials")


def normalise_url(url: str, cwd: Path) -> str:
    """The URL as stored: a directory as an absolute path, ``s3://bucket[/prefix]`` without a
    trailing slash; other fsspec schemes as given (they are checked when first used)."""
    _no_secret(f"remote URL {url!r}", url)
    if url.startswith("file://"):
        url = url[len("file://"):]
    if "://" not in url:
        if not url:
            raise UsageError("remote add: URL is empty (a directory or s3://bucket/prefix)")
        return os.path.normpath(os.path.join(os.fspath(cwd), url))
    scheme, rest = url.split("://", 1)
    if not re.fullmatch(r"[a-z][a-z0-9+.-]*", scheme):
        raise UsageError(f"remote URL {url!r}: {scheme!r} is not a URL scheme")
    rest = rest.strip("/")
    if scheme in ("s3", "s3a") and not rest:
        raise UsageError(f"remote URL {url!r}: no bucket (s3://bucket or s3://bucket/prefix)")
    return f"{scheme}://{rest}"


def add(cache_dir: Path, name: str, url: str, default: bool, endpoint_url: str | None, cwd: Path) -> RemoteSpec:
    if not _NAME.fullmatch(name):
        raise UsageError(f"remote add: name {name!r}: use letters, digits, '_', '.', '-' (at most 64, not starting with a symbol)")
    d = load(cache_dir)
    if name in d["remotes"]:
        raise UsageError(f"remote add: remote '{name}' exists ({d['remotes'][name]['url']}); `palmcast remote remove {name}` first")
    stored = normalise_url(url, cwd)
    if endpoint_url is not None:
        _no_secret(f"--endpoint-url {endpoint_url!r}", endpoint_url)
        if not re.fullmatch(r"https?://[^/\s]+/?", endpoint_url):
            raise UsageError(f"--endpoint-url {endpoint_url!r}: expected http://HOST:PORT or https://HOST")
        if not stored.startswith("s3://"):
            raise UsageError(f"--endpoint-url applies to s3:// remotes only, not {stored!r}")
        endpoint_url = endpoint_url.rstrip("/")
    d["remotes"][name] = {"url": stored, **({"endpoint_url": endpoint_url} if endpoint_url else {})}
    if default or d.get("default") is None:
        d["default"] = name
    _save(cache_dir, d)
    return RemoteSpec(name, stored, endpoint_url)


def remove(cache_dir: Path, name: str) -> None:
    d = load(cache_dir)
    if name not in d["remotes"]:
        raise UsageError(f"remote remove: no remote '{name}'{_known(d)}")
    del d["remotes"][name]
    if d.get("default") == name:
        d["default"] = next(iter(sorted(d["remotes"])), None)
    _save(cache_dir, d)


def listing(cache_dir: Path) -> list[tuple[RemoteSpec, bool]]:
    d = load(cache_dir)
    return [(RemoteSpec(n, v["url"], v.get("endpoint_url")), n == d.get("default")) for n, v in sorted(d["remotes"].items())]


def get(cache_dir: Path, name: str | None, option: str = "-r") -> RemoteSpec:
    """The named remote, or the default one; a one-line error naming the option otherwise."""
    d = load(cache_dir)
    if name is None:
        name = d.get("default")
        if name is None:
            raise UsageError("no remote configured: `palmcast remote add NAME URL` first (a directory or s3://bucket/prefix)")
    if name not in d["remotes"]:
        from palmcast.engine.spec import suggest

        raise UsageError(f"{option} {name}: no remote '{name}'" + (suggest(name, set(d["remotes"])) or _known(d)))
    v = d["remotes"][name]
    return RemoteSpec(name, v["url"], v.get("endpoint_url"))


def _known(d: dict[str, Any]) -> str:
    names = sorted(d["remotes"])
    return f" (known: {', '.join(names)})" if names else " (none configured)"
