"""Confusion-matrix and per-episode timeline figures (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from conditionnet.fileio import save_figure_atomic

CLASS_COLORS = {0: "#1f77b4", 1: "#2ca02c", 2: "#d62728"}  # precondition, effect, unsatisfied
PHASE_COLORS = {"pre": "#cfe3f5", "core": "#e6e6e6", "post": "#d5f0d0"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_confusion(matrix: Sequence[Sequence[int]], classes: Sequence[str], title: str, path: Path) -> Path:
    plt = _plt()
    m = np.asarray(matrix, dtype=float)
    norm = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(classes), 1.2 + 1.2 * len(classes)))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            ax.text(
                j,
                i,
                f"{int(m[i, j])}\n{norm[i, j]:.0%}",
                ha="center",
                va="center",
                color="white" if norm[i, j] > 0.6 else "black",
                fontsize=9,
            )
    ax.set_xticks(range(len(classes)), classes, rotation=20)
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title)
    fig.tight_layout()
    return save_figure_atomic(fig, path, dpi=110)


def plot_timeline(
    episode_id: str, camera: str, num_frames: int, rows: list[dict], path: Path, class_names: Sequence[str]
) -> Path:
    """One row per segment: phase bands (expected), predicted class per frame, anomaly marker.

    rows: [{"action", "pre", "core", "post", "predicted": {frame: class}, "expected": {frame: class},
            "anomaly_frame": int | None, "anomalous_truth": bool}]
    """
    plt = _plt()
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(10, 1.3 + 0.75 * len(rows)))
    for r, row in enumerate(rows):
        y = len(rows) - 1 - r
        for phase in ("pre", "core", "post"):
            s, e = row[phase]
            ax.add_patch(plt.Rectangle((s - 0.5, y - 0.4), e - s, 0.8, color=PHASE_COLORS[phase], zorder=0))
        frames = sorted(row["predicted"])
        if frames:
            ax.scatter(
                frames,
                [y + 0.12] * len(frames),
                c=[CLASS_COLORS[row["predicted"][f]] for f in frames],
                s=14,
                marker="s",
                zorder=2,
            )
        exp = sorted(row["expected"])
        if exp:
            ax.scatter(
                exp, [y - 0.18] * len(exp), c=[CLASS_COLORS[row["expected"][f]] for f in exp], s=6, marker="|", zorder=2
            )
        if row.get("anomaly_frame") is not None:
            ax.scatter([row["anomaly_frame"]], [y + 0.3], marker="v", color="black", s=40, zorder=3)
        truth = "anomalous" if row["anomalous_truth"] else "ok"
        ax.text(num_frames + 1, y, truth, va="center", fontsize=8)
    ax.set_yticks(range(len(rows)), [row["action"] for row in reversed(rows)], fontsize=8)
    ax.set_xlim(-1, num_frames + 12)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlabel("frame")
    ax.set_title(f"{episode_id} / {camera}: predicted (squares) vs expected (ticks) condition; ▼ anomaly flagged")
    handles = [Patch(color=CLASS_COLORS[i], label=n) for i, n in enumerate(class_names)]
    handles += [Patch(color=c, label=f"{p} phase") for p, c in PHASE_COLORS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.5 / fig.get_figheight(), 1, 1))  # room for the legend below the axes
    return save_figure_atomic(fig, path, dpi=110)
