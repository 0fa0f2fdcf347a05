"""One image preprocessing for clip frames and robot images: aspect kept (pad or crop), never stretched."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from palmcast.features import BackboneConfig, FeaturesError, load_backbone
from palmcast.features.clip_tokens import encode_clips
from palmcast.features.extract import encode_images, fit_image
from palmcast.trials.policies import ModelPolicy, Observation


def _disc(width: int = 320, height: int = 240) -> np.ndarray:
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = (40, 90, 160)
    cv2.circle(img, (width // 2 + 30, height // 2 - 10), 50, (255, 255, 255), -1)
    return img


def _extent(img: np.ndarray) -> tuple[int, int]:
    ys, xs = np.nonzero(img[..., 0] > 200)
    return int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)


@pytest.mark.parametrize("fit", ["pad", "crop"])
def test_a_4_3_image_keeps_its_aspect_in_a_16_9_input(fit: str) -> None:
    out = fit_image(_disc(), (128, 224), fit)
    assert out.shape == (128, 224, 3) and out.dtype == np.uint8
    w, h = _extent(out)
    assert abs(w / h - 1.0) < 0.05, (w, h)  # a circle stays a circle (stretching made it 1.31x wide)
    if fit == "pad":
        assert (out[:, :20] == out[0, 0]).all() and (out[:, -20:] == out[0, 0]).all()  # side bars
        assert np.allclose(out[0, 0] / 255.0, BackboneConfig().mean, atol=0.003)  # normalises to ~0
    stretched = cv2.resize(_disc(), (224, 128), interpolation=cv2.INTER_AREA)
    sw, sh = _extent(stretched)
    assert sw / sh > 1.25


def test_clip_frames_and_the_robot_policy_encode_a_shared_image_identically(tmp_path: Path) -> None:
    """The features stage's clip path and the trials' ModelPolicy see the same tokens for one image."""
    img = _disc()
    cv2.imwrite(str(tmp_path / "frame.png"), img[..., ::-1])  # lossless: the clip stage writes PNGs
    backbone = load_backbone(BackboneConfig(input_size=(128, 224)))
    first, _, _ = encode_clips(backbone, [[tmp_path / "frame.png"] * 2], [0], None, 0.25, False,
                               lambda it, *a: it)
    seen = {}

    def sample(tokens, goal, num_samples, seed):  # noqa: ANN001, ANN202 - records what the model is given
        seen["tokens"] = tokens
        return np.zeros((num_samples, 7, 8))

    model = SimpleNamespace(cfg=SimpleNamespace(goal=False), sample=sample)
    policy = ModelPolicy("uncond", model, backbone, encode_images)
    policy.act(Observation(rgb=img, depth=np.ones(img.shape[:2], np.float32), calibration=None, task="t", seed=0))
    assert seen["tokens"].dtype == np.float16 and np.array_equal(seen["tokens"], first[0])
    assert first.shape[1] == 4 * 7  # 128 x 224 input: the stride-32 grid, padding included


def test_an_unknown_fit_is_refused() -> None:
    with pytest.raises(FeaturesError, match="fit 'stretch' invalid; valid: pad, crop"):
        BackboneConfig(fit="stretch")
