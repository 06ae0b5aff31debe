"""Where the monitor's condition probabilities come from.

A source answers, for one camera frame, the probabilities (precondition, effect, unsatisfied) of every
task action at once: an array of shape (A, 3) in the task's action order.

- `OracleSource`: labels measured from the world state at capture time (`MonitorWorld.measure`), as
  one-hot probabilities; tests the tree and the decisions without a model. `exact`: the monitor never
  calls its answers uncertain (`MonitorConfig.min_confidence` applies to the other sources).
- `ScriptedSource`: a function (frame index, action, oracle label) -> label or probabilities; used by
  tests for synthetic prediction streams (flicker, late anomalies).
- `ModelSource`: a trained ConditionNET run through the Predictor (backbone + State Transformer once
  per frame, Condition Transformer batched over the actions, text embeddings cached). Imports torch
  lazily, never pybullet.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

NUM_CLASSES = 3


@dataclass(frozen=True)
class Observation:
    """One captured camera frame and what the monitor knew when it was captured."""

    frame: int
    tick: int
    time: float  # world time of the capture (s)
    image: np.ndarray | None
    oracle: dict[str, int] | None = None
    context: dict = field(default_factory=dict)  # attempt id, action, phase at capture


class ConditionSource(Protocol):
    name: str
    actions: tuple[str, ...]
    needs_image: bool
    needs_oracle: bool

    def predict(self, obs: Observation) -> np.ndarray: ...


def one_hot(labels: Sequence[int], confidence: float = 1.0) -> np.ndarray:
    """Probabilities with `confidence` on the label and the rest split over the other two classes."""
    out = np.full((len(labels), NUM_CLASSES), (1.0 - confidence) / (NUM_CLASSES - 1), dtype=np.float32)
    out[np.arange(len(labels)), np.asarray(labels, dtype=int)] = confidence
    return out


class OracleSource:
    """The world's own measurement of each action's precondition/effect, as one-hot probabilities."""

    name = "oracle"
    needs_image = False
    needs_oracle = True
    exact = True  # measured labels: never `uncertain`, whatever `confidence` spreads over the classes

    def __init__(self, actions: Sequence[str], confidence: float = 1.0):
        self.actions = tuple(actions)
        self.confidence = float(confidence)

    def predict(self, obs: Observation) -> np.ndarray:
        if obs.oracle is None:
            raise ValueError(f"frame {obs.frame}: the oracle source needs world measurements (obs.oracle)")
        return one_hot([obs.oracle[a] for a in self.actions], self.confidence)


class ScriptedSource:
    """Synthetic predictions: `fn(obs, action)` returns a class or a probability triple.

    `obs.oracle` holds the measured labels and `obs.context` the tree's (attempt, action, phase) at capture,
    so a script can corrupt exactly the frames it wants (flicker, a run of mismatches in one phase).
    """

    name = "scripted"
    needs_image = False
    needs_oracle = True

    def __init__(self, actions: Sequence[str], fn: Callable[[Observation, str], object]):
        self.actions = tuple(actions)
        self.fn = fn

    def predict(self, obs: Observation) -> np.ndarray:
        rows = []
        for a in self.actions:
            out = self.fn(obs, a)
            if np.ndim(out) == 0:
                rows.append(one_hot([int(out)])[0])
            else:
                rows.append(np.asarray(out, dtype=np.float32))
        return np.stack(rows)


def load_predictor(run_dir: str | Path, precision: str = "auto", text_normaliser: str | None = None):
    """The `conditionnet.prediction.Predictor` of a run dir (model.safetensors + config.yaml) or `pretrained:NAME`
    (`text_normaliser`: see `Predictor.from_run`)."""
    from conditionnet.pretrained import resolve_run

    run_dir = resolve_run(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist; pass --run a trained run dir or --oracle")
    from conditionnet.prediction import Predictor

    return Predictor.from_run(run_dir, amp=precision, text_normaliser=text_normaliser)


class ModelSource:
    """ConditionNET on the camera frame: one batch of all task actions per frame."""

    name = "model"
    needs_image = True
    needs_oracle = False

    def __init__(self, predictor, actions: Sequence[str], warmup: bool = False, texts: Mapping[str, str] | None = None):
        self.predictor = predictor
        self.actions = tuple(actions)
        # what the model is asked per action: the canonical text, or the user's wording (`monitor --texts`)
        self.queries = [(texts or {}).get(a, a) for a in self.actions]
        warm = getattr(predictor, "embed_actions", None)
        if callable(warm):  # text embeddings once, before the first frame
            warm(list(self.queries))
        encoder = getattr(predictor, "image_encoder", None)  # load the backbone now, not on frame 0
        self.description = repr(encoder) if encoder is not None else type(predictor).__name__
        if warmup:  # first calls pay one-time kernel set-up; keep that out of the first frame's latency
            self.predictor.predict(np.zeros((1, 224, 224, 3), np.uint8), list(self.queries))

    @classmethod
    def from_run(
        cls,
        run_dir: str | Path,
        actions: Sequence[str],
        precision: str = "auto",
        texts: Mapping[str, str] | None = None,
        text_normaliser: str | None = None,
    ) -> ModelSource:
        return cls(load_predictor(run_dir, precision, text_normaliser), actions, warmup=True, texts=texts)

    def predict(self, obs: Observation) -> np.ndarray:
        if obs.image is None:
            raise ValueError(f"frame {obs.frame}: the model source needs a camera image (the world rendered none)")
        out = self.predictor.predict(obs.image[None], list(self.queries))
        out = out.detach().cpu().numpy() if hasattr(out, "detach") else np.asarray(out)
        out = np.asarray(out, dtype=np.float32).reshape(len(self.actions), NUM_CLASSES)
        return out
