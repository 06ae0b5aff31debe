"""CLIP+MLP hyper-parameters as a typed dataclass."""

from __future__ import annotations

from dataclasses import dataclass

from conditionnet.models.configuration_utils import ModelConfig


@dataclass
class ClipMLPConfig(ModelConfig):
    model_type: str = "clip_mlp"
    image_dim: int = 512  # CLIP ViT-B/32 projection width
    text_dim: int = 512
    hidden: int = 512
    depth: int = 2
    dropout: float = 0.1
    num_classes: int = 3
