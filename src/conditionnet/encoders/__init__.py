"""Frozen encoders: DINOv2 ViT-S/14 image tokens and sentence embeddings (see docs/weights.md).

from conditionnet.encoders import load_image_encoder, load_text_encoder
enc = load_image_encoder(dtype="bf16")      # tokens (B, 257, 384), token 0 = cls
txt = load_text_encoder("minilm")           # (N, 384) unit-norm sentence embeddings
"""

from conditionnet.encoders.image import ImageEncoder, load_image_encoder
from conditionnet.encoders.sources import WeightsNotFoundError, resolve_image_weights
from conditionnet.encoders.text import (
    TextEncoder,
    TextEncoderNotFoundError,
    load_text_encoder,
    sentence_transformer_dir,
)
from conditionnet.encoders.vit import VisionTransformer, ViTConfig

__all__ = [
    "ImageEncoder",
    "TextEncoder",
    "TextEncoderNotFoundError",
    "ViTConfig",
    "VisionTransformer",
    "WeightsNotFoundError",
    "load_image_encoder",
    "load_text_encoder",
    "resolve_image_weights",
    "sentence_transformer_dir",
]
