"""Every file the docs, the study's declaration and the code's own text point to is in the repository.

Checked: repository paths (``docs/…``, ``palmcast/…``, ``scripts/…``, ...) and Markdown links in
README.md and docs/ (paths in pipeline.yaml, pyproject.toml, data/*.yaml and the sources of palmcast/,
stages/ and scripts/ too); and no text anywhere cites the design notes that a clone does not have.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Where a user puts a real dataset (docs/data.md): named, but not shipped.
USER_DATA = ("data/epic", "data/epic-annotations", "data/frankmocap")
NOTES = re.compile(r"FORMATS\.md|COMPONENT-NOTES|SIM-NOTES|DESIGN\.md|STYLE\.md|shared/")
PATH = re.compile(r"(?<![\w/.<{$-])((?:palmcast|docs|scripts|stages|benchmarks|tests|data|reports)/[\w./-]*[\w-])")
LINK = re.compile(r"\]\(([^)#:\s]+)(?:#[^)]*)?\)")


def _scope() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "pipeline.yaml", ROOT / "pyproject.toml",
             *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "data").glob("*.yaml"))]
    for d in ("palmcast", "stages", "scripts"):
        files += sorted(p for p in (ROOT / d).rglob("*") if p.suffix in {".py", ".sh", ".md"})
    return files


def _missing(path: Path, ref: str) -> bool:
    ref = ref.rstrip(".")
    if ref.startswith(USER_DATA) or any(c in ref for c in "*<>{}"):
        return False
    return not ((ROOT / ref).exists() or (path.parent / ref).exists())


def test_every_referenced_repository_file_exists():
    missing = []
    for path in _scope():
        for n, line in enumerate(path.read_text().splitlines(), 1):
            refs = [m.group(1) for m in PATH.finditer(line)]
            if path.suffix == ".md" and path.is_relative_to(ROOT / "docs") or path.name == "README.md":
                refs += [m.group(1) for m in LINK.finditer(line)]  # (the report template links its own outputs)
            missing += [f"{path.relative_to(ROOT)}:{n}: {r}" for r in refs if _missing(path, r)]
    assert missing == [], "\n".join(missing)


def test_no_text_cites_notes_outside_the_repository():
    cited = []
    for path in [*_scope(), *sorted((ROOT / "tests").rglob("*.py")), *sorted((ROOT / "benchmarks").glob("*.py"))]:
        if path == Path(__file__).resolve():
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            cited += [f"{path.relative_to(ROOT)}:{n}: {m.group(0)}" for m in NOTES.finditer(line)]
    assert cited == [], "\n".join(cited)
