"""Frozen image features: ImageNet backbones in plain torch and batched token extraction."""

from palmcast.features.backbones import ARCHS, build_backbone, load_weights
from palmcast.features.errors import FeaturesError
from palmcast.features.extract import (
    Backbone,
    BackboneConfig,
    encode_images,
    encode_loaded,
    encode_paths,
    load_backbone,
    read_rgb,
)
from palmcast.features.weights import packaged_mobilenet_v2, resolve_weights

__all__ = [
    "ARCHS",
    "Backbone",
    "BackboneConfig",
    "FeaturesError",
    "build_backbone",
    "encode_images",
    "encode_loaded",
    "encode_paths",
    "load_backbone",
    "load_weights",
    "packaged_mobilenet_v2",
    "read_rgb",
    "resolve_weights",
]
