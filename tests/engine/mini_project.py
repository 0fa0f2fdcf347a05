"""A three-stage project with a directory output and a published report (issue 34's tests).

``make`` writes a directory ``d`` (three files, one in a subdirectory) from ``data/in.txt``;
``use`` reads ``make.d`` and writes ``out``, which ``report`` publishes to
``reports/{profile}/out.txt``: a damaged ``make`` artifact reused would show in the report.
"""

from __future__ import annotations

from pathlib import Path

from engine_helpers import write

SPEC = """
profiles:
  smoke:
    params: {make: {n: 3}, use: {k: 1}}
stages:
  make:
    params: make
    inputs: {src: data/in.txt}
    outputs: [d]
  use:
    params: use
    inputs: {d: make.d}
    outputs: [out]
  report:
    inputs: {x: use.out}
    outputs: [out]
    publish: reports/{profile}/out.txt
"""

MAKE = """
def run(ctx):
    d = ctx.outputs["d"]
    (d / "sub").mkdir(parents=True)
    src = ctx.inputs["src"].read_text()
    for i in range(ctx.params["n"]):
        (d / ("sub" if i == 2 else ".") / f"f{i}.txt").write_text(f"{src.strip()}-{i}-" + "x" * 40 + "\\n")
"""

USE = """
def run(ctx):
    d = ctx.inputs["d"]
    text = "".join(p.read_text() for p in sorted(d.rglob("*.txt")))
    ctx.outputs["out"].write_text(f"k={ctx.params['k']}\\n" + text)
"""

REPORT = """
def run(ctx):
    ctx.outputs["out"].write_text("report\\n" + ctx.inputs["x"].read_text())
"""


def write_mini(root: Path, spec: str = SPEC) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "pipeline.yaml").write_text(spec)
    write(root, "data/in.txt", "input-v1\n")
    write(root, "stages/make.py", MAKE)
    write(root, "stages/use.py", USE)
    write(root, "stages/report.py", REPORT)
    return root
