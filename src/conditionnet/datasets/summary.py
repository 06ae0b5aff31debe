"""What `conditionnet data info` shows: counts per action, outcome and failure kind, the class balance of the
labelled frames, and the phase lengths; as markdown tables and as one PNG (`plot_summary`)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .format import CONDITION_CLASSES, PHASES

#: the PNG `data info` writes beside the dataset's table (in the dataset folder)
PLOT_FILE = "info.png"


@dataclass
class DatasetSummary:
    episodes: int = 0
    frames: int = 0
    per_action: Counter = field(default_factory=Counter)  # (action, "success" | "failure") -> segments
    outcome: Counter = field(default_factory=Counter)  # "success" | "failure" -> segments
    kinds: Counter = field(default_factory=Counter)  # failure kind -> segments
    labels: Counter = field(default_factory=Counter)  # (action, class name) -> labelled frames
    lengths: dict[str, list[int]] = field(default_factory=lambda: {p: [] for p in PHASES})  # phase -> frames

    @property
    def actions(self) -> list[str]:
        return sorted({a for a, _ in self.per_action})

    def label_totals(self) -> dict[str, int]:
        return {c: sum(n for (_, cls), n in self.labels.items() if cls == c) for c in CONDITION_CLASSES}


def summarize(ds) -> DatasetSummary:
    """Counts of the dataset `ds` (a `Dataset`), from its episode metadata only (no frame is decoded)."""
    s = DatasetSummary(episodes=len(ds))
    for eid in ds.episode_ids:
        meta = ds.meta(eid)
        s.frames += meta.num_frames
        for seg in meta.segments:
            ok = "success" if not seg.anomalous else "failure"
            s.per_action[(seg.action, ok)] += 1
            s.outcome[ok] += 1
            s.kinds[seg.failure] += 1
            for label in seg.frame_labels().values():
                s.labels[(seg.action, CONDITION_CLASSES[label])] += 1
            for phase in PHASES:
                start, end = getattr(seg, phase)
                s.lengths[phase].append(end - start)
    return s


def markdown_tables(s: DatasetSummary) -> list[str]:
    lines = ["| action | success | failure | " + " | ".join(f"{c} frames" for c in CONDITION_CLASSES) + " |"]
    lines.append("|---|---:|---:|" + "---:|" * len(CONDITION_CLASSES))
    for action in s.actions:
        labels = " | ".join(str(s.labels[(action, c)]) for c in CONDITION_CLASSES)
        lines.append(
            f"| {action} | {s.per_action[(action, 'success')]} | {s.per_action[(action, 'failure')]} | {labels} |"
        )
    lines += ["", "| failure kind | segments |", "|---|---:|"]
    lines += [f"| {k} | {n} |" for k, n in sorted(s.kinds.items(), key=lambda kv: (-kv[1], kv[0]))]
    lines += ["", "| phase | segments | min | median | max frames |", "|---|---:|---:|---:|---:|"]
    for phase in PHASES:
        v = sorted(s.lengths[phase])
        if v:
            lines.append(f"| {phase} | {len(v)} | {v[0]} | {v[len(v) // 2]} | {v[-1]} |")
    return lines


def plot_summary(s: DatasetSummary, path: str | Path, title: str = "") -> Path:
    """Class balance of the labelled frames per action (stacked bars) and phase lengths (histograms), one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from conditionnet.fileio import save_figure_atomic

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 1.6 + 0.35 * max(4, len(s.actions))), squeeze=True)
    _class_balance(left, s)
    _phase_lengths(right, s)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure_atomic(fig, path, dpi=110)


def _class_balance(ax, s: DatasetSummary) -> None:
    colours = {"precondition": "#4c78a8", "effect": "#54a24b", "unsatisfied": "#e45756"}
    actions = s.actions or ["(no segments)"]
    left = [0] * len(actions)
    for cls in CONDITION_CLASSES:
        counts = [s.labels[(a, cls)] for a in actions]
        ax.barh(actions, counts, left=left, color=colours[cls], label=f"{cls} ({sum(counts)})")
        left = [x + c for x, c in zip(left, counts)]
    ax.invert_yaxis()
    ax.set_xlabel("labelled frames")
    ax.set_title("class balance per action")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3, frameon=False)


def _phase_lengths(ax, s: DatasetSummary) -> None:
    longest = max((max(v) for v in s.lengths.values() if v), default=1)
    bins = range(0, longest + 2)
    for phase in PHASES:
        if s.lengths[phase]:
            ax.hist(s.lengths[phase], bins=bins, alpha=0.6, label=f"{phase} ({len(s.lengths[phase])})")
    ax.set_xlabel("phase length (frames)")
    ax.set_ylabel("segments")
    ax.set_title("segment phase lengths")
    ax.legend(fontsize=8)


__all__ = ["PLOT_FILE", "DatasetSummary", "markdown_tables", "plot_summary", "summarize"]
