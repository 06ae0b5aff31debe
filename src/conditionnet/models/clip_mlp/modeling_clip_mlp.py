"""CLIP+MLP baseline (paper, Baselines): frozen CLIP image and text embeddings, concatenated, MLP -> 3 classes.

Only the MLP is trained. The embeddings come from `conditionnet.encoders.clip.ClipFeatures` (CLIP
from disk, never downloaded); the experiment runner records the row as not run when there is none.
"""

from __future__ import annotations

import torch
from torch import nn

from conditionnet.models.dino_mlp import FeatureMLP

from .configuration_clip_mlp import ClipMLPConfig


class ClipMLP(nn.Module):
    config_class = ClipMLPConfig
    feature_kind = "clip_embeds"  # per-frame CLIP image embeddings, computed by encoders.clip.ClipFeatures

    def __init__(self, config: ClipMLPConfig):
        super().__init__()
        self.config = c = config
        self.mlp = FeatureMLP(c.image_dim, c.text_dim, c.hidden, c.depth, c.dropout, c.num_classes)

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    def classify(self, image: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """image (N, image_dim) CLIP embeddings, text (A, text_dim) or (N, A, text_dim) -> (N, A, C)."""
        return self.mlp(image, text)
