"""FINO-Net's data and training: one window of frames per (segment, camera), and the training loop.

A window is `num_frames` frames sampled uniformly over the action's execution (pre start .. post end),
resized to the model's input size and kept in memory as uint8. Training follows the authors' notebook
(Adam, per-window flip and brightness/contrast jitter) on a far shorter budget (docs/baselines.md).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from conditionnet.datasets import Dataset, Segment
from conditionnet.models.fino_net import FinoNet, FinoNetConfig, fino_net_loss, inverse_frequency_weights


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


def load_windows(
    ds: Dataset,
    episode_ids: Sequence[str],
    cfg: FinoNetConfig,
    cameras: Sequence[str] | None = None,
    rng: random.Random | None = None,
) -> list[Window]:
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


def to_input(windows: Sequence[Window], cfg: FinoTrainConfig, rng: random.Random | None) -> torch.Tensor:
    """Windows -> normalised model input (B, T, 3, S, S); `rng` draws the training augmentation, None for evaluation."""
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


def train_fino_net(
    model: FinoNet, windows: Sequence[Window], cfg: FinoTrainConfig, log: Callable[[dict], None] | None = None
) -> list[dict]:
    """Adam on FINO-Net's loss (the notebook's optimiser, class-weighted cross-entropy), shuffled windows each epoch."""
    if not windows:
        raise ValueError("FINO-Net: no training windows")
    rng = random.Random(cfg.seed)
    torch.manual_seed(cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    labels = torch.tensor([w.label for w in windows])
    weight = inverse_frequency_weights(labels, model.config.num_classes) if cfg.class_weights else None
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
        x = to_input([windows[j] for j in batch], cfg, rng)
        loss = fino_net_loss(model(x), labels[batch], weight)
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
