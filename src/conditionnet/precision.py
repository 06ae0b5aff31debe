"""Weights pre-cast for bf16 autocast inference.

Under CPU autocast every `linear` / `conv` casts its fp32 weight and bias to bf16 on each call, and the
cast cache only lives as long as one autocast context, so a per-frame inference loop pays for casting
all the weights every frame (≈ 10 % of the profiled CPU time of a DINOv2 ViT-S/14 forward at batch 1 here,
3 % of a whole monitor step measured end to end). A copy whose matmul weights
are stored in bf16 gives bit-identical outputs under autocast, since autocast would have made the same
cast, and skips that work. Norm parameters stay fp32: autocast runs those ops in fp32.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

_MATMUL_MODULES = (nn.Linear, nn.Conv1d, nn.Conv2d)


def bf16_autocast_copy(module: nn.Module) -> nn.Module:
    """A frozen eval-mode copy of `module` with Linear/Conv weights in bf16; call it only under bf16 autocast."""
    out = copy.deepcopy(module).eval().requires_grad_(False)
    for m in out.modules():
        if isinstance(m, _MATMUL_MODULES):
            m.to(torch.bfloat16)
    return out
