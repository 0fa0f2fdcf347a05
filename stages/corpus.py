"""Stage `corpus`: randomised renders of this world's scenes with free dense labels (kind, part, depth).

No inputs: the smoke world's scene builder is the source (never a robot scene, never the Panda).
Output ``corpus``: ``images.npy``, ``kinds.npy``, ``parts.npy``, ``depth.npy``, ``scenes.csv``
(layout in `palmcast.pretrain.corpus`). Params: `palmcast.pretrain.corpus.CorpusParams`.
Sharded by scene (round-robin); ``merge`` restores the scene order.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "1")  # Mesa llvmpipe: one thread per shard process renders fastest

from palmcast.engine import StageContext  # noqa: E402
from palmcast.pretrain.corpus import CorpusParams, merge_corpus, render_corpus  # noqa: E402


def run(ctx: StageContext) -> None:
    p = CorpusParams.from_params(dict(ctx.params))
    scenes = list(range(p.scenes))
    if ctx.shard is not None:
        scenes = ctx.shard.take(scenes)
    ctx.log_metrics(**render_corpus(p, scenes, Path(ctx.outputs["corpus"]),
                                    lambda it: ctx.progress(it, len(scenes), "scenes")))


def merge(ctx: StageContext) -> None:
    ctx.log_metrics(**merge_corpus([Path(s["corpus"]) for s in ctx.shard_outputs], Path(ctx.outputs["corpus"])))
