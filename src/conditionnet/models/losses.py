"""The condition cross-entropy every triplet model is trained with (paper, Optimization objectives), and the
supervised contrastive loss shared by ConditionNET's `data.text_contrast` term and the text-encoder adaptation
(`conditionnet.training.text_adapt`); a model's own extra losses live with the model (ConditionNET's consistency
term in modeling_conditionnet.py)."""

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


def supervised_contrastive(z: torch.Tensor, labels: torch.Tensor, temperature: float) -> torch.Tensor:
    """Supervised contrastive loss (Khosla et al. 2020, L_out) over K embeddings z (K, D) with class labels (K,):

        L = 1/|A| Σ_{i∈A} -1/|P(i)| Σ_{p∈P(i)} log( exp(z_i·z_p/τ) / Σ_{k≠i} exp(z_i·z_k/τ) )

    on unit-length z; P(i) are the other items of i's class and A the items with at least one. Here the items
    are sentences and the classes actions: paraphrases of one action are drawn together, of others apart.
    """
    z = F.normalize(z.float(), dim=-1)
    eye = torch.eye(z.shape[0], dtype=torch.bool, device=z.device)
    sim = (z @ z.T / temperature).masked_fill(eye, torch.finfo(torch.float32).min)
    log_p = sim - torch.logsumexp(sim, dim=1, keepdim=True)
    positive = (labels[:, None] == labels[None, :]) & ~eye
    count = positive.sum(1)
    anchors = count > 0
    if not anchors.any():
        return z.sum() * 0.0
    per_anchor = -(log_p.masked_fill(~positive, 0.0)).sum(1)[anchors] / count[anchors]
    return per_anchor.mean()
