"""The world backbone: MobileNetV2's trunk to stride 16, with dense heads for the renderer's free labels.

Architecture (arch ``world_mobilenet_v2``): torchvision's MobileNetV2 ``features.0..13``
(stride 16, 96 channels), initialised from the packaged ImageNet weights and pretrained on this
world's renders (`palmcast.pretrain`); a light decoder joins the stride-16 map, upsampled, with
the stride-8 one (``features.6``, 32 channels) and predicts at stride 8 the object kind and part
of every pixel and its log depth. These are the pretext heads only: the features stage reads
the frozen model through :meth:`WorldNet.forward_tokens`, the stride-16 trunk map with the part
and kind probabilities pooled onto the same grid (at the study's 160 x 224 input: 10 x 14 =
140 tokens of 96 + parts + kinds channels), so the trajectory model and the localisation
read-out can point at a part.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from palmcast.features.backbones import ConvBNReLU6, MobileNetV2

NUM_KINDS = 7  # palmcast.pretrain.labels.KINDS (the features package may not import the study's pretrain)
NUM_PARTS = 6  # palmcast.pretrain.labels.PARTS
TRUNK_END = 14  # features.0..13: stride 16
SKIP_END = 7  # features.0..6: stride 8, 32 channels
TRUNK_CHANNELS = 96
SKIP_CHANNELS = 32


class WorldNet(nn.Module):
    """MobileNetV2 trunk (names ``features.N`` as torchvision's) + decoder ``head.*``."""

    def __init__(self, decoder: int = 64):
        super().__init__()
        self.features = nn.Sequential(*list(MobileNetV2().features.children())[:TRUNK_END])
        self.lateral = ConvBNReLU6(TRUNK_CHANNELS, decoder, kernel=1)
        self.fuse = nn.Sequential(ConvBNReLU6(decoder + SKIP_CHANNELS, decoder),
                                  ConvBNReLU6(decoder, decoder))
        self.kinds = nn.Conv2d(decoder, NUM_KINDS, 1)
        self.parts = nn.Conv2d(decoder, NUM_PARTS, 1)
        self.depth = nn.Conv2d(decoder, 1, 1)
        self.out_channels = TRUNK_CHANNELS + NUM_PARTS + NUM_KINDS

    def dense(self, x: torch.Tensor, start: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, 3, H, W) -> stride-16 trunk map, and stride-8 kind logits, part logits, log depth.
        ``start`` > 0: ``x`` is already the output of ``features[:start]`` (start <= 7; pretraining caches it)."""
        skip = self.features[start:SKIP_END](x)
        trunk = self.features[SKIP_END:](skip)
        up = F.interpolate(self.lateral(trunk), size=skip.shape[2:], mode="bilinear", align_corners=False)
        y = self.fuse(torch.cat([up, skip], 1))
        return trunk, self.kinds(y), self.parts(y), self.depth(y)[:, 0]

    def forward_tokens(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 96 + parts + kinds, H/16, W/16): the trunk and its pooled part/kind maps."""
        trunk, kinds, parts, _ = self.dense(x)
        maps = torch.cat([parts.softmax(1), kinds.softmax(1)], 1)
        maps = F.adaptive_avg_pool2d(maps, trunk.shape[2:])
        return torch.cat([trunk, maps], 1)

    def forward(self, x: torch.Tensor, start: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, 3, H, W) -> kind logits, part logits (B, K, H/8, W/8) and log depth (B, H/8, W/8)."""
        _, kinds, parts, depth = self.dense(x, start)
        return kinds, parts, depth


def map_width() -> int:
    """How many of a world token's channels are pooled probabilities (its last ones: parts, then kinds)."""
    return NUM_PARTS + NUM_KINDS


def part_channels() -> slice:
    """Where a world token's part probabilities sit among its channels."""
    return slice(TRUNK_CHANNELS, TRUNK_CHANNELS + NUM_PARTS)
