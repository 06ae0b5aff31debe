"""FINO-Net's RGB branch (Inceoglu et al., 2020), the anomaly-detection-only baseline.

Architecture, as in the authors' code (github.com/ardai/fino-net, src/finonet-rgb-d-a.ipynb and
src/convlstm.py; see docs/baselines.md), with 3 input channels for RGB only:

    8 frames (B, T, 3, H, W)
    block k = 1..3 (filters 64, 128, 128), applied to every frame:
        conv3x3 (valid) -> BN -> ReLU [-> dropout, blocks 2-3] -> conv3x3 (valid) -> BN -> ReLU
        -> maxpool 2 -> dropout -> ConvLSTM (3x3, same padding, hidden = filters) over the T frames,
        all T outputs passed on [-> dropout, blocks 1-2]
    last time step of block 3's ConvLSTM, flattened (128 x 24 x 24 for 224 px)
    -> Linear(1024) -> ReLU -> dropout -> Linear(2): success / failure

It is not conditioned on the action text. The window is `num_frames` frames sampled uniformly over
the action's execution (pre start .. post end). Differences from the notebook (documented in
docs/baselines.md): dropout follows train/eval mode (the notebook's functional dropout stays on at test
time), and the default learning rate suits tens, not 1000, epochs.

Its loss (`fino_net_loss`) is the notebook's cross-entropy, weighted by inverse class frequency
(`inverse_frequency_weights`) because failures are a minority. Window loading and the training loop
are in `conditionnet.training.fino_net`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .configuration_fino_net import FinoNetConfig


class ConvLSTMCell(nn.Module):
    """One convolutional LSTM step: a single conv over [x, h] gives the i, f, o, g gates."""

    def __init__(self, in_ch: int, hidden: int, kernel: int = 3):
        super().__init__()
        self.hidden = hidden
        self.conv = nn.Conv2d(in_ch + hidden, 4 * hidden, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        i, f, o, g = torch.split(self.conv(torch.cat([x, h], dim=1)), self.hidden, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class ConvLSTM(nn.Module):
    """Single-layer ConvLSTM over (B, T, C, H, W) from zero state; returns every step's h (B, T, hidden, H, W)."""

    def __init__(self, in_ch: int, hidden: int, kernel: int = 3):
        super().__init__()
        self.cell = ConvLSTMCell(in_ch, hidden, kernel)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _, hgt, wid = x.shape
        h = x.new_zeros(b, self.cell.hidden, hgt, wid)
        c = torch.zeros_like(h)
        outs = []
        for k in range(t):
            h, c = self.cell(x[:, k], (h, c))
            outs.append(h)
        return torch.stack(outs, dim=1)


class ConvBlock(nn.Module):
    """Per-frame conv-conv-pool, then temporal fusion by a ConvLSTM (one of FINO-Net's three blocks)."""

    def __init__(self, in_ch: int, out_ch: int, dropout: float, batch_norm: bool, mid_dropout: bool, out_dropout: bool):
        super().__init__()
        norm = (lambda: nn.BatchNorm2d(out_ch)) if batch_norm else nn.Identity
        # The notebook drops out between the two convs of blocks 2 and 3 and after the ConvLSTMs of
        # blocks 1 and 2; block 3's ConvLSTM output goes to the head as is.
        self.frame = nn.Sequential(
            nn.Conv2d(in_ch, out_ch, 3),
            norm(),
            nn.ReLU(),
            nn.Dropout(dropout) if mid_dropout else nn.Identity(),
            nn.Conv2d(out_ch, out_ch, 3),
            norm(),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Dropout(dropout),
        )
        self.lstm = ConvLSTM(out_ch, out_ch)
        self.out_dropout = nn.Dropout(dropout) if out_dropout else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t = x.shape[:2]
        y = self.frame(x.flatten(0, 1))
        y = self.lstm(y.view(b, t, *y.shape[1:]))
        return self.out_dropout(y)


class FinoNet(nn.Module):
    config_class = FinoNetConfig
    feature_kind = "rgb_window"  # raw frames, `num_frames` per segment

    def __init__(self, config: FinoNetConfig):
        super().__init__()
        self.config = c = config
        widths = (c.in_channels,) + c.filters
        self.blocks = nn.ModuleList(
            ConvBlock(widths[k], widths[k + 1], c.dropout, c.batch_norm, mid_dropout=k > 0, out_dropout=k < 2)
            for k in range(3)
        )
        self.head = nn.Sequential(
            nn.Linear(c.filters[-1] * c.feature_side**2, c.head_hidden),
            nn.ReLU(),
            nn.Dropout(c.dropout),
            nn.Linear(c.head_hidden, c.num_classes),
        )

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, C, H, W), normalised floats -> logits (B, 2) (index 1 = failure/anomalous)."""
        if x.dim() != 5 or x.shape[-1] != self.config.image_size or x.shape[-2] != self.config.image_size:
            raise ValueError(
                f"expected (B, T, {self.config.in_channels}, {self.config.image_size}, "
                f"{self.config.image_size}), got {tuple(x.shape)}"
            )
        for block in self.blocks:
            x = block(x)
        return self.head(x[:, -1].flatten(1))


def inverse_frequency_weights(labels: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Inverse class frequency, scaled so that balanced classes get weight 1 (an absent class counts once)."""
    counts = torch.bincount(labels, minlength=num_classes).float().clamp(min=1)
    return counts.sum() / (counts * len(counts))


def fino_net_loss(logits: torch.Tensor, labels: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Cross-entropy over (success, failure), the notebook's loss, optionally class-weighted."""
    return F.cross_entropy(logits, labels, weight=weight)
