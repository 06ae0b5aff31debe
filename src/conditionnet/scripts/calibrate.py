"""`conditionnet calibrate --run RUN [--data DATA] [--alpha 0.05,0.01] [--heldout DATA2]`: calibrated alarms."""

from __future__ import annotations

import json
from pathlib import Path

from conditionnet.anomaly import DEFAULT_MIN_CONFIDENCE
from conditionnet.scripts import (
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    text_normaliser_errors,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="choose alarm streak lengths per action and phase for a nominal false-alarm rate <= alpha",
        description="Split-conformal calibration of the anomaly rule's window on the nominal segments of --data "
        "(default: the run's validation split), written to --out (default RUN/calibration.json). With --heldout, "
        "measures every rule's false-alarm rate and detection delay on other data and plots the trade-off. "
        "The guarantee and its assumptions: docs/monitoring.md, 'Calibrated alarms'.",
    )
    add_run_argument(p)
    p.add_argument("--data", default=None, help="calibration dataset (default: the run's own, validation split)")
    p.add_argument(
        "--alpha", default="0.05,0.01", help="target false-alarm rates per nominal segment (default 0.05,0.01)"
    )
    p.add_argument("--out", default=None, help="calibration file (default RUN/calibration.json)")
    p.add_argument("--heldout", default=None, help="dataset to measure false alarms and delay on (not --data)")
    p.add_argument(
        "--min-confidence",
        type=float,
        default=DEFAULT_MIN_CONFIDENCE,
        metavar="P",
        help="leave out frames whose most probable class is below P, as the monitor does with its uncertain "
        f"answers; give the monitor's --min-confidence (default {DEFAULT_MIN_CONFIDENCE:g}; 0: keep every frame)",
    )
    add_text_normaliser_argument(p)
    add_threads_argument(p)
    add_precision_argument(p)
    p.set_defaults(func=run)


def _alphas(value: str) -> list[float]:
    from conditionnet.cli import CLIError

    try:
        alphas = [float(a) for a in value.split(",") if a.strip()]
    except ValueError:
        raise CLIError(f"--alpha {value!r}: give comma-separated numbers in (0, 1), e.g. 0.05,0.01") from None
    if not alphas or any(not 0 < a < 1 for a in alphas):
        raise CLIError(f"--alpha {value!r}: every value must be in (0, 1)")
    return alphas


def run(args) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.evaluation.alarms import (
        alarm_tradeoff,
        calibrate_units,
        plot_tradeoff,
        tradeoff_markdown,
    )
    from conditionnet.evaluation.calibration import CalibrationError
    from conditionnet.fileio import write_json_atomic, write_text_atomic
    from conditionnet.pretrained import shipped_name

    apply_threads(args)
    alphas = _alphas(args.alpha)
    if not 0.0 <= args.min_confidence <= 1.0:
        raise CLIError(f"--min-confidence must be a probability in [0, 1], got {args.min_confidence}")
    data = args.data or _training_data(args.run)
    if args.out is None and shipped_name(args.run):
        raise CLIError("--out: give a file for a shipped model's calibration (its folder is part of the package)")
    out = Path(args.out) if args.out else Path(args.run) / "calibration.json"
    if args.heldout and Path(args.heldout).resolve() == Path(data).resolve():
        raise CLIError("--heldout must be another dataset than the calibration data, or the measurement is biased")
    units, scored = _unit_predictions(args, data)
    try:
        calibration = calibrate_units(units, alphas) | {"calibration_data": scored}
    except CalibrationError as exc:
        raise CLIError(str(exc)) from None
    write_json_atomic(out, calibration)
    for key, entry in calibration["alphas"].items():
        print(f"alpha {key}: windows pooled over actions {entry['pooled']}; per action " + json.dumps(entry["windows"]))
    print(f"calibration: {out}")
    if args.heldout:
        held, held_scored = _unit_predictions(args, args.heldout)
        rows = alarm_tradeoff(held, calibration)
        stem = out.with_suffix("")
        write_json_atomic(stem.with_name(stem.name + "_heldout.json"), {"heldout": held_scored, "rows": rows})
        table = tradeoff_markdown(rows)
        write_text_atomic(stem.with_name(stem.name + "_heldout.md"), table + "\n")
        plot_tradeoff(rows, stem.with_name(stem.name + "_heldout.png"), f"held-out: {args.heldout}")
        print(table)
    return 0


def _unit_predictions(args, data):
    """The frame predictions of `data` the options ask for (units, what was scored)."""
    from conditionnet.evaluation.alarms import unit_predictions

    with text_normaliser_errors(args):
        return unit_predictions(
            args.run,
            data,
            precision=args.precision,
            min_confidence=args.min_confidence,
            text_normaliser=args.text_normaliser,
        )


def _training_data(run_dir) -> str:
    from conditionnet.cli import CLIError

    summary = Path(run_dir) / "train_summary.json"
    if summary.exists():
        return json.loads(summary.read_text(encoding="utf-8"))["data_dir"]
    raise CLIError(f"{run_dir}: no training data recorded (train_summary.json); pass --data DATASET")
