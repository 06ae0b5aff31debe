"""Evaluation as in the paper (Quantitative results): condition learning and anomaly detection on the validation split."""

from .metrics import classification_metrics
from .report import evaluate_run

__all__ = ["classification_metrics", "evaluate_run"]
