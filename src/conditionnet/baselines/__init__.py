"""Baselines of the paper's Table I: DINO+MLP, CLIP+MLP, FINO-Net (RGB) and TP-VQA (docs/baselines.md).

DINO+MLP plugs into the model registry (`conditionnet train ... model_type=dino_mlp`); CLIP+MLP,
FINO-Net and TP-VQA need other inputs (CLIP embeddings, 8-frame windows, raw frames and questions)
and have their own small train/eval paths here, scored by `baselines.scoring` like every other row.
"""

from .clip_mlp import ClipFeatures, ClipMLP, ClipMLPConfig, find_clip
from .dino_mlp import DinoMLP, DinoMLPConfig, FeatureMLP
from .fino_net import FinoNet, FinoNetConfig, FinoTrainConfig
from .scoring import UnitPrediction, classification_metrics, score_units
from .tp_vqa import TPVQAConfig, VQAAnswerer, find_vqa, ground

__all__ = [
    "ClipFeatures", "ClipMLP", "ClipMLPConfig", "DinoMLP", "DinoMLPConfig", "FeatureMLP", "FinoNet",
    "FinoNetConfig", "FinoTrainConfig", "TPVQAConfig", "UnitPrediction", "VQAAnswerer",
    "classification_metrics", "find_clip", "find_vqa", "ground", "score_units",
]
