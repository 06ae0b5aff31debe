"""Model registry: the name in a run's config -> (config dataclass, model class).

Every model trained by `conditionnet train` and scored by `conditionnet evaluate` implements the small
interface in docs/architecture.md ("Model"):

- the config class is a dataclass with `model_type`, `to_dict()` and `from_dict(dict)`;
- the model class is an `nn.Module` built as `Model(config)`, with a class attribute `feature_kind`
  naming the cached features it reads (`"dinov2_tokens"`),
- `forward(batch) -> {"logits": (B, 2, num_classes), "aux_losses": {name: scalar}}` on a triplet batch
  (keys of `batch` in model_api.md; aux losses are unweighted, the trainer normalises them),
- `predict_frames(tokens (N, T, D), text (A, text_dim) | (N, A, text_dim)) -> logits (N, A, num_classes)`.

A new model adds one line to MODELS.
"""

from __future__ import annotations

from dataclasses import dataclass

from .clip_mlp import ClipMLP, ClipMLPConfig
from .conditionnet import ConditionNet, ConditionNetConfig
from .dino_mlp import DinoMLP, DinoMLPConfig
from .fino_net import FinoNet, FinoNetConfig
from .tp_vqa import TPVQAConfig, VQAAnswerer


@dataclass(frozen=True)
class ModelEntry:
    config_class: type
    model_class: type
    # "triplet": the interface above, trained by `conditionnet train`; the others read other inputs and are
    # run by their experiment row kind (experiments/config.py:KINDS): "clip_frames" (CLIP embeddings of
    # single frames), "frame_windows" (8-frame windows, FINO-Net), "vqa" (raw frames and questions)
    interface: str


#: Every model of the package, by the name a config's `model_type` gives it.
MODELS: dict[str, ModelEntry] = {
    "conditionnet": ModelEntry(ConditionNetConfig, ConditionNet, "triplet"),
    "dino_mlp": ModelEntry(DinoMLPConfig, DinoMLP, "triplet"),
    "clip_mlp": ModelEntry(ClipMLPConfig, ClipMLP, "clip_frames"),
    "fino_net": ModelEntry(FinoNetConfig, FinoNet, "frame_windows"),
    "tp_vqa": ModelEntry(TPVQAConfig, VQAAnswerer, "vqa"),
}


def triplet_models() -> list[str]:
    """The models `conditionnet train` trains (the triplet interface)."""
    return sorted(n for n, e in MODELS.items() if e.interface == "triplet")


def get_model_classes(name: str) -> tuple[type, type]:
    """(config class, model class) of a registered model."""
    try:
        entry = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; registered models: {', '.join(sorted(MODELS))}") from None
    return entry.config_class, entry.model_class


def build_model(config):
    """Instantiate the registered model for a config object (its `model_type` picks the class)."""
    _, model_cls = get_model_classes(config.model_type)
    return model_cls(config)


__all__ = [
    "MODELS",
    "ConditionNet",
    "ConditionNetConfig",
    "ModelEntry",
    "build_model",
    "get_model_classes",
    "triplet_models",
]
