"""Helpers for the remote tests: a local S3 server (moto's standalone server, on 127.0.0.1 with a
free port), a TCP relay in front of it that a test can kill mid-push, and fresh clones."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

CREDS = {"AWS_ACCESS_KEY_ID": "palmcast-test-key", "AWS_SECRET_ACCESS_KEY": "palmcast-test-secret-0f9e8d",
         "AWS_DEFAULT_REGION": "us-east-1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, proc: subprocess.Popen | None = None, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the S3 server exited with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


class S3Server:
    """``python -m moto.server`` on 127.0.0.1:<free port>; stopped by ``stop``."""

    def __init__(self, auth_after: int | None = None) -> None:
        pytest.importorskip("moto")
        self.port = free_port()
        env = {**os.environ, **CREDS}
        if auth_after is not None:  # moto checks credentials after this many requests (IAM)
            env["INITIAL_NO_AUTH_ACTION_COUNT"] = str(auth_after)
        self.proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(self.port)],
                                     env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_port(self.port, self.proc)
        self.url = f"http://127.0.0.1:{self.port}"

    def client(self, service: str = "s3", **creds: str) -> Any:
        import boto3

        c = {"aws_access_key_id": CREDS["AWS_ACCESS_KEY_ID"], "aws_secret_access_key": CREDS["AWS_SECRET_ACCESS_KEY"], **creds}
        return boto3.client(service, endpoint_url=self.url, region_name="us-east-1", **c)

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait()


class Relay:
    """A TCP relay 127.0.0.1:<port> -> target; ``kill`` drops every connection and stops listening
    (to the client, the server died), ``start`` listens again on the same port."""

    def __init__(self, target: int) -> None:
        self.target = target
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.conns: list[socket.socket] = []
        self.lock = threading.Lock()
        self.start()

    def start(self) -> None:
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", self.port))
        self.srv.listen(64)
        self.alive = True
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        srv = self.srv
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            try:
                u = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                c.close()
                continue
            with self.lock:
                self.conns += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        finally:
            for s in (a, b):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def kill(self) -> None:
        self.alive = False
        try:
            self.srv.shutdown(socket.SHUT_RDWR)  # wakes the blocked accept (close alone does not, on Linux)
        except OSError:
            pass
        self.srv.close()
        with self.lock:
            for s in self.conns:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass
            self.conns.clear()


def clone(src: Path, dest: Path) -> Path:
    """A fresh clone of ``src``: its files, none of its store, records, caches or remotes."""
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns("artifacts", "runs", ".palmcast", "counts.log", "reports"))
    return dest


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {os.path.relpath(p, root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
