"""Read a trained run back: config.yaml (typed), model.safetensors (never a pickle), split.json.

A run directory holds config.yaml, split.json, model.safetensors once training finished, and
checkpoints/<step>/ with checkpoints/latest.json naming the newest complete one (written by training).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch loads with the model, not with the package
    import torch

CHECKPOINTS = "checkpoints"
LATEST = "latest.json"


class RunError(FileNotFoundError):
    """A run directory is missing a file or does not match the code; the message names it."""


@dataclass
class LoadedRun:
    run_dir: Path
    config: object  # TrainConfig
    model: torch.nn.Module
    split: dict | None


def latest_checkpoint(run_dir: Path) -> Path | None:
    pointer = Path(run_dir) / CHECKPOINTS / LATEST
    if not pointer.exists():
        return None
    with open(pointer, encoding="utf-8") as fh:
        folder = Path(run_dir) / CHECKPOINTS / json.load(fh)["dir"]
    return folder if (folder / "state.json").exists() else None


def load_run(run_dir: str | os.PathLike, weights: str = "model.safetensors") -> LoadedRun:
    """Config + weights of a run (safetensors only); falls back to the latest checkpoint's weights."""
    import yaml
    from safetensors.torch import load_file

    from conditionnet.models import build_model
    from conditionnet.pretrained import resolve_run

    from .config import config_from_dict

    run_dir = resolve_run(run_dir)  # `pretrained:NAME` names a shipped model's folder
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.exists():
        raise RunError(f"{cfg_path}: not found; {run_dir} is not a training run (train one with `conditionnet train`)")
    cfg = config_from_dict(yaml.safe_load(cfg_path.read_text(encoding="utf-8")), str(cfg_path))
    for key in ("text_path", "text_normaliser"):
        value = getattr(cfg.features, key)
        if value and not os.path.isabs(value) and (run_dir / value).is_dir():
            # a folder the run carries (a shipped model's text adapter or normaliser), read wherever the run is
            setattr(cfg.features, key, str(run_dir / value))
    path = run_dir / weights
    if not path.exists():
        latest = latest_checkpoint(run_dir)
        if latest is None:
            raise RunError(f"{path}: not found and no checkpoint in {run_dir / 'checkpoints'}; has training started?")
        path = latest / "model.safetensors"
    model = build_model(cfg.model)
    state = load_file(str(path))
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise RunError(
            f"{path}: weights do not match the architecture in {cfg_path} "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    model.eval()
    split_path = run_dir / "split.json"
    split = json.loads(split_path.read_text()) if split_path.exists() else None
    return LoadedRun(run_dir, cfg, model, split)
