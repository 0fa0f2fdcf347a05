"""A stage that refuses its input says so in one line; a crash keeps its traceback tail."""

from __future__ import annotations

from pathlib import Path

import pytest
from engine_helpers import cli, write, write_spec

STAGE = """
class InputError(ValueError):
    pass

def run(ctx):
    if ctx.params["how"] == "refuse":
        raise InputError("data/x.pkl: refuses to load global posix.system")
    {}["crash"]
"""


@pytest.mark.parametrize("how", ["refuse", "crash"])
def test_refused_input_is_one_line_and_a_crash_shows_its_tail(tmp_path: Path, how: str) -> None:
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {"p": {"how": how}}}},
                          "stages": {"one": {"entry": "stages/s.py", "params": "p", "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", STAGE)
    code, out, err = cli(tmp_path, "run")
    assert code == 1
    assert [ln.split("  ")[0] for ln in out.splitlines()] == ["running", "FAILED"]  # the message is said once
    lines = err.splitlines()
    if how == "refuse":
        assert len(lines) == 1, err
        assert lines[0].startswith("palmcast: stage one failed: data/x.pkl: refuses to load global posix.system; log: ")
    else:
        assert lines[0].startswith("palmcast: stage one failed: KeyError: 'crash'; log: ")
        assert any("Traceback" in ln or 'File "' in ln for ln in lines[1:])  # a bug: where it happened
    assert not list((tmp_path / "artifacts").glob("??/*/manifest.json"))  # nothing published
