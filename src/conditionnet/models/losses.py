"""The models' losses (paper, Optimization objectives): the condition cross-entropy every triplet model is
trained with, and ConditionNET's consistency term (the masked symmetric InfoNCE)."""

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


def symmetric_info_nce(
    e: torch.Tensor, s: torch.Tensor, mask: torch.Tensor, logit_scale: torch.Tensor | float
) -> torch.Tensor:
    """The paper's masked, symmetric InfoNCE (its Eq. 2), verbatim:

        L = -1/B Σ_i 1(i) log( exp(S_ii/τ) / Σ_k 1(k) exp(S_ik/τ) )
            -1/B Σ_j 1(j) log( exp(S_jj/τ) / Σ_k 1(k) exp(S_kj/τ) ),   S_ij = cos(e_i, s_j)

    e: (B, D) state changes e_a, s: (B, D) paraphrased text features, mask: (B,) bool indicator 1(i)
    (successful triplets), logit_scale = 1/τ. Masked rows/columns leave both the sums and denominators.
    """
    b = e.shape[0]
    mask = mask.to(torch.bool)
    sim = F.normalize(e.float(), dim=-1) @ F.normalize(s.float(), dim=-1).T * logit_scale
    neg_inf = torch.finfo(sim.dtype).min
    sim = sim.masked_fill(~mask[None, :], neg_inf)  # drop k with 1(k) = 0 from row denominators
    row = torch.diagonal(sim) - torch.logsumexp(sim, dim=1)
    sim_t = F.normalize(e.float(), dim=-1) @ F.normalize(s.float(), dim=-1).T * logit_scale
    sim_t = sim_t.masked_fill(~mask[:, None], neg_inf)  # column denominators: over k with 1(k) = 1
    col = torch.diagonal(sim_t) - torch.logsumexp(sim_t, dim=0)
    zero = torch.zeros((), dtype=sim.dtype, device=sim.device)
    row = torch.where(mask, row, zero)
    col = torch.where(mask, col, zero)
    return -(row.sum() + col.sum()) / b
