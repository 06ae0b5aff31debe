"""Scoring for the baselines' own paths, the paper's way (the same metrics and anomaly rule as every row).

Condition learning: frame level, 3 classes, over `pre` and `post` frames. Anomaly detection: one
verdict per (segment, camera) from the monitor rule (`conditionnet.anomaly`) applied to the predicted
frames, or directly from a segment classifier (FINO-Net). Averages are scikit-learn `weighted`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from conditionnet.anomaly import DEFAULT_WINDOW, segment_anomalous
from conditionnet.datasets.format import CONDITION_CLASSES, Segment

ANOMALY_CLASSES = ("normal", "anomalous")


def classification_metrics(y_true: Sequence[int], y_pred: Sequence[int], names: Sequence[str]) -> dict:
    """accuracy, weighted precision/recall/F1, per-class figures, confusion matrix: the evaluation
    package's function, so baseline rows and `conditionnet evaluate` are scored identically."""
    from conditionnet.evaluation.metrics import classification_metrics as shared

    return shared(y_true, y_pred, names)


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
