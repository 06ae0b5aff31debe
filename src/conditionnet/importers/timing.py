"""Frame rates and time: a source's rate from its timestamps, and which source frame each output frame
takes when the dataset is written at another rate."""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np


def estimate_fps(timestamps: Sequence[float]) -> float | None:
    """Median frame rate of a timestamp series; rounded to an integer when within 2% of one."""
    ts = np.asarray(timestamps, dtype=np.float64)
    if ts.size < 2:
        return None
    dt = np.diff(ts)
    dt = dt[dt > 0]
    if dt.size == 0:
        return None
    fps = 1.0 / float(np.median(dt))
    return float(round(fps)) if abs(fps - round(fps)) <= 0.02 * fps else round(fps, 3)


def sample_indices(timestamps: Sequence[float], out_fps: float) -> list[int]:
    """Source frame for each output tick t0 + j/out_fps: the nearest frame in time (non-decreasing)."""
    ts = np.asarray(timestamps, dtype=np.float64)
    if ts.size == 0:
        return []
    ticks = ts[0] + np.arange(0, math.floor((ts[-1] - ts[0]) * out_fps + 1e-6) + 1) / out_fps
    right = np.searchsorted(ts, ticks, side="left").clip(0, ts.size - 1)
    left = (right - 1).clip(0, ts.size - 1)
    nearest = np.where(np.abs(ts[left] - ticks) <= np.abs(ts[right] - ticks), left, right)
    return np.maximum.accumulate(nearest).astype(int).tolist()


def source_frame_map(
    num_frames: int, timestamps: Sequence[float] | None, source_fps: float | None, out_fps: float
) -> list[int]:
    """The source frame of each output frame.

    Every source frame is kept when the source runs at `out_fps`, or when it has neither timestamps nor a
    known rate (nothing to resample by); otherwise the frame nearest each output tick, timed by the
    timestamps or, without them, by `i / source_fps`.
    """
    if source_fps is None:
        times = timestamps
    elif abs(source_fps - out_fps) > 1e-6:
        times = timestamps if timestamps is not None else [i / source_fps for i in range(num_frames)]
    else:
        times = None
    return list(range(num_frames)) if times is None else sample_indices(times, out_fps)


def map_range(src_of_out: Sequence[int], rng: tuple[int, int]) -> tuple[int, int]:
    """A half-open range of source frames as the half-open range of the output frames that show them."""
    return bisect.bisect_left(src_of_out, rng[0]), bisect.bisect_left(src_of_out, rng[1])
