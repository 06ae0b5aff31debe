"""CLIP+MLP: configuration and model (its frozen CLIP embeddings come from `conditionnet.encoders.clip`)."""

from .configuration_clip_mlp import ClipMLPConfig
from .modeling_clip_mlp import ClipMLP

__all__ = ["ClipMLP", "ClipMLPConfig"]
