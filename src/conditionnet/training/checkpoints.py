"""Atomic, pickle-free checkpoints: tensors in safetensors, everything else in JSON.

    RUN_DIR/checkpoints/step-00000120/{model.safetensors, optimizer.safetensors, state.json}
    RUN_DIR/checkpoints/latest.json      -> {"dir": "step-00000120", "global_step": 120}

A checkpoint folder is written under a temporary name and renamed into place; `latest.json` is then
replaced atomically, so an interruption at any moment leaves the previous checkpoint intact.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from conditionnet.fileio import atomic_path, write_json_atomic
from conditionnet.runs.loading import CHECKPOINTS, LATEST


def save_safetensors_atomic(
    tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str] | None = None
) -> None:
    with atomic_path(path) as tmp:
        save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp), metadata=metadata)


def optimizer_to_safetensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """Split an optimizer state dict into tensors (safetensors) and JSON-able scalars."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict] = {}
    for pid, state in sd["state"].items():
        for name, value in state.items():
            if torch.is_tensor(value):
                tensors[f"state.{pid}.{name}"] = value
            else:
                scalars.setdefault(str(pid), {})[name] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_safetensors(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        _, pid, name = key.split(".", 2)
        state.setdefault(int(pid), {})[name] = value
    for pid, values in meta.get("scalars", {}).items():
        state.setdefault(int(pid), {}).update(values)
    groups = meta["param_groups"]
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def save_checkpoint(
    run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: dict, keep: int = 2
) -> Path:
    root = Path(run_dir) / CHECKPOINTS
    root.mkdir(parents=True, exist_ok=True)
    name = f"step-{int(state['global_step']):08d}"
    tmp = root / f".tmp-{name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        save_file(
            {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors")
        )
        opt_tensors, opt_meta = optimizer_to_safetensors(optimizer)
        rng = {"torch_rng": torch.get_rng_state()}
        save_file(
            {**{f"optim.{k}": v.contiguous() for k, v in opt_tensors.items()}, **rng},
            str(tmp / "optimizer.safetensors"),
        )
        write_json_atomic(tmp / "state.json", {**state, "optimizer": opt_meta})
        final = root / name
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    write_json_atomic(root / LATEST, {"dir": name, "global_step": int(state["global_step"])})
    existing = sorted(p for p in root.glob("step-*") if p.is_dir())
    for old in existing[: max(0, len(existing) - max(1, keep))]:
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(folder: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None) -> dict:
    """Restore model (and optimizer, torch RNG) in place; returns the JSON state."""
    folder = Path(folder)
    with open(folder / "state.json", encoding="utf-8") as fh:
        state = json.load(fh)
    model.load_state_dict(load_file(str(folder / "model.safetensors")), strict=True)
    extra = load_file(str(folder / "optimizer.safetensors"))
    if optimizer is not None:
        opt_tensors = {k[len("optim.") :]: v for k, v in extra.items() if k.startswith("optim.")}
        optimizer_from_safetensors(optimizer, opt_tensors, state["optimizer"])
    if "torch_rng" in extra:
        torch.set_rng_state(extra["torch_rng"])
    return state
