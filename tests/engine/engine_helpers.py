"""Helpers for engine tests: write tiny projects, run the CLI, read run records."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]


def write(root: Path, rel: str, text: str) -> Path:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(textwrap.dedent(text))
    return p


def write_spec(root: Path, spec: dict[str, Any]) -> None:
    (root / "pipeline.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])
    e.pop("PALMCAST_TEST_KILL_AT", None)
    return e


def cli(root: Path, *args: str) -> tuple[int, str, str]:
    """Run ``palmcast -C root args`` in this process; (exit code, stdout, stderr)."""
    from palmcast.engine.cli import entry

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = entry(["-C", str(root), *args])
    return code, out.getvalue(), err.getvalue()


def cli_proc(root: Path, *args: str, extra_env: dict[str, str] | None = None, **kw: Any) -> subprocess.CompletedProcess:
    e = env()
    e.update(extra_env or {})
    return subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), *args], capture_output=True, text=True, env=e, **kw)


def run(root: Path, *args: str) -> dict[str, Any]:
    """``palmcast run --json`` in-process; returns the run record (asserts it printed one)."""
    code, out, err = cli(root, "run", "--json", "-q", *args)
    rec = json.loads(out)
    rec["_code"], rec["_err"] = code, err
    return rec


def built(rec: dict[str, Any]) -> set[str]:
    return {n for n, s in rec["stages"].items() if s["action"] == "built"}


def counts(root: Path) -> dict[str, int]:
    """How many times each stage function executed (stages append to counts.log)."""
    p = root / "counts.log"
    out: dict[str, int] = {}
    if p.exists():
        for line in p.read_text().split():
            out[line] = out.get(line, 0) + 1
    return out
