"""The README's "Changing one thing" walkthrough and its command table, run on the built tiny study
(`smoke` read as `tiny`, epochs 40 as 2, so that it builds in minutes), each output checked for the
shape the README and docs/engine.md describe (issue 35). The commands that need nothing built:
tests/layout/test_doc_commands.py."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.e2e.tiny_study import palmcast

pytestmark = pytest.mark.slow

README = Path(__file__).resolve().parents[2] / "README.md"


def walkthrough() -> list[str]:
    """The command lines of the README's walkthrough block, comments dropped."""
    text = README.read_text()
    block = text[text.index("## Changing one thing"):].split("```bash\n", 1)[1].split("```", 1)[0]
    return [ln.split("  #")[0].strip() for ln in block.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def as_tiny(line: str) -> list[str]:
    import shlex

    line = line.replace("smoke", "tiny").replace("epochs=40", "epochs=2")
    words = shlex.split(line)
    if words[:2] == ["palmcast", "run"]:  # the README's run is of the default profile, smoke
        words += ["--profile", "tiny", "-j", "2"]
    return words


def test_the_walkthrough_runs_as_the_readme_says(study_copy):
    root, _ = study_copy
    lines = walkthrough()
    assert [ln.split()[:2] for ln in lines] == [["palmcast", "run"], ["ls", "reports/smoke+train.epochs=40/report.md"],
                                                ["palmcast", "diff"], ["palmcast", "diff"], ["palmcast", "runs"],
                                                ["palmcast", "gc"], ["palmcast", "gc"], ["rm", "-r"]]
    out: dict[int, str] = {}
    for i, line in enumerate(lines):
        words = as_tiny(line)
        if words[0] == "ls":
            assert (root / words[1]).is_file(), words
            continue
        if words[0] == "rm":
            import shutil

            shutil.rmtree(root / words[2])
            continue
        proc = palmcast(root, *words[1:])
        assert proc.returncode == 0, (words, proc.stderr[-2000:])
        out[i] = proc.stdout
    assert re.search(r"ok: \d+ built, \d+ reused in [\d.]+ s \(record runs/\S+\.json; published as 'tiny\+train\.epochs=2'\)",
                     out[0]), out[0][-500:]
    for i in (2, 3):  # by name, and by KEY=VALUE set against tiny (not smoke): the one parameter differs
        assert out[i].startswith("# diff: A = tiny, B = ") and "| train.train.epochs | 3 | 2 |" in out[i], out[i][:800]
        params = out[i].split("## Parameters")[1].split("## Metrics")[0]
        assert params.count("\n| ") == 2, params  # the header and one row (the rule starts "|---")
    runs = out[4].splitlines()
    assert len(runs) == 1 and "tiny+train.epochs=2" in runs[0] and "train.train.epochs=2" in runs[0]
    assert re.search(r"^would remove \w+$", out[5], re.M) and "would remove" in out[5].splitlines()[-1]
    assert out[6].splitlines()[-1].startswith("removed ")
    assert not (root / "artifacts/latest/tiny+train.epochs=2.json").exists()
    proc = palmcast(root, "diff", "tiny", "tiny+train.epochs=2", "--json")  # the name still resolves to its record
    assert proc.returncode == 0 and json.loads(proc.stdout)["params"], proc.stderr


def test_the_command_table_on_a_built_study(study_copy):
    root, _ = study_copy
    status = palmcast(root, "status", "--profile", "tiny")
    assert status.returncode == 0 and all(ln.startswith("up to date  ") for ln in status.stdout.splitlines())
    dag = palmcast(root, "dag", "--profile", "tiny", "--mermaid")
    assert dag.stdout.startswith("flowchart TD\n") and "class " in dag.stdout and " fresh" in dag.stdout
    show = palmcast(root, "show", "report", "--profile", "tiny")
    assert re.match(r"report\n  key:     \w{32}\n  path:    artifacts/\w\w/\w{32}\n  params: ", show.stdout), show.stdout
    assert "\n  output:  report -> artifacts/" in show.stdout and "\n  metric:  " in show.stdout
    path = palmcast(root, "show", "report", "--path", "--profile", "tiny").stdout.strip()
    assert (Path(path) / "report" / "report.md").is_file()  # --path: the artifact directory, outputs below it
    runs = palmcast(root, "runs", "--profile", "tiny")
    assert runs.returncode == 0 and "report: " in runs.stdout
    verify = palmcast(root, "verify")
    assert verify.returncode == 0 and re.fullmatch(r"ok: \d+ artifacts verified\n", verify.stdout)
    gc = palmcast(root, "gc", "--dry-run")
    assert gc.returncode == 0 and gc.stdout.splitlines()[-1].startswith("would remove ")
    missing = palmcast(root, "show", "report", "--path", "--profile", "tiny", "--set", "report.examples_per_method=3")
    assert missing.returncode == 1
    assert "run `palmcast run report --profile tiny --set report.examples_per_method=3` first" in missing.stderr
