"""The commands the README and docs/engine.md show, held to the program (issue 35).

Cheap checks, run in a copy of the repository without a store or data (nothing is built):
- every option of every subcommand is in docs/engine.md's synopsis, and every option the README's
  command table names exists;
- each example error line of docs/engine.md and docs/data.md that the study's pipeline.yaml can
  produce is what the command prints, line for line;
- docs/dag.md is what `palmcast dag --mermaid` prints in a fresh clone, for smoke and paper;
- `show trian` suggests `train` first, as docs/engine.md says.
The walkthrough and the table's commands on a built study: tests/e2e/test_doc_walkthrough.py.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
IGNORE = shutil.ignore_patterns(".venv", ".git", "artifacts", "runs", "reports", ".palmcast", "__pycache__",
                                ".pytest_cache", ".ruff_cache", ".hypothesis", "epic", "epic-*", "frankmocap",
                                "hand_inputs")


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The repository as a fresh clone has it: no store, no run, no real data."""
    root = tmp_path_factory.mktemp("clone") / "repo"
    shutil.copytree(ROOT, root, ignore=IGNORE)
    return root


def palmcast(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root), PALMCAST_FASTPATH="0")
    return subprocess.run([sys.executable, "-m", "palmcast.engine", *args], cwd=root, capture_output=True,
                          text=True, env=env, timeout=600)


def _options(command: str) -> list[list[str]]:
    """The option strings of each optional argument of ``command`` (-h left out)."""
    from palmcast.engine.cli import build_parser

    parser = build_parser(command)
    todo = [next(a for a in parser._actions if a.dest == "command").choices[command]]  # noqa: SLF001
    out = []
    while todo:  # a command with verbs of its own (remote add/list/remove): their options too
        sub = todo.pop()
        out += [a.option_strings for a in sub._actions if a.option_strings and a.dest != "help"]  # noqa: SLF001
        todo += [p for a in sub._actions if a.choices and isinstance(a.choices, dict)  # noqa: SLF001
                 for p in a.choices.values() if hasattr(p, "_actions")]
    return out


def _synopsis() -> dict[str, str]:
    text = (ROOT / "docs/engine.md").read_text()
    block = text.split("```", 2)[1]
    out: dict[str, str] = {}
    last = None
    for line in block.splitlines():
        m = re.match(r"palmcast (\w+) ", line)
        if m:
            last = m[1]
            out[last] = line
        elif last and line.startswith(" "):
            out[last] += " " + line.strip()
    return out


COMMANDS = ["run", "status", "dag", "show", "verify", "gc", "runs", "diff"]


@pytest.mark.parametrize("command", COMMANDS)
def test_engine_md_synopsis_lists_every_option(command):
    line = _synopsis()[command]
    for strings in _options(command):
        assert any(re.search(rf"(?<![\w-]){re.escape(s)}(?![\w-])", line) for s in strings), (command, strings, line)


def test_readme_command_table_names_only_options_that_exist():
    rows = [ln for ln in (ROOT / "README.md").read_text().splitlines() if ln.startswith("| `palmcast ")]
    assert len(rows) >= len(COMMANDS)
    for row in rows:
        command = row.split()[2].strip("`")
        known = {s for strings in _options(command) for s in strings}
        for flag in re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", row.split("|")[2] + row.split("|")[1]):
            if flag in ("-j", "-k", "-q", "-n", "-p", "-C") or flag.startswith("--"):
                assert flag in known | {"-C"}, (command, flag, row)


# example lines of the docs -> the command that prints them (in the clone, nothing built)
ENGINE_LINES = {
    "palmcast: --set train.train.lrr: profile 'smoke' has no parameter 'train.train.lrr' (did you mean "
    "'train.train.lr' or 'train.train' or 'train.train.seed'?)": ["status", "--set", "train.train.lrr=1"],
    "palmcast: --set trials.seed: expected int >= 0, got true (bool)": ["status", "--set", "trials.seed=yes"],
    "palmcast: --set train.train.epochs: expected int >= 1, got 'abc' (str)": ["status", "--set", "train.train.epochs=abc"],
    "palmcast: --set features.device: expected device (auto, cpu, cuda or cuda:N), got 'gpu' (str)":
        ["status", "--set", "features.device=gpu"],
    "palmcast: --profile smok: unknown profile 'smok' (did you mean 'smoke' or 'sim'?)": ["status", "--profile", "smok"],
}


def _doc_lines(page: str) -> str:
    return (ROOT / page).read_text()


@pytest.mark.parametrize(("line", "args"), list(ENGINE_LINES.items()), ids=[a[-1] for a in ENGINE_LINES.values()])
def test_engine_md_example_errors_are_what_the_command_prints(clone, line, args):
    assert line in _doc_lines("docs/engine.md"), line
    proc = palmcast(clone, *args)
    assert proc.returncode == 2 and proc.stderr.strip() == line, proc.stderr


def test_show_suggests_the_stage_first(clone):
    proc = palmcast(clone, "show", "trian")
    assert proc.returncode == 2
    assert "(did you mean 'train' or " in proc.stderr and "show trian` suggests `train`" in _doc_lines("docs/engine.md")


def _binding_line(clone: Path) -> int:
    return next(i for i, ln in enumerate((clone / "pipeline.yaml").read_text().splitlines(), 1)
                if ln.strip() == "labels.hands: data/frankmocap")


def test_paper_status_before_frankmocap_waits_naming_the_binding(clone):
    (clone / "data" / "epic").mkdir()
    (clone / "data" / "epic-annotations").mkdir()
    try:
        proc = palmcast(clone, "status", "--profile", "paper")
        run = palmcast(clone, "run", "--profile", "paper", "-q")
    finally:
        shutil.rmtree(clone / "data" / "epic")
        shutil.rmtree(clone / "data" / "epic-annotations")
    assert proc.returncode == 0, proc.stderr
    n = _binding_line(clone)
    waiting = (f"waiting     labels  (waiting for input 'hands': data/frankmocap does not exist yet (bound at "
               f"pipeline.yaml:{n}: profiles.paper.inputs.labels.hands))")
    assert waiting in proc.stdout.splitlines() and "waiting     features  (waiting for labels)" in proc.stdout
    flat = " ".join(_doc_lines("docs/data.md").split())
    assert " ".join(f"`{waiting}`".split()) in flat  # the recipe's step 1 and the mistakes table quote it
    failure = (f"palmcast: pipeline.yaml:{n}: profiles.paper.inputs.labels.hands: data/frankmocap does not exist "
               "(input 'hands' of stage labels; create it, or bind the input to another path)")
    assert run.returncode == 2 and failure in run.stderr.splitlines() and f"`{failure}`" in flat, run.stderr


@pytest.mark.parametrize("sets", [["--set", "clip.epic=/datasets/EPIC-KITCHENS"], ["--set", "labels.image_size=[456, 256]"]])
def test_the_overrides_data_md_names_are_accepted(clone, sets):
    proc = palmcast(clone, "status", "--profile", "paper", *sets)
    assert proc.returncode == 0 and proc.stdout.startswith("waiting     clip"), proc.stderr
    if "clip.epic" in sets[1]:
        assert "/datasets/EPIC-KITCHENS does not exist yet (bound at --set clip.epic)" in proc.stdout
    assert sets[1].split("=")[0] in _doc_lines("docs/data.md")


def test_a_wrong_image_size_is_the_line_data_md_shows(clone):
    proc = palmcast(clone, "status", "--profile", "paper", "--set", "labels.image_size=456x256")
    line = "palmcast: --set labels.image_size: expected list[int >= 1] len 2 | null, got '456x256' (str)"
    assert proc.returncode == 2 and proc.stderr.strip() == line
    assert line.replace("|", "\\|") in _doc_lines("docs/data.md")


def test_the_cpu_note_is_the_line_data_md_shows(clone):
    from palmcast.engine.devices import local_cuda

    if local_cuda()[0]:
        pytest.skip("torch sees a CUDA device here: no note to show")
    proc = palmcast(clone, "run", "--profile", "paper", "--dry-run")
    note = next(ln for ln in proc.stderr.splitlines() if "sized for a GPU" in ln)
    shown = re.sub(r"\(torch [^)]*\)", "(torch 2.13.0+cpu is built without CUDA)", note)
    assert f"`{shown}`" in _doc_lines("docs/data.md")


def _mermaid_blocks() -> list[str]:
    return re.findall(r"```mermaid\n(.*?)```", _doc_lines("docs/dag.md"), re.S)


def test_dag_md_is_what_dag_mermaid_prints(clone):
    smoke, paper = _mermaid_blocks()
    assert palmcast(clone, "dag", "--mermaid").stdout == smoke
    proc = palmcast(clone, "dag", "--mermaid", "--profile", "paper")
    assert proc.stdout == paper and "stages not marked" in proc.stderr
