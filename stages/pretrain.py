"""Stage `pretrain`: the world backbone, pretrained on the corpus's free dense labels, then frozen.

Inputs: ``corpus`` (stage corpus) and ``robot_views`` (the trials' views with their part maps:
scored, never trained on). Output ``backbone``: ``backbone.pt`` (a plain state dict of
`palmcast.features.world_net.WorldNet`), ``card.json`` / ``card.md`` (corpus, params, pretext
IoUs on held-out renders and robot views) and ``parts.png`` (predicted parts on both).
Params: `palmcast.pretrain.fit.PretrainParams`. The procedure: `palmcast.pretrain.fit`.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from palmcast.engine import StageContext
from palmcast.pretrain.card import card_markdown, parts_figure, robot_scores, robot_view_samples
from palmcast.pretrain.corpus import corpus_metrics, read_corpus
from palmcast.pretrain.fit import PretrainParams, pretrain, save, split_scenes
from palmcast.runtime.threads import pin_threads


def run(ctx: StageContext) -> None:
    p = PretrainParams.from_params(dict(ctx.params))
    pin_threads(p.threads)
    corpus_dir, views = Path(ctx.inputs["corpus"]), Path(ctx.inputs["robot_views"])
    corpus = read_corpus(corpus_dir)
    with (corpus_dir / "scenes.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    scenes = np.array([int(r["scene"]) for r in rows])
    model, metrics = pretrain(corpus, scenes, p, lambda it: ctx.progress(it, p.epochs, "epochs"))
    canvas = tuple(int(v) for v in corpus["images"].shape[1:3])
    metrics["robot_views"] = robot_scores(model, views, canvas)
    out = Path(ctx.outputs["backbone"])
    save(model, out / "backbone.pt")
    card = {"arch": "world_mobilenet_v2", "params": p.__dict__, "canvas": list(canvas),
            "corpus": corpus_metrics(np.asarray(corpus["parts"]), rows), "pretext": metrics}
    (out / "card.json").write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    (out / "card.md").write_text(card_markdown(card))
    _, held = split_scenes(scenes, p.holdout)
    r_img, _, r_parts = robot_view_samples(views, canvas)
    parts_figure(model, np.concatenate([corpus["images"][held[:4]], r_img[:4]]),
                 np.concatenate([corpus["parts"][held[:4]], r_parts[:4]]), out / "parts.png")
    h, r = metrics["heldout"], metrics["robot_views"]
    ctx.log_metrics(heldout_handle_iou=h["handle_iou"], heldout_mean_part_iou=h["mean_part_iou"],
                    robot_handle_iou=r["handle_iou"], robot_mean_part_iou=r["mean_part_iou"],
                    train_images=metrics["train_images"])
