"""`conditionnet experiments`: train and evaluate every row of the paper's Tables I-III."""

from __future__ import annotations

import argparse

from conditionnet.scripts import add_threads_argument, apply_threads


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "experiments",
        help="baselines, ablations and the paper's tables (resumable, row by row)",
        description=(
            "Train and evaluate every row (CLIP+MLP, DINO+MLP, FINO-Net, TP-VQA, ConditionNET and its ablations, "
            "the paraphrase study) for each seed; writes OUT/tables.md, OUT/f1.png, OUT/results.json and a "
            "size/latency table. Finished runs (OUT/runs/<row>/seed<k>/metrics.json) are skipped on re-run."
        ),
    )
    p.add_argument("--data", required=True, help="dataset directory (conditionnet format, with split.json)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--seeds", type=int, default=None, help="seeds per trained row (default: config, 3)")
    p.add_argument("--config", default=None, help="experiments YAML (e.g. configs/experiments/default.yaml)")
    p.add_argument("--rows", default=None, help="comma-separated row names to run (default: all)")
    p.add_argument("--clip-path", default=None, help="local CLIP directory for CLIP+MLP")
    p.add_argument("--vqa-path", default=None, help="local transformers VQA directory (ViLT/BLIP) for TP-VQA")
    p.add_argument("--no-latency", action="store_true", help="skip the size/latency measurement")
    add_threads_argument(p)
    p.add_argument("--tables-only", action="store_true", help="only rewrite tables.md / f1.png from finished runs")
    p.add_argument(
        "--train-override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="`conditionnet train` override for every ConditionNET-trainer row (repeatable)",
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from pathlib import Path

    from conditionnet.cli import CLIError
    from conditionnet.experiments.config import ExperimentConfigError, load_experiment_config

    overrides = {}
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    if args.clip_path:
        overrides["clip_path"] = args.clip_path
    if args.vqa_path:
        overrides["vqa_path"] = args.vqa_path
    try:
        cfg = load_experiment_config(args.config, overrides)
    except ExperimentConfigError as exc:
        raise CLIError(str(exc)) from None
    if args.train_override:
        cfg.train_overrides = [*cfg.train_overrides, *args.train_override]
    if args.no_latency:
        cfg.latency.enabled = False
    threads = apply_threads(args)
    cfg.latency.threads = threads
    # every trained row uses the same threads (0 in the experiment's own overrides keeps the rule)
    cfg.train_overrides = [*cfg.train_overrides, f"num_threads={args.threads}"] if args.threads else cfg.train_overrides
    if not (Path(args.data) / "dataset.json").exists():
        raise CLIError(
            f"--data {args.data}: no dataset.json; create one with `conditionnet sim generate` "
            "or `conditionnet data import`"
        )
    only = [r.strip() for r in args.rows.split(",") if r.strip()] if args.rows else None
    out = Path(args.out)
    if args.tables_only:
        from conditionnet.experiments.tables import collect_results, write_outputs

        latency = None
        if (out / "latency.json").exists():
            import json

            latency = json.loads((out / "latency.json").read_text())
        write_outputs(out, collect_results(out, cfg), latency, cfg, data_dir=args.data)
    else:
        from conditionnet.experiments.runner import run_experiments

        try:
            run_experiments(args.data, out, cfg, only=only)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    print(f"wrote {out / 'tables.md'}")
    return 0
