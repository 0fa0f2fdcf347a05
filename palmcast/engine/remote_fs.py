"""Where a remote's bytes live: a directory (local or mounted), or an object store through fsspec
(``s3://`` by s3fs, with an endpoint URL for S3-compatible servers; other fsspec schemes as they are).

A backend knows names relative to the remote's root (``objects/ab/<digest>``,
``entries/ab/<key>.json``) and five operations, each over many names at once so that the
transfers run concurrently: ``list``, ``get_many``, ``put_many``, ``delete`` and, for large
files, ``get_file``/``put_file``. Every write is whole or absent: a directory remote writes a
temporary name and renames it, an object store's PUT is atomic. Every failure is a
``RemoteError``: one line naming the remote and the cause, never a credential.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from palmcast.engine.errors import RemoteError
from palmcast.engine.remote_config import RemoteSpec

THREADS = 16  # concurrent transfers of a directory remote (I/O bound: the GIL is released)
_SECRET_VARS = ("AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AWS_ACCESS_KEY_ID", "AWS_SECURITY_TOKEN")


def scrub(text: str) -> str:
    """``text`` with every credential value of the environment blanked (error messages of
    botocore or aiohttp are shown to the user; none may carry a secret)."""
    for v in _SECRET_VARS:
        s = os.environ.get(v)
        if s and len(s) >= 4:
            text = text.replace(s, "***")
    return text


def open_backend(spec: RemoteSpec) -> Any:
    if spec.scheme == "file":
        return DirBackend(spec)
    return FsspecBackend(spec)


class DirBackend:
    """A remote in a directory (``/path``, ``file://``; an NFS or SMB mount is the same)."""

    def __init__(self, spec: RemoteSpec) -> None:
        self.spec = spec
        self.root = spec.url

    def fail(self, cause: str) -> RemoteError:
        return RemoteError(f"{self.spec.describe()}: {cause}")

    def check(self) -> None:
        if not os.path.isdir(self.root):
            raise self.fail(f"cannot be reached: {self.root} is not a directory (create it, or mount it)")
        if not os.access(self.root, os.R_OK | os.X_OK):
            raise self.fail(f"cannot be read: permission denied on {self.root}")

    def _p(self, name: str) -> str:
        return os.path.join(self.root, name)

    def list(self, prefix: str) -> dict[str, tuple[int, float]]:
        """``{name: (size, mtime)}`` of every object below ``prefix`` (a directory name ending '/')."""
        out: dict[str, tuple[int, float]] = {}
        top = self._p(prefix)
        try:
            for dirpath, _dirs, files in os.walk(top):
                rel = os.path.relpath(dirpath, self.root).replace(os.sep, "/")
                for f in files:
                    if ".tmp." in f:
                        continue  # a write in progress (or one a crash left)
                    try:
                        st = os.stat(os.path.join(dirpath, f))
                    except FileNotFoundError:
                        continue
                    out[f"{rel}/{f}"] = (st.st_size, st.st_mtime)
        except OSError as e:
            raise self.fail(f"cannot be listed: {e.strerror} ({top})") from None
        return out

    def _get(self, name: str) -> bytes | None:
        try:
            with open(self._p(name), "rb") as f:
                return f.read()
        except FileNotFoundError:
            return None

    def get_many(self, names: list[str]) -> dict[str, bytes | None]:
        try:
            with ThreadPoolExecutor(THREADS) as ex:
                return dict(zip(names, ex.map(self._get, names), strict=True))
        except OSError as e:
            raise self.fail(f"read failed: {e.strerror} ({e.filename})") from None

    def _put(self, item: tuple[str, bytes]) -> None:
        name, data = item
        p = self._p(name)
        tmp = f"{p}.tmp.{os.getpid()}.{os.urandom(4).hex()}"
        try:
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileNotFoundError:
                os.makedirs(os.path.dirname(p), exist_ok=True)
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            try:
                os.write(fd, data) if len(data) < (1 << 30) else _write_all(fd, data)
                if name.startswith("entries/"):
                    os.fsync(fd)  # an entry is what makes an artifact visible: durable before it is
            finally:
                os.close(fd)
            os.replace(tmp, p)
        except BaseException:
            if os.path.lexists(tmp):
                os.unlink(tmp)
            raise

    def put_many(self, items: dict[str, bytes]) -> None:
        try:
            with ThreadPoolExecutor(THREADS) as ex:
                list(ex.map(self._put, items.items()))
        except OSError as e:
            raise self.fail(f"write failed: {e.strerror} ({e.filename})") from None

    def get_file(self, name: str, local: str) -> bool:
        import shutil

        try:
            shutil.copyfile(self._p(name), local)
            return True
        except FileNotFoundError:
            return False

    def put_file(self, name: str, local: str) -> None:
        with open(local, "rb") as f:
            self._put((name, f.read()))

    def delete(self, names: Iterable[str]) -> None:
        for n in names:
            try:
                os.unlink(self._p(n))
            except FileNotFoundError:
                pass


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class FsspecBackend:
    """A remote in an object store through fsspec (s3fs for ``s3://``; its batched calls run the
    requests concurrently on fsspec's event loop)."""

    def __init__(self, spec: RemoteSpec) -> None:
        self.spec = spec
        scheme, rest = spec.url.split("://", 1)
        self.root = rest
        try:
            if scheme in ("s3", "s3a"):
                import s3fs

                self.fs = s3fs.S3FileSystem(
                    endpoint_url=spec.endpoint_url, skip_instance_cache=True, use_listings_cache=False,
                    config_kwargs={"connect_timeout": 5, "read_timeout": 60, "max_pool_connections": 64,
                                   "retries": {"max_attempts": 2}})
                self.fs.retries = 3  # s3fs's own retries of a failed request (default 5, with backoff)
            else:
                import fsspec

                self.fs = fsspec.filesystem(scheme, skip_instance_cache=True)
        except ImportError as e:
            raise self.fail(f"needs {e.name}: pip install 'palmcast[remote]' (s3fs)") from None
        except ValueError as e:  # fsspec: unknown protocol
            raise self.fail(f"unsupported URL scheme '{scheme}' ({scrub(str(e))})") from None

    def fail(self, cause: str) -> RemoteError:
        return RemoteError(f"{self.spec.describe()}: {cause}")

    def _error(self, e: BaseException) -> RemoteError:
        return self.fail(classify(e))

    def _call(self, fn: Any, *a: Any, **kw: Any) -> Any:
        try:
            return fn(*a, **kw)
        except RemoteError:
            raise
        except Exception as e:  # noqa: BLE001 - botocore, aiohttp and fsspec raise many kinds; each becomes one line
            raise self._error(e) from None

    def _p(self, name: str) -> str:
        return f"{self.root}/{name}"

    def check(self) -> None:
        bucket = self.root.split("/", 1)[0]
        if hasattr(self.fs, "_call_s3"):
            from fsspec.asyn import sync

            try:
                self._call(sync, self.fs.loop, self.fs._call_s3, "head_bucket", Bucket=bucket)
            except RemoteError as e:
                if "FileNotFoundError" in str(e):  # s3fs's translation of a 404 on the bucket
                    raise self.fail(f"bucket '{bucket}' does not exist (create it first)") from None
                raise

    def list(self, prefix: str) -> dict[str, tuple[int, float]]:
        base = self._p(prefix.rstrip("/"))
        found = self._call(self.fs.find, base, detail=True)
        out: dict[str, tuple[int, float]] = {}
        cut = len(self.root) + 1
        for path, info in found.items():
            lm = info.get("LastModified") or info.get("mtime") or info.get("created") or 0
            t = lm.timestamp() if hasattr(lm, "timestamp") else float(lm)
            out[path[cut:]] = (int(info.get("size") or 0), t)
        return out

    def get_many(self, names: list[str]) -> dict[str, bytes | None]:
        if not names:
            return {}
        paths = [self._p(n) for n in names]
        got = self._call(self.fs.cat, paths, on_error="return")
        if not isinstance(got, dict):  # one path: fsspec returns the bytes
            got = {paths[0]: got}
        out: dict[str, bytes | None] = {}
        for n, p in zip(names, paths, strict=True):
            v = got.get(p)
            if isinstance(v, FileNotFoundError) or v is None:
                out[n] = None
            elif isinstance(v, BaseException):
                raise self._error(v)
            else:
                out[n] = v
        return out

    def put_many(self, items: dict[str, bytes]) -> None:
        if items:
            self._call(self.fs.pipe, {self._p(n): d for n, d in items.items()})

    def get_file(self, name: str, local: str) -> bool:
        try:
            self._call(self.fs.get_file, self._p(name), local)
            return True
        except RemoteError:
            if not self._call(self.fs.exists, self._p(name)):
                return False
            raise

    def put_file(self, name: str, local: str) -> None:
        self._call(self.fs.put_file, local, self._p(name))

    def delete(self, names: Iterable[str]) -> None:
        paths = [self._p(n) for n in names]
        if paths:
            self._call(self.fs.rm, paths)


def classify(e: BaseException) -> str:
    """One line saying why a remote call failed, without credentials: refused credentials, an
    unreachable server, a missing bucket, or the library's own first line."""
    seen: list[BaseException] = []
    x: BaseException | None = e
    while x is not None and x not in seen:  # the cause chain (s3fs wraps botocore's errors)
        seen.append(x)
        x = x.__cause__ or x.__context__
    names = {type(c).__name__ for c in seen}
    text = " ".join(str(c) for c in seen)
    codes = ("InvalidAccessKeyId", "SignatureDoesNotMatch", "AccessDenied", "ExpiredToken", "InvalidToken",
             "AuthorizationHeaderMalformed", "Forbidden", "403")
    if "NoCredentialsError" in names:
        return ("no credentials found: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or AWS_PROFILE with "
                "~/.aws/credentials")
    for c in codes:
        if c in text or c in names:
            what = c if c not in ("403", "Forbidden") else "403 Forbidden"
            return f"credentials refused ({what}); check AWS_ACCESS_KEY_ID / AWS_SECRET_ACCESS_KEY or AWS_PROFILE"
    if "NoSuchBucket" in text or ("head_bucket" in text and "404" in text):
        return "the bucket does not exist (create it first)"
    conn = ("EndpointConnectionError", "ConnectionError", "ClientConnectorError", "ConnectTimeoutError",
            "ServerDisconnectedError", "ClientOSError", "ConnectionRefusedError", "ConnectionResetError",
            "ReadTimeoutError", "TimeoutError", "ServerTimeoutError", "FSTimeoutError")
    if names & set(conn) or "Could not connect" in text:
        first = next((str(c) for c in seen if type(c).__name__ in conn and str(c)), type(e).__name__)
        return f"cannot be reached ({scrub(first.splitlines()[0])})"
    if isinstance(e, FileNotFoundError) and e.args and "bucket" in str(e).lower():
        return "the bucket does not exist (create it first)"
    line = (str(e).splitlines() or [""])[0] or type(e).__name__
    return f"request failed ({type(e).__name__}: {scrub(line)})"
