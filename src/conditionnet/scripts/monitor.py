"""`conditionnet monitor`: run a suite's task on the simulated robot under execution monitoring.

    conditionnet monitor --oracle --scenario push_spill --out out/monitor
    conditionnet monitor --run runs/sim_paper --scenario all --out out/monitor
    conditionnet monitor --tree                          # print the behaviour tree and exit
    conditionnet monitor --tree --suite my_task.yaml     # the tree of any suite (docs/suites.md)

Writes, per scenario, events.jsonl, timeline.png, camera_overlay.mp4, summary.json and the tree; with
several scenarios also summary.json / summary.md (one line per scenario) in --out. `--rerun FILE.rrd` also
records each run for the rerun viewer (FILE-<scenario>.rrd, FILE-seed-N-<scenario>.rrd for several).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from conditionnet.scripts import (
    RUN_HELP,
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    text_normaliser_errors,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "monitor", help="execution monitoring on the simulated robot (behaviour tree + ConditionNET)"
    )
    add_run_argument(p, required=False, help=RUN_HELP + "; omit with --oracle")
    p.add_argument("--oracle", action="store_true", help="use labels measured from the sim state instead of the model")
    p.add_argument(
        "--suite",
        default="bartending",
        metavar="NAME|FILE",
        help="the task: a packaged suite or a suite YAML file (default bartending); --tree and --list work on "
        "any suite, scenarios need one with a simulator",
    )
    p.add_argument("--scenario", default="nominal", help="scenario name, comma-separated names, or 'all' (see --list)")
    p.add_argument("--out", default="monitor_out", help="output directory (default: monitor_out)")
    p.add_argument(
        "--seed",
        default="0",
        help="scene seed, or several: 0,3,7 or 0-4 (then OUT/seed-N/ per seed and OUT/pass_rate.md)",
    )
    add_alarm_arguments(p, oracle_note=True)
    p.add_argument(
        "--latency-ms",
        type=float,
        default=None,
        help="virtual inference latency per frame in ms (default: 0 for the oracle, measured for the model)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run inference in a worker thread against the wall clock, pacing ticks at the camera rate",
    )
    p.add_argument(
        "--evaluate-all",
        action="store_true",
        help="evaluate every frame, also those no tree node reads (core motion, idle with nothing "
        "to check; skipped by default), e.g. to compare dropped frames",
    )
    p.add_argument("--image-size", type=int, default=224, help="camera image side in pixels (default 224)")
    p.add_argument("--camera", default="front", choices=("front", "side"), help="sim camera the monitor sees")
    p.add_argument(
        "--renderer",
        choices=("tiny", "egl", "auto"),
        help="sim camera renderer (default: the one the run's training data was generated with, else tiny)",
    )
    p.add_argument("--no-video", action="store_true", help="skip the overlay MP4 (the oracle then renders nothing)")
    p.add_argument(
        "--rerun",
        default=None,
        metavar="FILE.rrd",
        help="also write a rerun recording: camera, per-action probabilities, phases, anomalies and the running "
        "node on the frame timeline (open with `rerun FILE.rrd`; several scenarios: FILE-<scenario>.rrd, "
        "several seeds: FILE-seed-<s>-<scenario>.rrd; needs pip install 'conditionnet[rerun]')",
    )
    add_threads_argument(p)
    p.add_argument(
        "--texts",
        default=None,
        metavar="FILE",
        help="YAML of action -> sentences (as for `evaluate --texts`): ask the model with the first sentence of "
        "each action listed instead of its canonical text",
    )
    add_text_normaliser_argument(p)
    add_precision_argument(p)
    p.add_argument("--max-ticks", type=int, default=3000, help="stop after this many ticks (default 3000)")
    p.add_argument("--list", action="store_true", help="list the scenarios and their expected outcomes, then exit")
    p.add_argument("--tree", action="store_true", help="print the behaviour tree, write it to --out, then exit")
    p.set_defaults(func=_monitor)


def add_alarm_arguments(p, oracle_note: bool = False) -> None:
    """The anomaly rule's options, the same for `monitor` and `review`: --window, --alarm, --alpha,
    --calibration, --min-confidence."""
    p.add_argument("--window", type=int, default=8, help="consecutive mismatching frames for an anomaly (default 8)")
    p.add_argument(
        "--alarm",
        choices=("window", "calibrated"),
        default="window",
        help="window: --window frames everywhere (the paper's rule); calibrated: the per-action, per-phase windows "
        "of `conditionnet calibrate` for a nominal false-alarm rate <= --alpha",
    )
    p.add_argument(
        "--alpha", type=float, default=None, help="with --alarm calibrated: the false-alarm bound (default 0.01)"
    )
    p.add_argument(
        "--calibration",
        default=None,
        help="with --alarm calibrated: the calibration file (default RUN/calibration.json)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=None,  # conditionnet.monitor.live.DEFAULT_MIN_CONFIDENCE, imported when the command runs
        metavar="P",
        help="an answer whose most probable class is below P is `uncertain`: logged and counted, neither a match "
        "nor a mismatch (default 0.5; 0: never)" + ("; the oracle is never uncertain" if oracle_note else ""),
    )


def check_alarm_arguments(args) -> None:
    """Refuse bad values and options the chosen rule would ignore; fills in the defaults of --min-confidence
    and, for --alarm calibrated, of --alpha."""
    from conditionnet.cli import CLIError
    from conditionnet.monitor.live import DEFAULT_MIN_CONFIDENCE

    if args.min_confidence is None:
        args.min_confidence = DEFAULT_MIN_CONFIDENCE
    if args.alarm != "calibrated":
        given = [f"--{name}" for name in ("alpha", "calibration") if getattr(args, name) is not None]
        if given:
            raise CLIError(f"{' and '.join(given)} only apply with --alarm calibrated (add it, or drop them)")
    elif args.alpha is None:
        args.alpha = 0.01
    if args.window < 1:
        raise CLIError(f"--window must be >= 1, got {args.window}")
    if not 0.0 <= args.min_confidence <= 1.0:
        raise CLIError(
            f"--min-confidence must be a probability in [0, 1] (0: never uncertain), got {args.min_confidence}"
        )


def calibrated_windows(args, actions) -> tuple[dict[str, dict[str, int]], str]:
    """action -> phase -> window for --alpha from --calibration (default RUN/calibration.json; pooled windows
    for an action it did not see), and where they came from, for `--alarm calibrated`."""
    from conditionnet.cli import CLIError
    from conditionnet.evaluation.alarms import calibrated_windows as load_windows
    from conditionnet.evaluation.calibration import CalibrationError

    path = Path(args.calibration) if args.calibration else Path(args.run) / "calibration.json"
    if not path.exists():
        raise CLIError(
            f"{path}: no calibration; make one with `conditionnet calibrate --run {args.run}` or pass --calibration"
        )
    try:
        windows, info = load_windows(path, args.alpha, actions)
    except CalibrationError as exc:
        raise CLIError(str(exc)) from None
    used = info["min_confidence"] or 0.0
    if abs(used - args.min_confidence) > 1e-9:
        print(
            f"warning: {path} was calibrated with min confidence {used:g} (uncertain answers left out below it), "
            f"this run uses {args.min_confidence:g}: the alpha bound assumes the same rule; recalibrate, or pass "
            f"--min-confidence {used:g}",
            file=sys.stderr,
        )
    print(f"calibrated alarms (alpha {args.alpha:g}, {path}): {windows}")
    return windows, f"alpha {args.alpha:g}, {path}"


def _calibrated_windows(args) -> dict:
    from conditionnet.cli import CLIError
    from conditionnet.monitor.runner import task_actions

    if args.oracle:
        raise CLIError("--alarm calibrated needs a model (--run); the oracle's labels need no calibration")
    return calibrated_windows(args, task_actions(_suite(args)))[0]


def _model_source(args):
    """The model source asking with the first sentence per action of ``args.texts`` (absent: the canonical
    text), read as ``args.text_normaliser`` says."""
    from conditionnet.monitor.condition_sources import ModelSource
    from conditionnet.monitor.runner import task_actions

    actions = list(task_actions(_suite(args)))
    texts = _first_texts(args.texts, actions) if args.texts else None
    with text_normaliser_errors(args):
        source = ModelSource.from_run(args.run, actions, args.precision, texts, args.text_normaliser)
    if texts:
        _check_misread(source.predictor.text_encoder, texts, f"--texts {args.texts}")
    return source


def _first_texts(path: str, actions: list[str]) -> dict[str, str]:
    """action -> the first sentence `--texts` lists for it."""
    from conditionnet.cli import CLIError
    from conditionnet.evaluation.texts import TextsFileError, load_texts

    try:
        texts = {a: s[0] for a, s in load_texts(path, actions).items()}
    except TextsFileError as exc:
        raise CLIError(str(exc)) from None
    print(f"action texts from {path}: " + "; ".join(f"{a} -> {t!r}" for a, t in texts.items()))
    return texts


def _check_misread(encoder, texts: dict[str, str], where: str) -> None:
    """With a text normaliser, name the sentences it reads as another action than the one they are for: the
    monitor would check that other action's conditions. Snapped (`features.text_snap`), the model is asked
    exactly that other action's sentence, so the run is refused; otherwise it is a warning."""
    from conditionnet.cli import CLIError
    from conditionnet.evaluation.texts import misread_phrasings

    for m in misread_phrasings(encoder, {action: [sentence] for action, sentence in texts.items()}) or []:
        said = (
            f"the text normaliser reads {m['sentence']!r} (for {m['action']!r}) as {m['read_as']!r} "
            f"(cosine {m['cosine']:.2f})"
        )
        if getattr(encoder, "snap", False):
            raise CLIError(
                f"{where}: {said}, and snaps it there, so the monitor would check {m['read_as']!r} in its place; "
                f"reword it or give the canonical sentence {m['action']!r}"
            )
        print(f"warning: {said}; reword it")


def _seed_list(value: str) -> list[int]:
    from conditionnet.cli import CLIError

    seeds: list[int] = []
    try:
        for part in (v.strip() for v in str(value).split(",") if v.strip()):
            lo, dash, hi = part.partition("-") if not part.startswith("-") else (part, "", "")
            if dash and int(hi) < int(lo):
                raise ValueError(part)
            seeds += list(range(int(lo), int(hi) + 1)) if dash else [int(lo)]
    except ValueError:
        raise CLIError(f"--seed {value!r}: give an integer, a list (0,3,7) or a range (0-4)") from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise CLIError(f"--seed {value!r}: give distinct non-negative seeds, e.g. 0 or 0-4")
    return seeds


def check_rerun(path: str) -> None:
    """Stop before the run when rerun-sdk is missing or the recording's name is not an .rrd file."""
    from conditionnet.cli import CLIError
    from conditionnet.monitor.recording import RerunMissingError, import_rerun

    if not path.endswith(".rrd"):
        raise CLIError(f"--rerun {path}: give a file name ending in .rrd (the rerun viewer opens those)")
    try:
        import_rerun()
    except RerunMissingError as exc:
        raise CLIError(f"--rerun: {exc}") from None


def run_warnings(run_dir, suite) -> list[str]:
    """Why the model of `run_dir` may not hold on `suite`'s scenes: another suite, or another simulator version."""
    from conditionnet.monitor.runner import trained_suite
    from conditionnet.pretrained import simulator_mismatch
    from conditionnet.sim.simulators import SIMULATOR_NAMES, simulator_version

    warnings = []
    trained = trained_suite(run_dir)
    if trained is not None and trained != suite.name:
        warnings.append(
            f"{run_dir} was trained on suite {trained!r}, not on {suite.name!r}: its answers for this suite's "
            f"actions and scenes are untested (train on {suite.name!r} data, or pass --suite {trained})"
        )
    if suite.simulator in SIMULATOR_NAMES:
        stale = simulator_mismatch(run_dir, simulator_version(suite.simulator))
        if stale:
            warnings.append(stale)
    return warnings


def _suite(args):
    """The --suite, loaded and validated (a bad file stops with its key and the fix)."""
    from conditionnet.cli import CLIError
    from conditionnet.suites import SuiteError, load_suite

    try:
        return load_suite(args.suite)
    except (SuiteError, FileNotFoundError) as exc:
        raise CLIError(f"--suite: {exc}") from None


def _scenario_list(value: str, suite) -> list[str]:
    from conditionnet.cli import CLIError
    from conditionnet.monitor.scenarios import scenario_names

    known = scenario_names(suite)
    names = list(known) if value == "all" else [v.strip() for v in value.split(",") if v.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise CLIError(
            f"--scenario: unknown {unknown or value!r} in suite {suite.name!r}; choose from "
            f"{', '.join(known) or '(none: the suite has no scenarios)'} or 'all'"
        )
    return names


def _monitor(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.fileio import write_text_atomic
    from conditionnet.monitor.monitor import MonitorConfig
    from conditionnet.monitor.runner import run_scenario, run_scenarios, run_seeds
    from conditionnet.monitor.scenarios import suite_scenarios
    from conditionnet.monitor.summary import pass_rate_markdown, summary_markdown

    suite = _suite(args)
    if args.list:
        for name, spec in suite_scenarios(suite).items():
            print(f"{name:18s} {spec.description}")
            print(f"{'':18s} expects {list(spec.expected.anomalies) or 'no anomaly'} -> {spec.expected.task_result}")
        return 0
    if args.tree:
        from conditionnet.monitor.bt import render_tree, suite_tree

        out = render_tree(suite_tree(suite), args.out)
        print(out["text"])
        print(f"\nwritten: {', '.join(v for k, v in out.items() if k not in ('text',) and not k.endswith('error'))}")
        return 0
    if not args.oracle and not args.run:
        raise CLIError("give --run RUN_DIR (a trained model) or --oracle (labels measured from the sim)")
    if args.run and not Path(args.run).is_dir():
        raise CLIError(f"--run {args.run}: no such directory; train one with `conditionnet train` or use --oracle")
    if args.run and not args.oracle:
        for warning in run_warnings(args.run, suite):
            print(f"warning: {warning}", file=sys.stderr)
    check_alarm_arguments(args)
    from conditionnet.sim.simulators import SIMULATOR_NAMES

    if suite.simulator not in SIMULATOR_NAMES:
        raise CLIError(
            f"--suite {args.suite}: {suite.name!r} has no simulator to run scenarios on; --tree and --list work "
            "on it, and a robot runs it through conditionnet.monitor.LiveMonitor (docs/suites.md)"
        )
    names = _scenario_list(args.scenario, suite)
    seeds = _seed_list(args.seed)
    if args.rerun:
        check_rerun(args.rerun)
    if not args.oracle:
        apply_threads(args)
    latency = None if args.latency_ms is None else args.latency_ms / 1e3
    if latency is None and args.oracle:
        latency = 0.0
    cfg = MonitorConfig(
        window=args.window,
        windows=_calibrated_windows(args) if args.alarm == "calibrated" else None,
        max_ticks=args.max_ticks,
        latency_s=latency,
        threaded=args.realtime,
        pace=args.realtime,
        skip_unread=not args.evaluate_all,
        min_confidence=args.min_confidence,
    )
    kwargs = dict(
        config=cfg,
        image_size=(args.image_size, args.image_size),
        camera=args.camera,
        video=not args.no_video,
        progress=True,
        renderer=args.renderer,
        precision=args.precision,
        suite=suite,
        rerun=args.rerun,
    )
    run_dir = None if args.oracle else args.run
    if (args.texts or args.text_normaliser is not None) and not args.oracle:
        kwargs["source"] = _model_source(args)
    if len(seeds) > 1:
        results = run_seeds(run_dir, names, Path(args.out), seeds, oracle=args.oracle, **kwargs)
    elif len(names) == 1:
        res = run_scenario(run_dir, names[0], Path(args.out), oracle=args.oracle, seed=seeds[0], **kwargs)
        results = [res]
        write_text_atomic(Path(args.out, "summary.md"), summary_markdown(results))
    else:
        results = run_scenarios(run_dir, names, Path(args.out), oracle=args.oracle, seed=seeds[0], **kwargs)
    for r in results:
        print(json.dumps(r.row()))
    print()
    print(summary_markdown(results) if len(seeds) == 1 else pass_rate_markdown(results), end="")
    for r in results:
        for problem in r.problems:
            print(f"[{r.scenario}] {problem}")
    recordings = [r.files["rerun"] for r in results if "rerun" in r.files]
    if recordings:
        print(f"rerun recordings (open with `rerun FILE.rrd`): {', '.join(recordings)}")
    print(f"outputs in {args.out}")
    return 0 if all(r.passed for r in results) else 1
