"""The small study-shaped project that the engine tests build: its spec, stages and helpers.

A module of its own (not conftest.py) so that test files can import it by a name no other
test directory's conftest shadows.
"""

from __future__ import annotations

from pathlib import Path

from engine_helpers import write, write_spec

COUNT = """
import os
def count(name):
    with open(os.path.join(os.environ["PALMCAST_ROOT"], "counts.log"), "a") as f:
        f.write(name + "\\n")
"""


def base_spec() -> dict:
    return {
        "default_profile": "smoke",
        "profiles": {
            "smoke": {
                "params": {"gen": {"n": 2}, "mid": {"m": 1}, "leaf": {"k": 1}, "side": {"s": 1}, "shardy": {"count": 2, "w": 1}, "fan": {"f": 1}},
            },
            "other": {"extends": "smoke", "params": {"leaf": {"k": 7}}},
        },
        "stages": {
            "gen": {"params": "gen", "inputs": {"src": "data/in.txt"}, "deps": ["data/template.txt"], "outputs": ["out"]},
            "mid": {"params": "mid", "inputs": {"x": "gen.out"}, "outputs": ["out"]},
            "leaf": {"params": "leaf", "inputs": {"x": "mid.out"}, "outputs": ["out"]},
            "side": {"params": "side", "outputs": ["out"]},
            "fan": {"params": "fan", "inputs": {"x": "mid.out"}, "outputs": ["out"], "foreach": {"a": {"f": 2}, "b": {"f": 3}}},
            "shardy": {"params": "shardy", "inputs": {"x": "gen.out"}, "outputs": ["out"], "shards": "shardy.count"},
        },
    }


def write_base(root: Path) -> None:
    write_spec(root, base_spec())
    write(root, "data/in.txt", "input-v1\n")
    write(root, "data/template.txt", "T={}\n")
    write(root, "lib/__init__.py", "")
    write(root, "lib/count.py", COUNT)
    write(root, "lib/deep.py", '"""Deep helper."""\n\n\ndef suffix():\n    # a comment\n    return "-deep1"\n')
    write(root, "lib/util.py", "from lib.deep import suffix\n\n\ndef tag(s):\n    return s + suffix()\n")
    write(root, "lib/unused.py", "X = 1\n")
    write(root, "stages/gen.py", """
        from pathlib import Path
        from lib.count import count

        def run(ctx):
            count("gen")
            t = Path("data/template.txt").read_text()
            ctx.outputs["out"].write_text(t.format(ctx.inputs["src"].read_text() * ctx.params["n"]))
        """)
    write(root, "stages/mid.py", """
        from lib.count import count
        from lib.util import tag

        def run(ctx):
            count("mid")
            ctx.outputs["out"].write_text(tag(ctx.inputs["x"].read_text()) + str(ctx.params["m"]))
        """)
    write(root, "stages/leaf.py", """
        from lib.count import count

        def run(ctx):
            count("leaf")
            src = next(iter(ctx.inputs.values()))
            ctx.outputs["out"].write_text(src.read_text() + str(ctx.params["k"]))
        """)
    write(root, "stages/side.py", """
        from lib.count import count

        def run(ctx):
            count("side")
            ctx.outputs["out"].write_text(str(ctx.params["s"]))
        """)
    write(root, "stages/fan.py", """
        from lib.count import count

        def run(ctx):
            count(ctx.name)
            ctx.outputs["out"].write_text(ctx.variant + str(ctx.params["f"]) + ctx.inputs["x"].read_text())
        """)
    write(root, "stages/shardy.py", """
        import json
        from lib.count import count

        def run(ctx):
            count(f"shardy#{ctx.shard.index}")
            d = ctx.outputs["out"]
            d.mkdir()
            (d / f"{ctx.shard.index}.txt").write_text(ctx.inputs["x"].read_text() * ctx.params["w"])

        def merge(ctx):
            count("shardy#merge")
            parts = [sorted(s["out"].iterdir())[0].read_text() for s in ctx.shard_outputs]
            ctx.outputs["out"].write_text(json.dumps(parts))
        """)
