"""Tiny drawn datasets for tests and smoke runs: no simulator, no downloads, a few KB each.

Each episode is one action. A coloured block (one colour per action) sits low in the frame during
`pre` and rises during `core`; in `post` it is high on success, or lies on its side (wide and low)
on failure. A missing precondition leaves the block out of the frame entirely. The classes are
therefore visually separable, which lets tests check that training actually learns.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .format import Segment
from .writer import DatasetWriter

DEFAULT_ACTIONS = ("lift block", "lower block", "sweep floor")
_COLOURS = ((220, 40, 40), (40, 180, 60), (40, 80, 220), (200, 180, 40), (160, 60, 200), (40, 200, 200))


def _draw(size: int, colour, y: float, lying: bool, present: bool, jitter: float, cam: int) -> np.ndarray:
    img = np.zeros((size, size, 3), np.uint8)
    img[:] = (90 + 30 * cam, 90, 100)
    img[int(size * 0.75) :, :] = (150, 120, 90)  # table
    if present:
        w, h = (0.35, 0.12) if lying else (0.12, 0.3)
        cx = 0.5 + jitter
        x0, x1 = int((cx - w / 2) * size), int((cx + w / 2) * size)
        y1 = int(y * size)
        y0 = max(0, y1 - int(h * size))
        img[y0:y1, max(0, x0) : x1] = colour
    return img


def make_synthetic_dataset(
    root: str | Path,
    episodes: int = 12,
    actions: Sequence[str] = DEFAULT_ACTIONS,
    failure_rate: float = 0.25,
    frames: tuple[int, int, int] = (6, 4, 6),
    image_size: int = 32,
    cameras: Sequence[str] = ("front", "side"),
    seed: int = 0,
    video: str = "mp4",
    split: bool = True,
) -> Path:
    """Write a small labelled dataset to `root` and return its path."""
    rng = np.random.default_rng(seed)
    writer = DatasetWriter(
        root, suite="synthetic", fps=10, cameras=cameras, image_size=(image_size, image_size), video=video
    )
    n_pre, n_core, n_post = frames
    total = n_pre + n_core + n_post
    for e in range(episodes):
        action_idx = e % len(actions)
        action = actions[action_idx]
        colour = _COLOURS[action_idx % len(_COLOURS)]
        failed = rng.random() < failure_rate
        precondition_met = not (failed and rng.random() < 0.3)
        success = not failed
        failure = "none" if success else ("missing_object" if not precondition_met else "drop")
        jitter = float(rng.uniform(-0.15, 0.15))
        eid = f"ep{e:04d}"
        with writer.episode(eid, extra={"synthetic": True, "seed": seed}) as ep:
            for f in range(total):
                if f < n_pre:
                    y, lying = 0.75, False
                elif f < n_pre + n_core:
                    y, lying = 0.75 - 0.4 * (f - n_pre + 1) / (n_core + 1), False
                else:
                    y, lying = (0.35, False) if success else (0.75, True)
                ep.add_frame(
                    {
                        cam: _draw(image_size, colour, y, lying, precondition_met, jitter, c)
                        for c, cam in enumerate(cameras)
                    }
                )
            ep.add_segment(
                Segment(
                    action=action,
                    pre=(0, n_pre),
                    core=(n_pre, n_pre + n_core),
                    post=(n_pre + n_core, total),
                    success=success and precondition_met,
                    precondition_met=precondition_met,
                    failure=failure,
                )
            )
    if split:
        writer.write_split(seed=seed)
    return Path(root)
