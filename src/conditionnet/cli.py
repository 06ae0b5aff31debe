"""The `conditionnet` command line: one subcommand per concern, each defined in `conditionnet.scripts`.

Each script module exposes `register(subparsers)` and imports its heavy dependencies (torch, pybullet)
only inside its handlers, so `conditionnet --help` stays fast and the simulator stays usable without torch.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# (module under conditionnet.scripts) — order is the order shown by --help.
SCRIPT_MODULES = (
    "data",
    "features",
    "sim",
    "train",
    "evaluate",
    "calibrate",
    "predict",
    "info",
    "monitor",
    "serve",
    "review",
    "experiments",
    "demo",
    "ship",
)


class CLIError(Exception):
    """A user-facing error: printed without a traceback, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="conditionnet",
        description="Learn action preconditions/effects from images and monitor robot execution.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SCRIPT_MODULES:
        importlib.import_module(f"conditionnet.scripts.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from conditionnet.features.loading import FeatureSettingsError
    from conditionnet.hardware import configure_openmp

    configure_openmp()  # before anything loads torch: idle OpenMP threads sleep instead of spinning
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, FeatureSettingsError) as exc:
        # a missing file, or a run's settings that do not fit its encoders: the message names the file and fix
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    # `python -m conditionnet.cli` (torchrun, accelerate) runs this file as __main__, a module apart from the
    # conditionnet.cli the scripts raise CLIError from; the imported main catches their errors.
    from conditionnet.cli import main as _main

    sys.exit(_main())
