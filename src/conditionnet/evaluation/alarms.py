"""`conditionnet calibrate`: fit calibrated alarm windows on one dataset, measure them on another.

    windows = calibrate_run(run, calibration_data, alphas=(0.05, 0.01))      # -> calibration.json content
    table = alarm_tradeoff(run, heldout_data, windows)                        # false alarms vs delay

Both read a run's per-frame predictions on every (segment, camera) of the scored episodes (the evaluation's
episode choice: a run's own validation split, or all of a dataset it never saw). The rule and the
guarantee are in `conditionnet.evaluation.calibration`.

A frame whose most probable class is below `min_confidence` is left out of a unit's predictions, as the
monitor leaves out an `uncertain` answer (neither a match nor a mismatch; `conditionnet.monitor.live`), so the
windows are calibrated on the rule the monitor applies. The value is recorded with the calibration data.

    windows, info = calibrated_windows("RUN/calibration.json", 0.01, actions)  # what monitor and review use
"""

from __future__ import annotations

import logging
import os
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from conditionnet.anomaly import DEFAULT_MIN_CONFIDENCE, segment_anomaly

from .calibration import PHASES, CalibrationError, calibrate_windows, phase_scores, windows_for

log = logging.getLogger(__name__)
UNIFORM_WINDOWS = (1, 2, 3, 4, 6, 8, 10, 12, 16)


@dataclass
class UnitPrediction:
    episode: str
    camera: str
    action: str
    segment: object  # datasets.Segment
    predicted: dict[int, int]  # frame -> predicted class for this segment's action (confident frames only)


def confident_classes(probs: dict, frames, index: int, min_confidence: float) -> dict[int, int]:
    """frame -> class of the frames whose most probable class reaches `min_confidence` (the others are
    uncertain, so unobserved for the rule)."""
    out = {}
    for f in frames:
        row = np.asarray(probs[(f, index)])
        best = int(np.argmax(row))
        if float(row[best]) >= min_confidence:
            out[f] = best
    return out


def unit_predictions(
    run_spec,
    data_dir,
    split: str | None = None,
    precision: str = "auto",
    progress: bool = True,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    text_normaliser: str | None = None,
):
    """Frame predictions of every (segment, camera) the evaluation would score; (units, what was scored).
    `text_normaliser`: as for `evaluate_run` (None: the run's own)."""
    from tqdm.auto import tqdm

    from conditionnet.datasets import Dataset
    from conditionnet.features.loading import open_token_source
    from conditionnet.prediction import Predictor
    from conditionnet.runs import load_run

    from .report import episodes_to_score, segment_probabilities

    run = load_run(run_spec)
    ds = Dataset(data_dir)
    episode_ids, scored = episodes_to_score(run.split, ds, split, run.run_dir)
    cameras = list(run.config.data.cameras) or list(ds.info.cameras)
    predictor = Predictor.of_run(run, amp=precision, text_normaliser=text_normaliser)
    source = open_token_source(run.config, data_dir, ds, strict_settings=True)
    units = []
    for eid in tqdm(episode_ids, desc="predict", unit="episode", disable=not progress):
        segs = list(enumerate(ds.meta(eid).segments))
        for cam in cameras:
            texts = {(eid, i, cam): seg.action for i, seg in segs}
            probs = segment_probabilities(predictor, source, eid, cam, segs, texts)
            for i, seg in segs:
                pred = confident_classes(probs, seg.frame_labels(), i, min_confidence)
                units.append(UnitPrediction(eid, cam, seg.action, seg, pred))
    return units, {
        "episodes": len(episode_ids),
        "split": scored,
        "data": str(data_dir),
        "min_confidence": min_confidence,
    }


def calibrate_units(units: list[UnitPrediction], alphas) -> dict:
    nominal = [u for u in units if not u.segment.anomalous]
    scores = [s for u in nominal for s in phase_scores(u.action, u.predicted, u.segment)]
    log.info("calibrating on %d nominal (segment, camera) units", len(nominal))
    return {
        "method": "split-conformal per action and phase, alpha/2 per phase (union bound over pre and post)",
        "nominal_units": len(nominal),
        "alphas": {f"{a:g}": calibrate_windows(scores, a) for a in alphas},
    }


def calibrate_run(
    run_spec,
    data_dir,
    alphas=(0.05, 0.01),
    split=None,
    precision="auto",
    progress=True,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> dict:
    units, scored = unit_predictions(run_spec, data_dir, split, precision, progress, min_confidence)
    return calibrate_units(units, alphas) | {"calibration_data": scored, "run": str(run_spec)}


def calibrated_windows(path: str | os.PathLike, alpha: float, actions) -> tuple[dict[str, dict[str, int]], dict]:
    """action -> phase -> window for `alpha` from a calibration file (the pooled windows for an action it did
    not see), and what the windows rest on: `path`, `alpha`, and the `min_confidence` of the calibration (None
    for a file made before uncertain answers were left out: every frame was judged).

    CalibrationError when the file is unreadable or has no windows for `alpha` (the message lists those it has)."""
    import json

    path = Path(path)
    try:
        calibration = json.loads(path.read_text(encoding="utf-8"))
        alphas = calibration["alphas"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CalibrationError(f"{path}: not a calibration file of `conditionnet calibrate` ({exc})") from None
    entry = alphas.get(f"{alpha:g}")
    if entry is None:
        raise CalibrationError(
            f"{path}: no windows for alpha {alpha:g} (it has {', '.join(alphas)}); pass one of those"
        )
    windows = {a: windows_for(entry, a) for a in actions}
    data = calibration.get("calibration_data") or {}
    return windows, {"path": str(path), "alpha": alpha, "min_confidence": data.get("min_confidence")}


def _rate(units: list[UnitPrediction], windows_of) -> dict:
    """False-alarm rate on nominal units; detection rate and delay on anomalous ones, for a window choice."""
    nominal = [u for u in units if not u.segment.anomalous]
    anomalous = [u for u in units if u.segment.anomalous]
    false_alarms = 0
    for u in nominal:
        seg = u.segment
        false_alarms += segment_anomaly(u.predicted, seg.pre, seg.post, seg.core, windows_of(u.action)).anomalous
    delays, detected = [], 0
    for u in anomalous:
        seg = u.segment
        verdict = segment_anomaly(u.predicted, seg.pre, seg.post, seg.core, windows_of(u.action))
        if verdict.anomalous:
            detected += 1
            delays.append(verdict.frame - getattr(seg, verdict.phase)[0] + 1)
    return {
        "false_alarm_rate": false_alarms / len(nominal) if nominal else float("nan"),
        "false_alarms": false_alarms,
        "nominal_units": len(nominal),
        "detection_rate": detected / len(anomalous) if anomalous else float("nan"),
        "anomalous_units": len(anomalous),
        "median_delay_frames": statistics.median(delays) if delays else None,
    }


def alarm_tradeoff(units: list[UnitPrediction], calibration: dict | None) -> list[dict]:
    """One row per rule: uniform windows (the paper's 8 among them) and each calibrated alpha."""
    rows = [
        {"rule": f"uniform {k}", "window": k} | _rate(units, lambda a, k=k: dict.fromkeys(PHASES, k))
        for k in UNIFORM_WINDOWS
    ]
    for key, entry in (calibration or {}).get("alphas", {}).items():
        row = _rate(units, lambda a, e=entry: windows_for(e, a))
        rows.append({"rule": f"calibrated alpha={key}", "alpha": float(key)} | row)
    return rows


def tradeoff_markdown(rows: list[dict]) -> str:
    lines = [
        "| rule | nominal false-alarm rate | false alarms / nominal | detection rate | median delay (frames) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        bound = f" (bound {r['alpha']:g})" if "alpha" in r else ""
        delay = "-" if r["median_delay_frames"] is None else f"{r['median_delay_frames']:g}"
        lines.append(
            f"| {r['rule']} | {r['false_alarm_rate']:.4f}{bound} | {r['false_alarms']}/{r['nominal_units']} "
            f"| {r['detection_rate']:.3f} | {delay} |"
        )
    return "\n".join(lines)


def plot_tradeoff(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    from conditionnet.fileio import save_figure_atomic

    from .plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    uni = [r for r in rows if "window" in r and r["median_delay_frames"] is not None]
    ax.plot([r["false_alarm_rate"] for r in uni], [r["median_delay_frames"] for r in uni], "o-", color="#1f77b4")
    for r in uni:
        ax.annotate(
            str(r["window"]),
            (r["false_alarm_rate"], r["median_delay_frames"]),
            fontsize=8,
            xytext=(3, 3),
            textcoords="offset points",
        )
    for r in rows:
        if "alpha" in r and r["median_delay_frames"] is not None:
            ax.plot(r["false_alarm_rate"], r["median_delay_frames"], "s", color="#d62728", ms=8)
            ax.axvline(r["alpha"], color="#d62728", ls=":", lw=1)
            ax.annotate(
                f"calibrated α={r['alpha']:g}",
                (r["false_alarm_rate"], r["median_delay_frames"]),
                fontsize=8,
                xytext=(4, -10),
                textcoords="offset points",
                color="#d62728",
            )
    ax.set_xlabel("false alarms per nominal (segment, camera)")
    ax.set_ylabel("median detection delay (frames from phase start)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = save_figure_atomic(fig, path, dpi=120)
    plt.close(fig)
    return out
