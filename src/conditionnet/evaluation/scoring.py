"""Prediction and scoring for the baselines' own paths, the paper's way (the same metrics and anomaly
rule as every row; `report.evaluate_run` is the trainer rows' counterpart).

Condition learning: frame level, 3 classes, over `pre` and `post` frames. Anomaly detection: one
verdict per (segment, camera) from the monitor rule (`conditionnet.anomaly`) applied to the predicted
frames, or directly from a segment classifier (FINO-Net). Averages are scikit-learn `weighted`.

The `predict_*` functions turn a baseline's outputs on the validation units into `UnitPrediction`s:
per-frame MLPs (`training.frame`), FINO-Net windows (`training.fino_net`) and TP-VQA's answers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from conditionnet.anomaly import DEFAULT_WINDOW, segment_anomalous
from conditionnet.datasets.format import CONDITION_CLASSES, Segment
from conditionnet.models.fino_net import FinoNet
from conditionnet.models.tp_vqa import VQAAnswerer, frame_condition, ground, question
from conditionnet.training.fino_net import FinoTrainConfig, Window, to_input
from conditionnet.training.frame import FrameFeatures, FrameUnit, TextTable

# The anomaly classes and metric function of `conditionnet evaluate`, so baseline rows and trainer
# rows are scored identically.
from .anomaly import ANOMALY_CLASSES
from .metrics import classification_metrics


@dataclass
class UnitPrediction:
    """Predictions for one segment seen from one camera."""

    episode_id: str
    segment_index: int
    camera: str
    segment: Segment
    frames: dict[int, int] = field(default_factory=dict)  # frame -> predicted condition class
    anomalous: bool | None = None  # set directly by segment classifiers (FINO-Net)


def score_units(units: Sequence[UnitPrediction], window: int = DEFAULT_WINDOW, condition: bool = True) -> dict:
    """{"condition": metrics or None, "anomaly": metrics} over the given units."""
    y_true, y_pred, a_true, a_pred = [], [], [], []
    for u in units:
        if condition:
            for frame, label in u.segment.frame_labels().items():
                if frame in u.frames:
                    y_true.append(label)
                    y_pred.append(u.frames[frame])
        verdict = u.anomalous if u.anomalous is not None else segment_anomalous(u.frames, u.segment, window=window)
        a_true.append(int(u.segment.anomalous))
        a_pred.append(int(verdict))
    return {
        "condition": classification_metrics(y_true, y_pred, CONDITION_CLASSES) if condition else None,
        "anomaly": classification_metrics(a_true, a_pred, ANOMALY_CLASSES),
        "num_units": len(units),
    }


# ---- the baselines' predictions on (segment, camera) units ------------------------------------------


@torch.inference_mode()
def predict_frame_model(
    model,
    units: Sequence[FrameUnit],
    features: FrameFeatures,
    texts: TextTable,
    text_for: Callable[[FrameUnit], str] | None = None,
    batch_size: int = 512,
) -> list[UnitPrediction]:
    """Predicted class for each labelled frame of each unit; text defaults to the canonical action."""
    model.eval()
    out = []
    for unit in units:
        eid, i, cam, seg = unit
        frames = sorted(seg.frame_labels())
        sentence = text_for(unit) if text_for is not None else seg.action
        preds: dict[int, int] = {}
        for s in range(0, len(frames), batch_size):
            chunk = frames[s : s + batch_size]
            logits = model.classify(features.get([(eid, cam, f) for f in chunk]), texts([sentence]))[:, 0]
            preds.update(zip(chunk, logits.argmax(-1).tolist()))
        out.append(UnitPrediction(eid, i, cam, seg, preds))
    return out


@torch.inference_mode()
def predict_fino_net(
    model: FinoNet, windows: Sequence[Window], cfg: FinoTrainConfig, batch_size: int = 16
) -> list[UnitPrediction]:
    """One anomaly verdict per window; frames stay empty (FINO-Net does not predict conditions)."""
    model.eval()
    out = []
    for s in range(0, len(windows), batch_size):
        chunk = windows[s : s + batch_size]
        pred = model(to_input(chunk, cfg, None)).argmax(-1).tolist()
        out += [
            UnitPrediction(w.episode_id, w.segment_index, w.camera, w.segment, {}, bool(p)) for w, p in zip(chunk, pred)
        ]
    return out


def predict_tp_vqa(ds, units, answerer: VQAAnswerer, batch_size: int = 16):
    """Frame predictions for every labelled frame of each (segment, camera) unit."""
    from tqdm import tqdm

    out = []
    for eid, i, cam, seg in tqdm(list(units), desc="TP-VQA", unit="segment", leave=False):
        pre, eff = ground(seg.action)
        literals = pre + eff
        frames = sorted(seg.frame_labels())
        images = ds.read_frames(eid, cam, frames)
        asks = [(k, lit) for k in range(len(frames)) for lit in literals]
        answers: list[bool] = []
        for s in range(0, len(asks), batch_size):
            chunk = asks[s : s + batch_size]
            answers += answerer.answer_yes([images[k] for k, _ in chunk], [question(lit) for _, lit in chunk])
        holds = [ans == lit[2] for (_, lit), ans in zip(asks, answers)]
        n = len(literals)
        preds = {}
        for k, f in enumerate(frames):
            row = holds[k * n : (k + 1) * n]
            preds[f] = frame_condition(all(row[: len(pre)]), all(row[len(pre) :]))
        out.append(UnitPrediction(eid, i, cam, seg, preds))
    return out
