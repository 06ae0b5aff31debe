"""Per-frame training path for the feature+MLP baselines (DINO+MLP, CLIP+MLP).

The paper trains them like ConditionNET: batches of 32 segments, each giving one `pre` and one `post`
frame of the same camera, the action text paraphrased during training and canonical at evaluation,
cross-entropy on both frames, AdamW with a warm-up + cosine schedule. Image features are frozen, so they
are computed once per labelled frame (`FrameFeatures`) and stored as safetensors, keyed by
(episode, camera, frame): effect frames of action k are the pre frames of action k+1 and are shared.
Prediction and scoring on the validation units are in `conditionnet.evaluation.scoring`.
"""

from __future__ import annotations

import json
import math
import os
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from conditionnet.datasets import Dataset, Segment
from conditionnet.fileio import atomic_path

FrameUnit = tuple[str, int, str, Segment]  # (episode_id, segment_index, camera, segment)


def dataset_units(ds: Dataset, episode_ids: Sequence[str], cameras: Sequence[str] | None = None) -> list[FrameUnit]:
    """Every (segment, camera) with a pre and a post frame: the units the triplet trainer and its
    evaluation use (conditionnet.training.data.make_units), so all rows are scored on the same set."""
    units = []
    for eid in episode_ids:
        meta = ds.meta(eid)
        for cam in cameras or sorted(meta.cameras):
            if cam not in meta.cameras:
                continue
            for i, seg in enumerate(meta.segments):
                if seg.pre[1] > seg.pre[0] and seg.post[1] > seg.post[0]:
                    units.append((eid, i, cam, seg))
    return units


class FrameFeatures:
    """Frozen image features (M, D) for labelled frames, looked up by (episode, camera, frame)."""

    def __init__(self, index: dict[tuple[str, str, int], int], features: torch.Tensor, meta: dict):
        self.index = index
        self.features = features
        self.meta = meta

    @property
    def dim(self) -> int:
        return int(self.features.shape[1])

    def get(self, keys: Sequence[tuple[str, str, int]]) -> torch.Tensor:
        return self.features[[self.index[k] for k in keys]].float()

    @classmethod
    def build(
        cls,
        ds: Dataset,
        units: Sequence[FrameUnit],
        encode: Callable[[list[np.ndarray]], torch.Tensor],
        name: str,
        batch_size: int = 32,
        cache: str | os.PathLike | None = None,
    ) -> FrameFeatures:
        """Encode each needed frame once; reuse `cache` (a .safetensors file) when it holds them all."""
        need: dict[tuple[str, str], set[int]] = {}
        for eid, _, cam, seg in units:
            need.setdefault((eid, cam), set()).update(seg.frame_labels())
        wanted = {(e, c, f) for (e, c), fs in need.items() for f in fs}
        if cache is not None and Path(cache).exists():
            got = cls.load(cache)
            if got.meta.get("name") == name and wanted <= set(got.index):
                return got
        from tqdm import tqdm

        index: dict[tuple[str, str, int], int] = {}
        chunks = []
        for (eid, cam), frames in tqdm(sorted(need.items()), desc=f"features {name}", unit="video", leave=False):
            order = sorted(frames)
            images = ds.read_frames(eid, cam, order)
            for i in range(0, len(images), batch_size):
                chunks.append(encode(images[i : i + batch_size]).float().cpu().half())
            for f in order:
                index[(eid, cam, f)] = len(index)
        feats = torch.cat(chunks) if chunks else torch.empty(0, 1)
        out = cls(index, feats, {"name": name})
        if cache is not None:
            out.save(cache)
        return out

    def save(self, path: str | os.PathLike) -> None:
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = sorted(self.index, key=self.index.get)
        meta = {"meta": json.dumps(self.meta), "keys": json.dumps([list(k) for k in keys])}
        with atomic_path(path) as tmp:
            save_file({"features": self.features.contiguous()}, str(tmp), metadata=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> FrameFeatures:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata()
            feats = fh.get_tensor("features")
        keys = [tuple(k) for k in json.loads(meta["keys"])]
        return cls({(k[0], k[1], int(k[2])): i for i, k in enumerate(keys)}, feats, json.loads(meta["meta"]))


class TextTable:
    """Embeddings of every string the run can ask for: canonical actions and their variants."""

    def __init__(self, encode: Callable[[list[str]], torch.Tensor], texts: Sequence[str]):
        uniq = list(dict.fromkeys(texts))
        emb = encode(uniq).float() if uniq else torch.empty(0, 1)
        self._row = {t: i for i, t in enumerate(uniq)}
        self.emb = emb

    def __call__(self, texts: Sequence[str]) -> torch.Tensor:
        missing = [t for t in texts if t not in self._row]
        if missing:
            raise KeyError(f"text {missing[0]!r} was not embedded; pass it to TextTable")
        return self.emb[[self._row[t] for t in texts]]


@dataclass
class FrameTrainConfig:
    """Paper defaults (Training details: 40 epochs, AdamW, lr 5e-4, weight decay 0.2); `max_steps` caps a
    run for tests and smoke runs."""

    epochs: int = 40
    batch_segments: int = 32
    lr: float = 5e-4
    weight_decay: float = 0.2
    beta1: float = 0.9
    beta2: float = 0.98
    warmup_frac: float = 0.05
    max_steps: int | None = None
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def cosine_lr(step: int, total: int, warmup: int, peak: float) -> float:
    if step < warmup:
        return peak * (step + 1) / max(1, warmup)
    progress = (step - warmup) / max(1, total - warmup)
    return peak * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def train_frame_model(
    model,
    units: Sequence[FrameUnit],
    features: FrameFeatures,
    texts: TextTable,
    variants: Mapping[str, Sequence[str]],
    cfg: FrameTrainConfig,
    log: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Train `model.classify(image (B, D), text (B, 1, Dt))` on (pre, post) frame pairs; returns the log."""
    rng = random.Random(cfg.seed)
    torch.manual_seed(cfg.seed)
    pairs = []  # units with both a pre and a post frame; the others still give one-frame samples
    for eid, _, cam, seg in units:
        labels = seg.frame_labels()
        pre = [f for f in range(*seg.pre) if f in labels]
        post = [f for f in range(*seg.post) if f in labels]
        if pre or post:
            pairs.append((eid, cam, seg, pre, post))
    if not pairs:
        raise ValueError("no labelled frames in the training units")
    steps_per_epoch = math.ceil(len(pairs) / cfg.batch_segments)
    total = steps_per_epoch * cfg.epochs
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    warmup = int(round(cfg.warmup_frac * total))
    decay = [p for n, p in model.named_parameters() if p.dim() >= 2]
    no_decay = [p for n, p in model.named_parameters() if p.dim() < 2]
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}],
        lr=cfg.lr,
        betas=(cfg.beta1, cfg.beta2),
    )
    history = []
    model.train()
    order: list[int] = []
    for step in range(total):
        if len(order) < cfg.batch_segments:  # epoch-wise reshuffle, as a DataLoader would
            fresh = list(range(len(pairs)))
            rng.shuffle(fresh)
            order += fresh
        batch, order = order[: cfg.batch_segments], order[cfg.batch_segments :]
        keys, labels, sentences = [], [], []
        for j in batch:
            eid, cam, seg, pre, post = pairs[j]
            options = list(variants.get(seg.action) or [seg.action])
            text = rng.choice(options)
            lab = seg.frame_labels()
            for frames in (pre, post):
                if frames:
                    f = rng.choice(frames)
                    keys.append((eid, cam, f))
                    labels.append(lab[f])
                    sentences.append(text)
        for group in opt.param_groups:
            group["lr"] = cosine_lr(step, total, warmup, cfg.lr)
        logits = model.classify(features.get(keys), texts(sentences).unsqueeze(1))[:, 0]
        loss = F.cross_entropy(logits.float(), torch.tensor(labels))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        entry = {"step": step + 1, "loss": float(loss.detach()), "lr": opt.param_groups[0]["lr"]}
        history.append(entry)
        if log is not None:
            log(entry)
    model.eval()
    return history
