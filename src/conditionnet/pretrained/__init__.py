"""Trained models that ship inside the package, named `pretrained:NAME` wherever a run directory is taken.

    conditionnet info pretrained:bartending          # prints the model card
    conditionnet monitor --run pretrained:bartending --scenario nominal --out mon
    Predictor.from_run("pretrained:bartending")

Each model is a folder `conditionnet/pretrained/<NAME>/` laid out like a finished training run, so the same
loader reads both: `config.yaml` (the run's typed config), `model.safetensors` (the trainable weights in
bf16; the frozen backbone and text encoder come from their own packages), `README.md` (the model card) and
`metrics.json` (its measured figures and what it was trained on, including the simulator version).

A shipped folder is read-only: commands that write next to a run (e.g. `evaluate`) write elsewhere for it.
This module only locates files; it imports nothing heavy.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

PREFIX = "pretrained:"
CARD = "README.md"
METRICS = "metrics.json"


class PretrainedError(FileNotFoundError):
    """A `pretrained:NAME` that does not name a shipped model; the message lists the ones that exist."""


def _root() -> Path:
    return Path(str(resources.files(__name__)))


def available() -> list[str]:
    """Names of the shipped models (folders holding a config.yaml and model.safetensors)."""
    root = _root()
    return sorted(
        p.name for p in root.iterdir() if (p / "config.yaml").is_file() and (p / "model.safetensors").is_file()
    )


def is_pretrained(spec: str | os.PathLike) -> bool:
    return isinstance(spec, str) and spec.startswith(PREFIX)


def pretrained_dir(name: str) -> Path:
    """The folder of shipped model `name`; PretrainedError listing the choices when there is none."""
    names = available()
    if name not in names:
        choices = ", ".join(PREFIX + n for n in names) or "none are installed"
        raise PretrainedError(f"{PREFIX}{name}: no such shipped model (available: {choices})")
    return _root() / name


def resolve_run(spec: str | os.PathLike) -> Path:
    """`pretrained:NAME` -> its folder inside the package; anything else is a run directory path."""
    if is_pretrained(spec):
        return pretrained_dir(str(spec)[len(PREFIX) :])
    return Path(spec)


def shipped_name(run_dir: str | os.PathLike) -> str | None:
    """NAME when `run_dir` is (or names) a shipped model, else None."""
    if is_pretrained(run_dir):
        return str(run_dir)[len(PREFIX) :]
    path = Path(run_dir).resolve()
    root = _root().resolve()
    return path.name if path.parent == root and path.name in available() else None


def read_metrics(run_dir: str | os.PathLike) -> dict:
    """The shipped model's metrics.json ({} when the folder has none)."""
    path = resolve_run(run_dir) / METRICS
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def simulator_mismatch(run_dir: str | os.PathLike, installed: str) -> str | None:
    """A warning when the model was trained on data from another simulator version than `installed`.

    The simulator's look and physics define what the model has learned; after a deliberate change to the
    simulator the shipped model is stale until retrained (the card's command) and re-shipped.
    """
    trained = read_metrics(run_dir).get("trained_on", {}).get("simulator_version")
    if trained is None or str(trained) == str(installed):
        return None
    return (
        f"{run_dir}: trained on simulator version {trained}, but the installed simulator is version {installed}; "
        "its figures may not hold on this simulator's frames (retrain and re-ship: see the model card)"
    )
