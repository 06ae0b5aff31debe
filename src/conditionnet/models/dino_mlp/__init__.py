"""DINO+MLP: configuration and model (also home of the feature MLP that CLIP+MLP shares)."""

from .configuration_dino_mlp import DinoMLPConfig
from .modeling_dino_mlp import DinoMLP, FeatureMLP

__all__ = ["DinoMLP", "DinoMLPConfig", "FeatureMLP"]
