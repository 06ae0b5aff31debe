"""`conditionnet demo`: the main job end to end, each stage timed, into one report.

Stages: generate the quick simulated dataset → cache frozen features → train ConditionNET with the
paper's defaults → evaluate on the validation split → run the nominal and the spill scenarios on the
simulated robot under monitoring → write `OUT/report.md`. Each stage calls the same code as its own
command, and re-running the demo resumes (finished stages are skipped).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from conditionnet.scripts import add_threads_argument, apply_threads

DEMO_SCENARIOS = ("nominal", "push_spill")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="run the end-to-end demo (sim data, train, evaluate, monitor) and write a report"
    )
    p.add_argument("--out", default="demo_out", help="output directory (default: demo_out)")
    p.add_argument("--episodes", type=int, default=None, help="demonstrations to simulate (default: the quick preset)")
    p.add_argument("--workers", type=int, default=2, help="simulation processes (default 2)")
    p.add_argument(
        "--scenarios",
        default=",".join(DEMO_SCENARIOS),
        help=f"monitoring scenarios (default {','.join(DEMO_SCENARIOS)})",
    )
    add_threads_argument(p)  # passed on to every stage
    p.add_argument(
        "train_overrides", nargs="*", metavar="key=value", help="training config overrides, e.g. optim.epochs=10"
    )
    p.set_defaults(func=_demo)


def _stage(name: str, stages: list[tuple[str, float, str]], fn) -> None:
    print(f"[demo] ── {name} ──", flush=True)
    t0 = time.perf_counter()
    note = fn() or ""
    seconds = time.perf_counter() - t0
    stages.append((name, seconds, note))
    print(f"[demo] {name}: {seconds:.1f} s {note}", flush=True)


def _demo(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError, main

    apply_threads(args)  # checks the value before anything is written; each stage sets it again
    threads = ["--threads", str(args.threads)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data, run, monitor_dir = out / "data", out / "run", out / "monitor"
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    stages: list[tuple[str, float, str]] = []

    def call(argv: list[str]) -> None:
        rc = main(argv)
        if rc:
            raise CLIError(f"demo stage `conditionnet {' '.join(argv)}` failed (exit {rc})")

    def simulate():
        size = ["--episodes", str(args.episodes)] if args.episodes else ["--preset", "quick"]
        try:
            call(["sim", "generate", *size, "--seed", "0", "--workers", str(args.workers), "--out", str(data)])
        except CLIError as exc:
            # the usual cause: OUT was made by an older version, and its model was trained on that data too
            raise CLIError(
                f"{exc}. If the errors above say the data was made differently (another "
                f"simulator version or other settings), start afresh: delete {out} or pass --out NEW_DIR"
            ) from exc
        call(["data", "validate", "--no-frames", str(data)])

    def features():
        call(["features", str(data), *threads])

    def train():
        if (run / "model.safetensors").exists() and not args.train_overrides:
            return "(already trained: skipped)"
        resume = ["--resume"] if (run / "checkpoints").exists() else []
        call(["train", "--data", str(data), "--out", str(run), *resume, *threads, *args.train_overrides])
        return ""

    def evaluate():
        call(["evaluate", "--run", str(run), *threads])

    def monitor():
        # Exit 1 means a scenario ended differently from its expected outcome: a result for the report
        # (a small demo model does miss anomalies), not a failure of the demo. Errors exit 2.
        argv = ["monitor", "--run", str(run), "--scenario", ",".join(scenarios), "--out", str(monitor_dir), *threads]
        rc = main(argv)
        if rc not in (0, 1):
            raise CLIError(f"demo stage `conditionnet {' '.join(argv)}` failed (exit {rc})")
        return "" if rc == 0 else "(some scenarios differ from their expected outcome: see the table)"

    t_all = time.perf_counter()
    for name, fn in (
        ("simulate", simulate),
        ("features", features),
        ("train", train),
        ("evaluate", evaluate),
        ("monitor", monitor),
    ):
        _stage(name, stages, fn)
    total = time.perf_counter() - t_all
    report = write_report(out, data, run, monitor_dir, scenarios, stages, total)
    print(f"[demo] total {total / 60:.1f} min; report: {report}")
    return 0


def _num(value) -> str:
    """A metric cell; n/a where there was nothing to score (e.g. a validation split with no episodes)."""
    return "n/a" if value is None or value != value else f"{value:.3f}"


def write_report(out: Path, data: Path, run: Path, monitor_dir: Path, scenarios, stages, total: float) -> Path:
    """Collect the stages' outputs into OUT/report.md (links are relative to OUT)."""

    def rel(p: Path) -> str:
        return str(Path(p).relative_to(out))

    from conditionnet.hardware import cpu_info
    from conditionnet.precision import choose_precision

    cpu = cpu_info()
    choice = choose_precision("auto", "cpu", cpu=cpu)
    lines = [
        "# conditionnet demo report",
        "",
        f"Machine: {cpu.describe()}. Precision policy: auto -> {choice.precision} ({choice.reason}).",
        "",
    ]
    lines += ["## Stages", "", "| stage | seconds | note |", "|---|---:|---|"]
    lines += [f"| {n} | {s:.1f} | {note} |" for n, s, note in stages]
    lines += [f"| **total** | **{total:.1f}** | |", ""]

    preview = data / "preview.png"
    lines += ["## Simulated data", "", f"Dataset: `{rel(data)}` (`conditionnet data info {data}`).", ""]
    if preview.exists():
        lines += [f"![contact sheet]({rel(preview)})", ""]

    metrics_path = run / "eval" / "metrics.json"
    lines += ["## Evaluation (validation split, canonical action text)", ""]
    if metrics_path.exists():
        m = json.loads(metrics_path.read_text())
        lines += ["| task | accuracy | precision | recall | F1 |", "|---|---:|---:|---:|---:|"]
        for key, title in (("anomaly_detection", "anomaly detection"), ("condition_learning", "condition learning")):
            t = m[key]
            cells = " | ".join(_num(t.get(k)) for k in ("accuracy", "precision", "recall", "f1"))
            lines.append(f"| {title} | {cells} |")
        lines += ["", f"Full report: [{rel(run / 'eval' / 'report.md')}]({rel(run / 'eval' / 'report.md')})", ""]
        for png in ("confusion_condition.png", "confusion_anomaly.png"):
            if (run / "eval" / png).exists():
                lines.append(f"![{png}]({rel(run / 'eval' / png)})")
        timelines = sorted((run / "eval" / "timelines").glob("*.png"))[:2]
        lines += [""] + [f"![timeline]({rel(p)})" for p in timelines] + [""]

    lines += ["## Execution monitoring on the simulated robot", ""]
    summary = monitor_dir / "summary.md"
    if summary.exists():
        lines += [summary.read_text().strip(), ""]
    for name in scenarios:
        # `conditionnet monitor` writes one scenario straight into its --out, several into --out/<name>/
        folder = monitor_dir if len(scenarios) == 1 else monitor_dir / name
        lines += [f"### {name}", ""]
        if (folder / "timeline.png").exists():
            lines.append(f"![{name} timeline]({rel(folder / 'timeline.png')})")
        for video in sorted(folder.glob("*.mp4")):
            lines.append(f"Video: [{rel(video)}]({rel(video)})")
        if (folder / "events.jsonl").exists():
            lines.append(f"Events: [{rel(folder / 'events.jsonl')}]({rel(folder / 'events.jsonl')})")
        lines.append("")
    from conditionnet.fileio import write_text_atomic

    return write_text_atomic(out / "report.md", "\n".join(lines) + "\n")
