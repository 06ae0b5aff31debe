"""`conditionnet data import --format FORMAT SRC --out DIR [--segments FILE] [--fps N]`.

`conditionnet.scripts.data` calls `add_import_parser(data_subparsers)`.
"""

from __future__ import annotations

import argparse


def add_import_parser(data_subparsers) -> argparse.ArgumentParser:
    from .api import FORMATS
    from .common import ENCODER_SIZE

    p = data_subparsers.add_parser(
        "import",
        help="import real recordings (FAILURE, INVERSE_TAS, REASSEMBLE, LeRobot, a folder) as a dataset",
        description="Import robot recordings into a conditionnet dataset. Layouts and the segments CSV: "
                    "docs/import.md. Frames are scaled (shorter side to --size) and centre-cropped square.",
    )
    p.add_argument("src", help="source folder (REASSEMBLE: an .h5 file or a folder of them)")
    p.add_argument("--format", required=True, choices=FORMATS, help="source layout")
    p.add_argument("--out", required=True, help="dataset directory to write (an existing one is resumed)")
    p.add_argument("--segments", help="segments CSV: action text, phase boundaries, success (docs/import.md)")
    p.add_argument("--fps", type=float, help="frame rate of the dataset; higher-rate sources are subsampled")
    p.add_argument("--cameras", help="comma-separated cameras to import (default: those every episode has)")
    p.add_argument("--size", type=int, default=ENCODER_SIZE, help="square frame size (default: %(default)s)")
    p.add_argument("--video", choices=("mp4", "png"), default="mp4", help="frame storage (default: %(default)s)")
    p.add_argument("--suite", help="suite name written to dataset.json (default: the format name)")
    p.add_argument("--level", choices=("low", "high", "both"), default="low",
                   help="reassemble: which segments become actions (default: %(default)s = low-level skills)")
    p.add_argument("--background", help="tas: comma-separated labels that are not actions "
                                        "(default: no_action,background,idle,none,sil,null,bg)")
    p.add_argument("--keep-going", action="store_true",
                   help="skip (and report) an episode with bad frames instead of stopping")
    p.add_argument("--seed", type=int, default=0, help="seed of the train/val split written after importing")
    p.set_defaults(func=run_import_command)
    return p


def run_import_command(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.datasets import DatasetFormatError

    from .api import import_dataset
    from .common import REPORT_FILE, ImportInputError

    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    try:
        report = import_dataset(
            args.format, args.src, args.out, segments=args.segments, fps=args.fps, cameras=split(args.cameras),
            size=args.size, video=args.video, suite=args.suite, keep_going=args.keep_going, level=args.level,
            background=split(args.background), split_seed=args.seed,
        )
    except (ImportInputError, DatasetFormatError) as exc:
        raise CLIError(str(exc)) from None
    print(report.summary())
    print(f"report: {args.out}/{REPORT_FILE}; check with `conditionnet data validate {args.out}`")
    return 0
