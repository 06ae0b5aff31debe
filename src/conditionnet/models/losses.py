"""The condition cross-entropy every triplet model is trained with (paper, Optimization objectives); a model's
own extra losses live with the model (ConditionNET's consistency term in modeling_conditionnet.py)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

IGNORE_INDEX = -100  # a frame without a label (e.g. the unlabeled image of a one-way swapped triplet)


def condition_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over both images of every triplet: logits (B, 2, C), labels (B, 2) with IGNORE_INDEX.

    The mean runs over labelled images only, which is the paper's 1/B sum when no image is ignored.
    """
    flat = labels.reshape(-1)
    if not (flat != IGNORE_INDEX).any():
        return logits.sum() * 0.0
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]).float(), flat, ignore_index=IGNORE_INDEX)
