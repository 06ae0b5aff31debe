"""The monitoring timeline figure, laid out like the paper's (fig_monitoring_timeline.png).

Top panel: colour bands of the expected action (one hue per action) and phase (most saturated = pre,
medium = core, lightest = effect), with the predicted state of the current action over it
(precondition / effect / unsatisfied, one step per evaluated frame). Bottom panel: the same bands and
the anomaly signal, with a marker and the decision at each detected anomaly. Perturbations are dashed
vertical lines in both panels.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from conditionnet.fileio import save_figure_atomic

# paper palette: red, green, blue, magenta, teal, olive (then tab10 for longer tasks)
ACTION_COLOURS = ("#b22222", "#2ca02c", "#2323b4", "#b42eb4", "#23a5a5", "#b4961e")
PHASE_ALPHA = {"pre": 0.9, "core": 0.6, "post": 0.3}
# y positions in the paper's order (bottom to top)
Y_OF = {"precondition": 0, "effect": 1, "unsatisfied": 2}


def action_colour(i: int) -> str:
    if i < len(ACTION_COLOURS):
        return ACTION_COLOURS[i]
    import matplotlib

    return matplotlib.colormaps["tab10"](i % 10)


def _runs(labels: Sequence[dict]) -> list[tuple[int, int, str | None, str | None]]:
    """Contiguous (start, end, action, phase) runs of the per-frame labels."""
    runs = []
    for lab in labels:
        key = (lab.get("action"), lab.get("phase"))
        f = int(lab["frame"])
        if runs and runs[-1][2:] == key and runs[-1][1] == f:
            runs[-1] = (runs[-1][0], f + 1, *key)
        else:
            runs.append((f, f + 1, *key))
    return runs


def plot_timeline(run, path, title: str | None = None, perturbation_frames: Sequence[int] = ()) -> Path:
    """Write the two-panel timeline PNG for a `MonitorRun` (or anything with its fields)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    actions = list(run.actions)
    colour = {a: action_colour(i) for i, a in enumerate(actions)}
    n = max(1, len(run.frame_labels))
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(10, 5.2), sharex=True, gridspec_kw={"height_ratios": [1.4, 1.0], "hspace": 0.12}
    )
    for ax in (ax1, ax2):
        for start, end, action, phase in _runs(run.frame_labels):
            if action is None:
                continue
            ax.axvspan(start, end, color=colour.get(action, "grey"), alpha=PHASE_ALPHA.get(phase, 0.2), lw=0)
        for f in perturbation_frames:
            ax.axvline(f, color="red", ls="--", lw=1.2)
        ax.set_xlim(0, n)

    # predicted state of the action being executed, at each evaluated frame
    pts = [(r["frame"], Y_OF[r["predicted"]]) for r in run.results if r.get("predicted") in Y_OF]
    if pts:
        xs, ys = zip(*sorted(pts))
        ax1.step(xs, ys, where="post", color="black", lw=1.4)
    ax1.set_ylim(-0.3, 2.3)
    ax1.set_yticks([0, 1, 2], ["Precondition", "Effect", "Unsatisfied"], rotation=30)
    if title:
        ax1.set_title(title, fontsize=10)

    # anomaly signal: 1 from each anomaly's frame for a short stretch, so single events stay visible
    sig = np.zeros(n)
    for a in run.anomalies:
        sig[max(0, a.frame) : min(n, a.frame + 6)] = 1
    ax2.step(np.arange(n), sig, where="post", color="black", lw=1.8)
    # Labels of anomalies close together go on lower lines, so they do not print over each other.
    near = max(1, n // 6)  # frames one 7-pt label of ~38 characters spans on a ~9-inch axis
    level, last = 0, None
    for a in sorted(run.anomalies, key=lambda a: a.frame):
        level = (level + 1) % 4 if last is not None and a.frame - last < near else 0
        last = a.frame
        ax2.plot([a.frame], [1.0], marker="v", color="red", ms=8)
        ax2.annotate(
            a.decision.split(";")[0][:38],
            (a.frame, 1.0),
            xytext=(3, -16 - 9 * level),
            textcoords="offset points",
            fontsize=7,
            color="darkred",
        )
    ax2.set_ylim(-0.2, 1.3)
    ax2.set_yticks([0, 1], ["No anomaly", "Anomaly"], rotation=30)
    ax2.set_xlabel("Frame number")
    handles = [Patch(color=colour[a], label=a) for a in actions]
    fig.legend(
        handles=handles,
        loc="upper center",
        ncol=min(6, len(actions)),
        fontsize=7,
        frameon=True,
        bbox_to_anchor=(0.5, 1.0),
    )
    fig.subplots_adjust(top=0.86 if not title else 0.84, left=0.12, right=0.98, bottom=0.1)
    return save_figure_atomic(fig, path, dpi=130)
