"""DINO+MLP hyper-parameters as a typed dataclass (the registry's config class for `model_type=dino_mlp`)."""

from __future__ import annotations

from dataclasses import dataclass

from conditionnet.models.configuration_utils import ModelConfig


@dataclass
class DinoMLPConfig(ModelConfig):
    model_type: str = "dino_mlp"
    token_dim: int = 384  # DINOv2 ViT-S/14 width; the cls token is token 0 of the cached sequence
    num_tokens: int = 257  # tokens per cached frame (cls + 16 x 16 patches); only the cls is read
    text_dim: int = 384  # MiniLM
    hidden: int = 512
    depth: int = 2  # hidden layers
    dropout: float = 0.1
    num_classes: int = 3

    def __post_init__(self) -> None:
        for name in ("token_dim", "num_tokens", "text_dim", "hidden", "depth", "num_classes"):
            if getattr(self, name) < 1:
                raise ValueError(f"model.{name} must be >= 1, got {getattr(self, name)}")
