"""Model registry: the name in a run's config -> (config dataclass, model class).

Every model trained by `conditionnet train` and scored by `conditionnet evaluate` implements the small
interface in docs/dev/model_api.md:

- the config class is a dataclass with `model_type`, `to_dict()` and `from_dict(dict)`;
- the model class is an `nn.Module` built as `Model(config)`, with a class attribute `feature_kind`
  naming the cached features it reads (`"dinov2_tokens"`),
- `forward(batch) -> {"logits": (B, 2, num_classes), "aux_losses": {name: scalar}}` on a triplet batch
  (keys of `batch` in model_api.md; aux losses are unweighted, the trainer normalises them),
- `predict_frames(tokens (N, T, D), text (A, text_dim) | (N, A, text_dim)) -> logits (N, A, num_classes)`.

Baselines add one line each to MODELS.
"""

from __future__ import annotations

from .conditionnet import ConditionNet, ConditionNetConfig
from .dino_mlp import DinoMLP, DinoMLPConfig

MODELS: dict[str, tuple[type, type]] = {
    "conditionnet": (ConditionNetConfig, ConditionNet),
    "dino_mlp": (DinoMLPConfig, DinoMLP),
}
# The other models read other inputs (CLIP embeddings, 8-frame windows, raw frames and questions), so
# no trainer picks them by name: clip_mlp, fino_net and tp_vqa (models/<name>/) are each built by their
# experiment row kind (experiments/config.py:KINDS, experiments/runner.py:EXECUTORS).


def get_model_classes(name: str) -> tuple[type, type]:
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; registered models: {', '.join(sorted(MODELS))}") from None


def build_model(config):
    """Instantiate the registered model for a config object (its `model_type` picks the class)."""
    _, model_cls = get_model_classes(config.model_type)
    return model_cls(config)


__all__ = ["MODELS", "build_model", "get_model_classes", "ConditionNet", "ConditionNetConfig"]
