"""What an importer returns: episodes described, not yet read (`EpisodePlan`), with their cameras opened
lazily and their segments in source frame indices. `writing.run_import` checks and writes them."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ImportInputError
from .segments_csv import PhaseRanges, SegmentRow


@dataclass
class PlannedSegment:
    """A segment in *source* frame indices, with where it came from (for error messages)."""

    action: str
    ranges: PhaseRanges
    success: bool = True
    precondition_met: bool = True
    failure: str = "none"
    origin_file: str = ""
    origin_line: int | None = None

    def error(self, problem: str, fix: str) -> ImportInputError:
        return ImportInputError(self.origin_file, problem, fix, line=self.origin_line)


@dataclass
class CameraSource:
    """One camera of one episode: opens a fresh iterator over its source frames (any size), in order."""

    name: str  # file or folder shown in errors
    open: Callable[[], Iterator[np.ndarray]]


@dataclass
class EpisodePlan:
    episode_id: str
    source: str
    cameras: dict[str, CameraSource]
    num_frames: int  # source frames (all cameras aligned to these indices)
    segments: list[PlannedSegment]
    timestamps: Sequence[float] | None = None  # source time (s) of each frame; None: i / source_fps
    source_fps: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def segment_from_row(
    row: SegmentRow,
    action: str | None,
    default_ranges: PhaseRanges | None,
    success: bool | None,
    fix_action: str = "fill the 'action' column",
) -> PlannedSegment:
    """A PlannedSegment from a CSV row, with the format's defaults for cells the row leaves empty."""
    text = row.action or action
    if not text:
        raise row.error("no action text", fix_action)
    ranges = row.ranges or default_ranges
    if ranges is None:
        raise row.error(
            "no phase boundaries and the segment is too short (< 3 frames) to split in thirds",
            "fill pre_start..post_end",
        )
    ok = row.success if row.success is not None else (True if success is None else success)
    failure = row.failure or ("none" if ok else "failure")
    return PlannedSegment(
        action=canonical_text(text),
        ranges=ranges,
        success=ok,
        precondition_met=True if row.precondition_met is None else row.precondition_met,
        failure=failure,
        origin_file=row.file,
        origin_line=row.line,
    )


def thirds(start: int, end: int) -> PhaseRanges | None:
    """FINO-Net's own split of an execution: first third pre, middle core, last third post (None if < 3 frames)."""
    n = end - start
    if n < 3:
        return None
    k = n // 3
    return (start, start + k), (start + k, end - k), (end - k, end)


def canonical_text(text: str) -> str:
    """Action text as the dataset stores it: lower case, single spaces, no trailing full stop."""
    return " ".join(text.replace("_", " ").split()).rstrip(".").strip().lower()
