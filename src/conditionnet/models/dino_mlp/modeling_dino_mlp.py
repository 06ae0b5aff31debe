"""DINO+MLP baseline: the frozen DINOv2 cls feature of a frame, concatenated with the action's text
embedding, classified by an MLP into (precondition, effect, unsatisfied).

It has no State or Condition Transformer: the paper uses it to show what a plain classifier on frozen
features reaches. It implements the model registry interface (docs/architecture.md, "Model") so the
triplet trainer can train it (`conditionnet train ... model_type=dino_mlp`), and `classify` for the per-frame
path in `conditionnet.training.frame`.
"""

from __future__ import annotations

import torch
from torch import nn

from .configuration_dino_mlp import DinoMLPConfig


class FeatureMLP(nn.Module):
    """[image feature, text feature] -> logits. Shared by DINO+MLP and CLIP+MLP."""

    def __init__(self, image_dim: int, text_dim: int, hidden: int, depth: int, dropout: float, num_classes: int):
        super().__init__()
        # Frozen features of two encoders live on different scales; a LayerNorm per input puts them
        # on one footing so neither dominates the first layer.
        self.image_norm = nn.LayerNorm(image_dim)
        self.text_norm = nn.LayerNorm(text_dim)
        layers: list[nn.Module] = []
        width = image_dim + text_dim
        for _ in range(depth):
            layers += [nn.Linear(width, hidden), nn.GELU(), nn.Dropout(dropout)]
            width = hidden
        layers.append(nn.Linear(width, num_classes))
        self.net = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """image (N, Di), text (A, Dt) shared by all frames or (N, A, Dt) -> logits (N, A, C)."""
        n = image.shape[0]
        if text.dim() == 2:
            text = text.unsqueeze(0).expand(n, -1, -1)
        if text.dim() != 3 or text.shape[0] != n:
            raise ValueError(f"text must be (A, dim) or ({n}, A, dim), got {tuple(text.shape)}")
        dtype = self.net[0].weight.dtype
        img = self.image_norm(image.to(dtype)).unsqueeze(1).expand(-1, text.shape[1], -1)
        return self.net(torch.cat([img, self.text_norm(text.to(dtype))], dim=-1))


class DinoMLP(nn.Module):
    config_class = DinoMLPConfig
    feature_kind = "dinov2_tokens"

    def __init__(self, config: DinoMLPConfig):
        super().__init__()
        self.config = c = config
        self.mlp = FeatureMLP(c.token_dim, c.text_dim, c.hidden, c.depth, c.dropout, c.num_classes)

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    @staticmethod
    def image_feature(tokens: torch.Tensor) -> torch.Tensor:
        """Cached backbone tokens (N, 1+L², D) -> the cls feature (N, D); a (N, D) input passes through."""
        # Cached tokens are fp16; fp32 here keeps torch.cat and CPU bf16 autocast happy (autocast
        # rejects fp16 inputs) and matches the MLP's weights.
        return (tokens[:, 0] if tokens.dim() == 3 else tokens).float()

    def classify(self, image: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.mlp(image, text)

    # The two-stage inference interface used by Predictor / evaluate / monitor: the per-frame "state"
    # is just the frozen cls feature (there is no State Transformer), the per-action stage the MLP.
    def encode_state(self, tokens: torch.Tensor) -> tuple[None, torch.Tensor]:
        return None, self.image_feature(tokens).to(self.mlp.net[0].weight.dtype)

    def condition(self, state: tuple[None, torch.Tensor], text: torch.Tensor) -> torch.Tensor:
        return self.mlp(state[1], text)

    def predict_frames(self, tokens: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.condition(self.encode_state(tokens), text)

    def forward(self, batch: dict[str, torch.Tensor]) -> dict:
        """Triplet batch (tokens_pre, tokens_post, text) -> {"logits": (B, 2, C), "aux_losses": {}}."""
        pre, post, text = batch["tokens_pre"], batch["tokens_post"], batch["text"]
        b = pre.shape[0]
        feats = torch.cat([self.image_feature(pre), self.image_feature(post)], dim=0)
        logits = self.mlp(feats, torch.cat([text, text], dim=0).unsqueeze(1))[:, 0]
        return {"logits": logits.view(2, b, -1).transpose(0, 1), "aux_losses": {}}
