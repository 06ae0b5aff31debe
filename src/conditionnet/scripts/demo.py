"""`conditionnet demo`: the system working end to end on the simulated bartending robot, timed, in one report.

Default (the shipped model, `pretrained:bartending`): simulate a small fresh validation set with a seed the
model never saw → cache its features at the model's input size → evaluate the model on it → run every
monitoring scenario on two scenes (plus one overlay video) → `OUT/report.md`.

`--train` adds today's from-scratch path beside it: simulate the quick preset, train ConditionNET on it
with the paper's defaults, and score that model on the same fresh episodes and scenes, so the report puts
the two side by side. Each stage calls the same code as its own command, and re-running the demo resumes
(simulation and training continue where they stopped).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

from conditionnet.scripts import add_threads_argument, apply_threads, run_spec

SHIPPED = "pretrained:bartending"
# The shipped model was trained on paper-preset data generated with --seed 0 (its card); the demo's
# validation episodes and the from-scratch model's training data use other seeds.
VALIDATION_SEED = 1
TRAIN_SEED = 0
# monitoring scene seeds from the held-out range 100-149 (docs/results.md): no rule or setting was tuned on them
DEMO_SCENES = "100-101"
VIDEO_SCENARIO = "push_spill"


@dataclass
class Model:
    label: str  # folder under OUT and column title
    title: str
    run: Path  # run directory
    spec: str  # what --run was given (pretrained:NAME or a path)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="show the system working: evaluate the shipped model on fresh sim data and monitor the robot",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default="demo_out", help="output directory (default: demo_out)")
    p.add_argument("--run", default=SHIPPED, help=f"model to show (default {SHIPPED}; or a run directory)")
    p.add_argument(
        "--train", action="store_true", help="also train the quick-preset model from scratch and report both"
    )
    p.add_argument(
        "--episodes", type=int, default=None, help="fresh validation episodes to simulate (default: quick preset, 36)"
    )
    p.add_argument(
        "--train-episodes", type=int, default=None, help="with --train: demonstrations to train on (default: quick)"
    )
    p.add_argument("--workers", type=int, default=2, help="simulation processes (default 2)")
    p.add_argument("--scenarios", default="all", help="monitoring scenarios, comma-separated (default: all six)")
    p.add_argument("--scenes", default=DEMO_SCENES, help=f"monitoring scene seeds (default {DEMO_SCENES})")
    add_threads_argument(p)  # passed on to every stage
    p.add_argument("train_overrides", nargs="*", metavar="key=value", help="with --train: training config overrides")
    p.set_defaults(func=_demo)


def _stage(name: str, stages: list[tuple[str, float, str]], fn) -> None:
    print(f"[demo] ── {name} ──", flush=True)
    t0 = time.perf_counter()
    note = fn() or ""
    seconds = time.perf_counter() - t0
    stages.append((name, seconds, note))
    print(f"[demo] {name}: {seconds:.1f} s {note}", flush=True)


def _call(argv: list[str]) -> None:
    from conditionnet.cli import CLIError, main

    rc = main(argv)
    if rc:
        raise CLIError(f"demo stage `conditionnet {' '.join(argv)}` failed (exit {rc})")


def _simulate(out: Path, data: Path, episodes: int | None, seed: int, workers: int) -> None:
    from conditionnet.cli import CLIError

    size = ["--episodes", str(episodes)] if episodes else ["--preset", "quick"]
    try:
        _call(["sim", "generate", *size, "--seed", str(seed), "--workers", str(workers), "--out", str(data)])
    except CLIError as exc:
        # the usual cause: OUT was made by an older version (another simulator version or other settings)
        raise CLIError(
            f"{exc}. If the errors above say the data was made differently (another "
            f"simulator version or other settings), start afresh: delete {out} or pass --out NEW_DIR"
        ) from exc
    _call(["data", "validate", "--no-frames", str(data)])


def _image_size(run: Path) -> int:
    from conditionnet.runs import load_run

    return int(load_run(run).config.features.image_size)


def _demo(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError

    apply_threads(args)  # checks the value before anything is written; each stage sets it again
    if args.train_overrides and not args.train:
        raise CLIError(f"training overrides {args.train_overrides} need --train (the shipped model is not retrained)")
    try:
        shown = Model("shipped" if args.run == SHIPPED else "model", args.run, run_spec(args.run), args.run)
    except argparse.ArgumentTypeError as exc:
        raise CLIError(f"--run: {exc}") from None
    threads = ["--threads", str(args.threads)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = out / "data"
    scenarios = "all" if args.scenarios == "all" else ",".join(s.strip() for s in args.scenarios.split(","))
    stages: list[tuple[str, float, str]] = []
    models = [shown]

    _stage("simulate", stages, lambda: _simulate(out, data, args.episodes, VALIDATION_SEED, args.workers))
    if args.train:
        trained = Model("trained", "quick preset, trained here", out / "train" / "run", str(out / "train" / "run"))
        models.append(trained)
        _train_stages(args, out, trained.run, threads, stages)
    for m in models:
        _score_stages(m, data, out, scenarios, args.scenes, threads, stages)
    total = sum(s for _, s, _ in stages)
    report = write_report(out, data, models, stages, total)
    print(f"[demo] total {total / 60:.1f} min; report: {report}")
    return 0


def _train_stages(args, out: Path, run: Path, threads: list[str], stages) -> None:
    train_data = out / "train" / "data"

    def train():
        if (run / "model.safetensors").exists() and not args.train_overrides:
            return "(already trained: skipped)"
        resume = ["--resume"] if (run / "checkpoints").exists() else []
        _call(["train", "--data", str(train_data), "--out", str(run), *resume, *threads, *args.train_overrides])
        return ""

    _stage(
        "trained: simulate", stages, lambda: _simulate(out, train_data, args.train_episodes, TRAIN_SEED, args.workers)
    )
    _stage("trained: features", stages, lambda: _call(["features", str(train_data), *threads]))
    _stage("trained: train", stages, train)


def _score_stages(m: Model, data: Path, out: Path, scenarios: str, scenes: str, threads: list[str], stages) -> None:
    from conditionnet.cli import CLIError, main

    folder = out / m.label

    def features():
        _call(["features", str(data), "--image-size", str(_image_size(m.run)), *threads])

    def evaluate():
        _call(["evaluate", "--run", m.spec, "--data", str(data), "--out", str(folder / "eval"), *threads])

    def monitor(argv: list[str]) -> str:
        # Exit 1 means a scenario ended differently from its expected outcome: a result for the report,
        # not a failure of the demo. Errors exit 2.
        rc = main(["monitor", "--run", m.spec, *argv, *threads])
        if rc not in (0, 1):
            raise CLIError(f"demo stage `conditionnet monitor {' '.join(argv)}` failed (exit {rc})")
        return "" if rc == 0 else "(some runs differ from their expected outcome: see the table)"

    seeds = ["--scenario", scenarios, "--seed", scenes, "--no-video", "--out", str(folder / "monitor")]
    video = ["--scenario", VIDEO_SCENARIO, "--seed", scenes.split("-")[0].split(",")[0], "--out", str(folder / "video")]
    _stage(f"{m.label}: features", stages, features)
    _stage(f"{m.label}: evaluate", stages, evaluate)
    _stage(f"{m.label}: monitor", stages, lambda: monitor(seeds))
    _stage(f"{m.label}: video", stages, lambda: monitor(video))


def _num(value) -> str:
    """A metric cell; n/a where there was nothing to score (e.g. a validation split with no episodes)."""
    return "n/a" if value is None or value != value else f"{value:.3f}"


def _read_json(path: Path):
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def _metrics_table(out: Path, models: list[Model]) -> list[str]:
    lines = ["| task | metric | " + " | ".join(m.title for m in models) + " |", "|---|---|" + "---:|" * len(models)]
    evals = [_read_json(out / m.label / "eval" / "metrics.json") or {} for m in models]
    for key, title in (("anomaly_detection", "anomaly detection"), ("condition_learning", "condition learning")):
        for metric in ("accuracy", "precision", "recall", "f1"):
            cells = " | ".join(_num(e.get(key, {}).get(metric)) for e in evals)
            lines.append(f"| {title} | {metric} | {cells} |")
    supports = " | ".join(str(e.get("anomaly_detection", {}).get("support", "n/a")) for e in evals)
    lines.append(f"| anomaly detection | support (segment × camera) | {supports} |")
    return lines


def _pass_table(out: Path, models: list[Model]) -> list[str]:
    """Scenario × model: runs that reached their expected outcome, out of the scenes run."""
    rows = {m.label: _read_json(out / m.label / "monitor" / "summary.json") or [] for m in models}
    names = list(dict.fromkeys(r["scenario"] for rs in rows.values() for r in rs))
    lines = ["| scenario | " + " | ".join(m.title for m in models) + " |", "|---|" + "---:|" * len(models)]
    for name in names:
        cells = []
        for m in models:
            rs = [r for r in rows[m.label] if r["scenario"] == name]
            cells.append(f"{sum(bool(r['passed']) for r in rs)}/{len(rs)}" if rs else "n/a")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    totals = [f"**{sum(bool(r['passed']) for r in rows[m.label])}/{len(rows[m.label])}**" for m in models]
    return [*lines, "| **all** | " + " | ".join(totals) + " |"]


def write_report(out: Path, data: Path, models: list[Model], stages, total: float) -> Path:
    """Collect the stages' outputs into OUT/report.md (links are relative to OUT)."""
    from conditionnet.fileio import write_text_atomic
    from conditionnet.hardware import cpu_info
    from conditionnet.precision import choose_precision

    def rel(p: Path) -> str:
        return str(Path(p).relative_to(out))

    cpu = cpu_info()
    choice = choose_precision("auto", "cpu", cpu=cpu)
    lines = [
        "# conditionnet demo report",
        "",
        f"Machine: {cpu.describe()}. Precision policy: auto -> {choice.precision} ({choice.reason}).",
        "",
        "Models: " + "; ".join(f"**{m.title}** (`{m.spec}`)" for m in models) + ".",
        "",
        "## Stages",
        "",
        "| stage | seconds | note |",
        "|---|---:|---|",
        *[f"| {n} | {s:.1f} | {note} |" for n, s, note in stages],
        f"| **total** | **{total:.1f}** | |",
        "",
        "## Fresh validation episodes",
        "",
        f"`{rel(data)}`: simulated with seed {VALIDATION_SEED}, which no model here was trained on "
        f"(`conditionnet data info {data}`). Canonical action text, every episode scored.",
        "",
    ]
    if (data / "preview.png").exists():
        lines += [f"![contact sheet]({rel(data / 'preview.png')})", ""]
    lines += [*_metrics_table(out, models), ""]
    for m in models:
        ev = out / m.label / "eval"
        if (ev / "report.md").exists():
            lines.append(f"{m.title}: [full evaluation]({rel(ev / 'report.md')})")
            timelines = sorted((ev / "timelines").glob("*.png"))[:2]
            lines += [""] + [f"![{m.label} timeline]({rel(p)})" for p in timelines] + [""]
    lines += ["## Execution monitoring on the simulated robot", "", *_pass_table(out, models), ""]
    for m in models:
        lines += _monitor_section(out, m, rel)
    return write_text_atomic(out / "report.md", "\n".join(lines) + "\n")


def _monitor_section(out: Path, m: Model, rel) -> list[str]:
    folder = out / m.label
    lines = [f"### {m.title}", ""]
    if (folder / "monitor" / "pass_rate.md").exists():
        lines += [(folder / "monitor" / "pass_rate.md").read_text(encoding="utf-8").strip(), ""]
    seed_dirs = sorted((folder / "monitor").glob("seed-*"))
    if seed_dirs:
        pngs = sorted(seed_dirs[0].glob("*/timeline.png"))
        lines += [f"Timelines ({seed_dirs[0].name}): " + ", ".join(f"[{p.parent.name}]({rel(p)})" for p in pngs), ""]
    for video in sorted((folder / "video").glob("*.mp4")):
        lines += [f"Overlay video ({VIDEO_SCENARIO}): [{rel(video)}]({rel(video)})", ""]
    if (folder / "video" / "timeline.png").exists():
        lines += [f"![{VIDEO_SCENARIO} timeline]({rel(folder / 'video' / 'timeline.png')})", ""]
    return lines
