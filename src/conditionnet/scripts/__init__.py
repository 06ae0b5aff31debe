"""One module per `conditionnet` subcommand; each exposes `register(subparsers)`.

The options every computing command shares (threads, precision, the run and how it reads action text) are
defined here once, so they read and behave the same everywhere.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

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


TEXT_NORMALISER_HELP = (
    "read the action text through this text normaliser folder (`conditionnet data adapt-text --objective "
    "canonical`) in place of the run's features.text_normaliser, snapped as its features.text_snap says; none: "
    "with the bare text encoder, no normaliser and no snapping (default: as the run says)"
)


def text_normaliser_spec(value: str) -> str:
    """argparse type for --text-normaliser: a folder, or "" for `none` (the bare encoder)."""
    return "" if value.strip().lower() in ("", "none") else value


def add_text_normaliser_argument(p) -> None:
    """The --text-normaliser option of every command that reads a trained model's action text; the command
    passes ``args.text_normaliser`` to where it loads the run (None: the run's own setting)."""
    p.add_argument(
        "--text-normaliser", type=text_normaliser_spec, default=None, metavar="DIR|none", help=TEXT_NORMALISER_HELP
    )


@contextlib.contextmanager
def text_normaliser_errors(args):
    """Around loading a run with ``args.text_normaliser``: a --text-normaliser DIR that cannot serve the run
    stops as a CLIError naming the option, the file and the fix."""
    from conditionnet.cli import CLIError
    from conditionnet.encoders.text import TextNormaliserError

    try:
        yield
    except TextNormaliserError as exc:
        if not args.text_normaliser:  # the run's own normaliser: its message names the setting
            raise
        setting = f"features.text_normaliser={Path(args.text_normaliser).expanduser()}: "
        raise CLIError(f"--text-normaliser {args.text_normaliser}: {str(exc).removeprefix(setting)}") from None


def load_predictor(args):
    """The Predictor of --run at --precision, reading action text as --text-normaliser says (a normaliser given
    is read now, so a folder that cannot serve the run stops before any frame)."""
    from conditionnet.cli import CLIError
    from conditionnet.prediction import Predictor
    from conditionnet.runs import RunError

    try:
        with text_normaliser_errors(args):
            return Predictor.from_run(args.run, amp=args.precision, text_normaliser=args.text_normaliser)
    except RunError as exc:
        raise CLIError(str(exc)) from None
