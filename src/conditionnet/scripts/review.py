"""`conditionnet review --run RUN --data DATASET [--episodes ...] --out DIR`: replay recorded episodes through
the live monitor and say, per action segment, whether its precondition was violated, its effect failed, or it
went as planned.

    conditionnet review --run runs/full --data data/so100 --out out/review_so100
    conditionnet review --run pretrained:bartending --data data/mine --episodes run_001,run_003 --out out/r
    conditionnet review --run runs/full --data data/so100 --alarm calibrated --alpha 0.01 --out out/r

Writes review.md (agreement with the labels, the flagged segments sorted by confidence, every segment),
review.json and timelines/<episode>.png. Works on any dataset in the conditionnet format (`conditionnet data
import` writes one from LeRobot, folders of frames, FINO-Net's FAILURE data, ...); `--no-labels` for
recordings whose success flags were not annotated. `--rerun FILE.rrd` also records the replay for the rerun
viewer (one episode: FILE; several: FILE-<episode>.rrd). The anomaly rule's options are `monitor`'s:
`--window`, `--alarm calibrated --alpha A [--calibration FILE]`, `--min-confidence P`.
"""

from __future__ import annotations

from conditionnet.scripts import (
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    load_predictor,
)
from conditionnet.scripts.monitor import add_alarm_arguments, calibrated_windows, check_alarm_arguments


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "review",
        help="replay recorded episodes through the monitor: per segment precondition violated / effect failed / nominal",
        description="Replays a dataset's episodes frame by frame through LiveMonitor with its action segments.",
    )
    add_run_argument(p)
    p.add_argument("--data", required=True, help="dataset directory (conditionnet format, e.g. from `data import`)")
    p.add_argument(
        "--episodes",
        help="episode ids, comma-separated, or train / val (the dataset's split.json); default: every episode",
    )
    p.add_argument("--out", required=True, help="output directory for review.md, review.json and timelines/")
    p.add_argument("--camera", help="camera to review (default: the dataset's first)")
    add_alarm_arguments(p)
    p.add_argument("--no-labels", action="store_true", help="ignore the segments' success flags (not annotated)")
    p.add_argument("--no-timelines", action="store_true", help="skip the per-episode timeline PNGs")
    p.add_argument("--batch-size", type=int, default=16, help="frames per model call (default 16)")
    p.add_argument(
        "--rerun",
        default=None,
        metavar="FILE.rrd",
        help="also write a rerun recording of each episode: camera, per-action probabilities, phases, alarms and "
        "verdicts on the frame timeline (several episodes: FILE-<episode>.rrd; "
        "needs pip install 'conditionnet[rerun]')",
    )
    add_text_normaliser_argument(p)
    add_threads_argument(p)
    add_precision_argument(p)
    p.set_defaults(func=run)


def select_episodes(ds, spec: str | None) -> list[str]:
    from conditionnet.cli import CLIError

    ids = list(ds.episode_ids)
    if not spec:
        return ids
    if spec in ("train", "val"):
        try:
            part = ds.split().get(spec, [])
        except (OSError, ValueError) as exc:
            raise CLIError(f"--episodes {spec}: cannot read {ds.root / 'split.json'} ({exc})") from None
        return [e for e in part if e in set(ids)]
    wanted = [e.strip() for e in spec.split(",") if e.strip()]
    unknown = [e for e in wanted if e not in set(ids)]
    if unknown:
        shown = ", ".join(ids[:8]) + (" ..." if len(ids) > 8 else "")
        raise CLIError(f"--episodes: {', '.join(unknown)} not in {ds.root}; its episodes are {shown}")
    return wanted


def run(args) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.datasets import Dataset, DatasetFormatError
    from conditionnet.evaluation.metrics import classification_metrics
    from conditionnet.monitor.review import review_dataset, task_actions, write_review

    check_alarm_arguments(args)
    if args.batch_size < 1:
        raise CLIError(f"--batch-size must be >= 1, got {args.batch_size}")
    try:
        ds = Dataset(args.data)
    except DatasetFormatError as exc:
        raise CLIError(str(exc)) from None
    episodes = select_episodes(ds, args.episodes)
    if not episodes:
        raise CLIError(f"{ds.root}: no episodes to review (--episodes {args.episodes!r})")
    windows, alarm = None, None
    if args.alarm == "calibrated":
        windows, alarm = calibrated_windows(args, task_actions(ds, episodes))
    if args.rerun:
        from conditionnet.scripts.monitor import check_rerun

        check_rerun(args.rerun)
    apply_threads(args)
    predictor = load_predictor(args)
    try:
        review = review_dataset(
            ds,
            predictor,
            episodes,
            camera=args.camera,
            window=args.window,
            windows=windows,
            alarm=alarm,
            min_confidence=args.min_confidence,
            labels=not args.no_labels,
            batch=args.batch_size,
            run_name=str(args.run),
            rerun=args.rerun,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    files = write_review(review, args.out, score=classification_metrics, timelines=not args.no_timelines)
    _print_summary(review, files)
    return 0


def _print_summary(review, files: dict) -> None:
    flagged, uncertain = review.flagged(), review.uncertain()
    checked = sum(len(s.predicted) + len(s.uncertain) for s in review.segments)
    print(
        f"reviewed {len(review.episodes)} episode(s), {len(review.segments)} segment(s): {len(flagged)} flagged, "
        f"{len(uncertain)} uncertain; {sum(len(s.uncertain) for s in review.segments)} of {checked} checked frames "
        f"uncertain (top class below {review.min_confidence:g})"
    )
    for s in flagged[:10]:
        print(
            f"  {s.episode} #{s.index} {s.action}: {s.verdict} at frame {s.alarm_frame} (confidence {s.confidence:.2f})"
        )
    if review.agreement:
        a = review.agreement
        print(
            f"agreement with the labels: {a['agreeing']}/{a['segments']} verdicts; anomaly F1 {a['anomaly']['f1']:.3f}"
        )
    recordings = [e.recording for e in review.episodes if e.recording]
    if recordings:
        print(f"rerun recordings (open with `rerun FILE.rrd`): {', '.join(recordings)}")
    print(f"report: {files['markdown']}")
