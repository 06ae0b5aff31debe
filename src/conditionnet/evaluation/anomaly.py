"""Segment-level anomaly predictions from frame-level condition predictions (the monitor's rule)."""

from __future__ import annotations

from collections.abc import Mapping

from conditionnet.anomaly import DEFAULT_WINDOW, SegmentAnomaly, segment_anomaly

ANOMALY_CLASSES = ("normal", "anomalous")


def predict_segment_anomaly(predicted: Mapping[int, int], segment, window: int = DEFAULT_WINDOW) -> SegmentAnomaly:
    """`predicted`: frame -> predicted class for this segment's action (pre and post frames at least)."""
    return segment_anomaly(predicted, segment.pre, segment.post, segment.core, window)
