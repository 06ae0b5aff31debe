"""`conditionnet train --data DIR --out RUN_DIR [--config FILE] [--resume] [key=value ...]`."""

from __future__ import annotations

import argparse

from conditionnet.precision import PRECISIONS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train ConditionNET (or a registered baseline) on a dataset's cached features",
        description="Train on DIR's training split; writes RUN_DIR/model.safetensors, config.yaml, split.json, "
        "logs/ and resumable checkpoints/. Overrides are dotted keys of the typed config, e.g. "
        "optim.lr=1e-3 model.use_consistency_loss=false data.batch_size=16. "
        "Data-parallel: `accelerate launch --multi_gpu --num_processes 2 -m conditionnet.cli train ...` or `torchrun --nproc-per-node 2 -m conditionnet.cli train ...`.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", required=True, help="dataset directory (with its feature cache)")
    p.add_argument("--out", required=True, help="run directory to create (or continue with --resume)")
    p.add_argument("--config", default=None, help="YAML config (e.g. configs/train_default.yaml); defaults otherwise")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch intra-op threads (same as num_threads=N; default: the config's, 0 = one per physical core)",
    )
    p.add_argument(
        "--precision",
        default=None,
        choices=PRECISIONS,
        help="training precision (same as amp=P; default: the config's, auto = bf16 only where native)",
    )
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    p.set_defaults(func=run)


def run(args) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.runs.config import ConfigError, load_config
    from conditionnet.training.loop import TrainingError, train

    try:
        extra = ([f"num_threads={args.threads}"] if args.threads is not None else []) + (
            [f"amp={args.precision}"] if args.precision else []
        )
        cfg = load_config(args.config, [*args.overrides, *extra])
        result = train(cfg, args.data, args.out, resume=args.resume)
    except (ConfigError, TrainingError) as exc:
        raise CLIError(str(exc)) from None
    import os

    if int(os.environ.get("RANK", "0")) != 0:
        return 0  # one summary line per run, from rank 0
    state = (
        "finished"
        if result.finished
        else f"stopped at step {result.global_step}/{result.total_steps} (continue with --resume)"
    )
    print(f"{result.run_dir}: {state}; {result.triplets_per_second:.1f} triplets/s; {result.wall_seconds:.0f} s")
    return 0
