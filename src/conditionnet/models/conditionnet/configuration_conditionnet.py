"""ConditionNET hyper-parameters (paper, Model architecture) as a typed dataclass."""

from __future__ import annotations

from dataclasses import dataclass

from conditionnet.models.configuration_utils import ModelConfig


@dataclass
class ConditionNetConfig(ModelConfig):
    """Architecture of ConditionNET. Defaults reproduce the paper (width 384, depth 2 + 2).

    Variant switches give the paper's ablations from the same code:
    - `use_state_transformer=False`: tokens go straight to a Condition Transformer of depth
      `state_depth + condition_depth` (so "twice the depth" at defaults); no cls^, so no consistency loss.
    - `use_condition_transformer=False`: State Transformer only; the MLP reads [cls^, s] concatenated;
      no consistency loss (paper, ablations).
    - `use_consistency_loss=False`: the full model trained with the condition loss alone.
    """

    model_type: str = "conditionnet"
    token_dim: int = 384  # backbone token width (DINOv2 ViT-S/14)
    num_patches: int = 256  # 16 x 16 patches of a 224 x 224 image
    drop_backbone_cls: bool = True  # the paper prepends its own cls to the patch tokens F
    text_dim: int = 384  # text encoder width (MiniLM 384, CLIP 512)
    width: int = 384
    state_depth: int = 2
    condition_depth: int = 2
    num_heads: int = 6
    mlp_ratio: float = 4.0
    dropout: float = 0.1
    attn_dropout: float = 0.0
    head_hidden: int = 384
    num_classes: int = 3
    use_state_transformer: bool = True
    use_condition_transformer: bool = True
    use_consistency_loss: bool = True
    init_temperature: float = 0.07  # CLIP's initial InfoNCE temperature
    max_logit_scale: float = 100.0  # CLIP's clamp on 1/temperature

    def __post_init__(self) -> None:
        if self.width % self.num_heads:
            raise ValueError(f"model.width ({self.width}) must be divisible by model.num_heads ({self.num_heads})")
        if not (self.use_state_transformer or self.use_condition_transformer):
            raise ValueError(
                "at least one of model.use_state_transformer / model.use_condition_transformer must be true"
            )
        for name in ("width", "num_heads", "num_classes", "token_dim", "text_dim", "num_patches"):
            if getattr(self, name) < 1:
                raise ValueError(f"model.{name} must be >= 1, got {getattr(self, name)}")

    @property
    def consistency_enabled(self) -> bool:
        """The consistency loss needs cls^ from a State Transformer and is off in both structural ablations."""
        return self.use_consistency_loss and self.use_state_transformer and self.use_condition_transformer

    @property
    def num_tokens(self) -> int:
        """Tokens per frame the model expects from the feature cache (backbone cls + patches)."""
        return self.num_patches + 1
