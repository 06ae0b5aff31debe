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
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from conditionnet.datasets import Dataset, Segment

from .dino_mlp import _from_dict
from .scoring import UnitPrediction


@dataclass
class FinoNetConfig:
    model_type: str = "fino_net"
    image_size: int = 224  # the notebook's 224 x 224 crop
    in_channels: int = 3  # RGB branch
    filters: tuple[int, int, int] = (64, 128, 128)
    head_hidden: int = 1024
    dropout: float = 0.4
    num_frames: int = 8
    num_classes: int = 2
    batch_norm: bool = True

    def __post_init__(self) -> None:
        self.filters = tuple(int(f) for f in self.filters)
        if len(self.filters) != 3:
            raise ValueError(f"model.filters must list 3 block widths, got {self.filters}")
        if self.feature_side < 1:
            raise ValueError(f"model.image_size {self.image_size} is too small for three conv blocks (min 36)")

    @property
    def feature_side(self) -> int:
        """Spatial side after three (conv3, conv3, pool2) blocks: 224 -> 24."""
        s = self.image_size
        for _ in range(3):
            s = (s - 4) // 2
        return s

    def to_dict(self) -> dict:
        d = asdict(self)
        d["filters"] = list(self.filters)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "FinoNetConfig":
        return _from_dict(cls, data)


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
            nn.Conv2d(in_ch, out_ch, 3), norm(), nn.ReLU(), nn.Dropout(dropout) if mid_dropout else nn.Identity(),
            nn.Conv2d(out_ch, out_ch, 3), norm(), nn.ReLU(),
            nn.MaxPool2d(2), nn.Dropout(dropout),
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
            ConvBlock(widths[k], widths[k + 1], c.dropout, c.batch_norm, mid_dropout=k > 0, out_dropout=k < 2) for k in range(3)
        )
        self.head = nn.Sequential(
            nn.Linear(c.filters[-1] * c.feature_side**2, c.head_hidden), nn.ReLU(), nn.Dropout(c.dropout),
            nn.Linear(c.head_hidden, c.num_classes),
        )

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, C, H, W), normalised floats -> logits (B, 2) (index 1 = failure/anomalous)."""
        if x.dim() != 5 or x.shape[-1] != self.config.image_size or x.shape[-2] != self.config.image_size:
            raise ValueError(f"expected (B, T, {self.config.in_channels}, {self.config.image_size}, "
                             f"{self.config.image_size}), got {tuple(x.shape)}")
        for block in self.blocks:
            x = block(x)
        return self.head(x[:, -1].flatten(1))


# ---- data: one window of frames per (segment, camera) ----------------------------------------------

def window_indices(segment: Segment, n: int, rng: random.Random | None = None) -> list[int]:
    """`n` frames uniformly over the execution [pre start, post end): one per equal-width bin, at the
    bin centre, or (with `rng`, for training) at a random position inside its bin."""
    start = min(segment.pre[0], segment.core[0], segment.post[0])
    end = max(segment.pre[1], segment.core[1], segment.post[1])
    length = max(1, end - start)
    out = []
    for k in range(n):
        lo, hi = start + length * k / n, start + length * (k + 1) / n
        pos = rng.uniform(lo, hi) if rng is not None else (lo + hi) / 2
        out.append(int(min(end - 1, max(start, math.floor(pos)))))
    return out


def _resize(frames: list[np.ndarray], size: int) -> np.ndarray:
    x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float()
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return x.round().clamp(0, 255).to(torch.uint8).numpy()  # (T, 3, S, S)


@dataclass
class Window:
    episode_id: str
    segment_index: int
    camera: str
    segment: Segment
    frames: np.ndarray  # uint8 (T, 3, S, S)
    label: int  # 1 = anomalous


def load_windows(ds: Dataset, episode_ids: Sequence[str], cfg: FinoNetConfig, cameras: Sequence[str] | None = None,
                 rng: random.Random | None = None) -> list[Window]:
    """One window per (segment, camera), resized to the model's input size (small enough to keep in memory)."""
    from tqdm import tqdm

    out = []
    for eid in tqdm(list(episode_ids), desc="FINO-Net windows", unit="episode", leave=False):
        meta = ds.meta(eid)
        windows = [window_indices(seg, cfg.num_frames, rng) for seg in meta.segments]
        needed = sorted({f for w in windows for f in w})
        for cam in cameras or sorted(meta.cameras):
            if cam not in meta.cameras:
                continue
            # One pass over the video per camera; each frame resized once even when windows share it.
            resized = dict(zip(needed, _resize(ds.read_frames(eid, cam, needed), cfg.image_size))) if needed else {}
            for i, (seg, idx) in enumerate(zip(meta.segments, windows)):
                frames = np.stack([resized[f] for f in idx])
                out.append(Window(eid, i, cam, seg, frames, int(seg.anomalous)))
    return out


@dataclass
class FinoTrainConfig:
    epochs: int = 30
    batch_size: int = 16  # the notebook's
    lr: float = 1e-4  # the notebook uses 1e-6 for 1000 epochs; this budget is far shorter
    flip: bool = True  # random horizontal flip of the whole window, as the notebook
    jitter: float = 0.2  # brightness/contrast jitter strength, one draw per window
    max_steps: int | None = None
    seed: int = 0
    # The notebook normalises with dataset statistics only when asked; ImageNet statistics are a safe default.
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    class_weights: bool = True  # failures are a minority; weight the loss by inverse class frequency
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _to_input(windows: Sequence[Window], cfg: FinoTrainConfig, rng: random.Random | None) -> torch.Tensor:
    x = torch.from_numpy(np.stack([w.frames for w in windows])).float().div_(255.0)  # (B, T, 3, S, S)
    if rng is not None:
        for b in range(x.shape[0]):
            if cfg.flip and rng.random() < 0.5:
                x[b] = x[b].flip(-1)
            if cfg.jitter > 0:
                bright = 1.0 + rng.uniform(-cfg.jitter, cfg.jitter)
                contrast = 1.0 + rng.uniform(-cfg.jitter, cfg.jitter)
                mean = x[b].mean()
                x[b] = ((x[b] - mean) * contrast + mean * bright).clamp_(0, 1)
    mean = torch.tensor(cfg.mean).view(1, 1, 3, 1, 1)
    std = torch.tensor(cfg.std).view(1, 1, 3, 1, 1)
    return (x - mean) / std


def train_fino_net(model: FinoNet, windows: Sequence[Window], cfg: FinoTrainConfig,
                   log: Callable[[dict], None] | None = None) -> list[dict]:
    """Adam on cross-entropy (the notebook's optimiser and loss), shuffled windows each epoch."""
    if not windows:
        raise ValueError("FINO-Net: no training windows")
    rng = random.Random(cfg.seed)
    torch.manual_seed(cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    labels = torch.tensor([w.label for w in windows])
    weight = None
    if cfg.class_weights:
        counts = torch.bincount(labels, minlength=model.config.num_classes).float().clamp(min=1)
        weight = counts.sum() / (counts * len(counts))
    steps_per_epoch = math.ceil(len(windows) / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs if cfg.max_steps is None else min(cfg.max_steps, steps_per_epoch * cfg.epochs)
    history, order = [], []
    model.train()
    from tqdm import tqdm

    bar = tqdm(range(total), desc="FINO-Net train", unit="step", leave=False)
    for step in bar:
        if len(order) < min(cfg.batch_size, len(windows)):
            fresh = list(range(len(windows)))
            rng.shuffle(fresh)
            order += fresh
        batch, order = order[: cfg.batch_size], order[cfg.batch_size :]
        if len(batch) < 2 and model.config.batch_norm:  # BatchNorm needs more than one sample
            batch = batch + [order.pop(0) if order else batch[0]]
        x = _to_input([windows[j] for j in batch], cfg, rng)
        loss = F.cross_entropy(model(x), labels[batch], weight=weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        entry = {"step": step + 1, "loss": float(loss.detach())}
        history.append(entry)
        bar.set_postfix(loss=f"{entry['loss']:.4f}", refresh=False)
        if log is not None:
            log(entry)
    model.eval()
    return history


@torch.inference_mode()
def predict_fino_net(model: FinoNet, windows: Sequence[Window], cfg: FinoTrainConfig,
                     batch_size: int = 16) -> list[UnitPrediction]:
    """One anomaly verdict per window; frames stay empty (FINO-Net does not predict conditions)."""
    model.eval()
    out = []
    for s in range(0, len(windows), batch_size):
        chunk = windows[s : s + batch_size]
        pred = model(_to_input(chunk, cfg, None)).argmax(-1).tolist()
        out += [UnitPrediction(w.episode_id, w.segment_index, w.camera, w.segment, {}, bool(p)) for w, p in zip(chunk, pred)]
    return out
