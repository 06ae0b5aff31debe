"""One module per `conditionnet` subcommand; each exposes `register(subparsers)`.

The options every computing command shares (threads, precision) are defined here once, so they read and
behave the same everywhere.
"""

from __future__ import annotations

PRECISION_HELP = (
    "compute precision: auto (default) = bf16 only where the CPU computes it natively (AVX512-BF16, "
    "AMX), else fp32; fp32 / bf16 force one (docs/performance.md)"
)


def add_threads_argument(p) -> None:
    p.add_argument(
        "--threads",
        type=int,
        default=0,
        help="torch intra-op threads (default 0: one per physical core; 1 helps when sharing a busy CPU)",
    )


RUN_HELP = (
    "trained run directory (from `conditionnet train`), or pretrained:NAME for a shipped model (pretrained:bartending)"
)


def run_spec(value: str):
    """argparse type for --run: a run directory, or `pretrained:NAME` resolved to the shipped model's folder."""
    import argparse

    from conditionnet.pretrained import PretrainedError, resolve_run

    try:
        return resolve_run(value)
    except PretrainedError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_run_argument(p, required: bool = True, help: str = RUN_HELP) -> None:
    """The --run option of every command that reads a trained model (one spelling, pretrained:NAME included)."""
    p.add_argument("--run", type=run_spec, required=required, help=help)


def add_precision_argument(p, *aliases: str) -> None:
    from conditionnet.precision import PRECISIONS

    p.add_argument("--precision", *aliases, dest="precision", choices=PRECISIONS, default="auto", help=PRECISION_HELP)


def apply_threads(args) -> int:
    """Set torch's intra-op threads from ``args.threads`` (0: the physical-core rule); returns the count."""
    from conditionnet.cli import CLIError
    from conditionnet.hardware import configure_threads

    if args.threads < 0:
        raise CLIError(f"--threads must be >= 0 (0: one per physical core), got {args.threads}")
    return configure_threads(args.threads)
