"""Seeded train/validation split of episodes, stratified by outcome and action."""

from __future__ import annotations

import random
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from conditionnet.fileio import write_json_atomic

from .format import DatasetFormatError, read_json

if TYPE_CHECKING:
    from .reader import Dataset

SPLIT_FILE = "split.json"


def stratum(segments) -> str:
    """The stratification key of an episode: its actions and whether each succeeded."""
    return "|".join(f"{s.action}:{'fail' if s.anomalous else 'ok'}" for s in segments) or "empty"


def make_split(dataset: Dataset, seed: int = 0, train_ratio: float = 0.7) -> dict[str, Any]:
    """Split each stratum train_ratio / (1 - train_ratio); every stratum with ≥2 episodes reaches val."""
    if not 0.0 < train_ratio < 1.0:
        raise ValueError(f"train_ratio must be in (0, 1), got {train_ratio}")
    groups: dict[str, list[str]] = defaultdict(list)
    for eid in dataset.episode_ids:
        groups[stratum(dataset.meta(eid).segments)].append(eid)
    rng = random.Random(seed)
    train, val = [], []
    for key in sorted(groups):
        ids = sorted(groups[key])
        rng.shuffle(ids)
        n_val = int(round(len(ids) * (1.0 - train_ratio)))
        if len(ids) >= 2:
            n_val = min(max(n_val, 1), len(ids) - 1)
        val.extend(ids[:n_val])
        train.extend(ids[n_val:])
    return {
        "seed": seed,
        "train_ratio": train_ratio,
        "stratified_by": ["action", "success"],
        "train": sorted(train),
        "val": sorted(val),
    }


def write_split(root: str | Path, split: dict[str, Any]) -> Path:
    path = Path(root) / SPLIT_FILE
    write_json_atomic(path, split)
    return path


def read_split(root: str | Path) -> dict[str, Any]:
    path = Path(root) / SPLIT_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path}: no split; create one with `conditionnet data split {root}`")
    data = read_json(path)
    for key in ("train", "val"):
        if not isinstance(data.get(key), list):
            raise DatasetFormatError(f"{path}: field '{key}' must be a list of episode ids")
    return data
