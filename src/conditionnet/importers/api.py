"""`import_dataset`: plan with the format's module, then check and write with `writing.run_import`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from .errors import ImportInputError
from .frames import ENCODER_SIZE
from .report import ImportReport
from .writing import ImportOptions, run_import

FORMATS = ("failure", "tas", "reassemble", "lerobot", "folder")


def import_dataset(
    fmt: str,
    src: str | os.PathLike,
    out: str | os.PathLike,
    segments: str | os.PathLike | None = None,
    fps: float | None = None,
    cameras: Sequence[str] | None = None,
    size: int = ENCODER_SIZE,
    video: str = "mp4",
    suite: str | None = None,
    keep_going: bool = False,
    level: str = "low",
    background: Sequence[str] | None = None,
    split_seed: int = 0,
) -> ImportReport:
    """Import `src` (in layout `fmt`) into the conditionnet dataset `out`; returns the import report.

    Raises ImportInputError (file, line, fix) on bad input; episodes written before the error are complete,
    nothing of the failing one is left, and re-running resumes.
    """
    src, out = Path(src), Path(out)
    seg = Path(segments) if segments else None
    if fmt not in FORMATS:
        raise ImportInputError(src, f"format {fmt!r} unknown", f"use one of {', '.join(FORMATS)}")
    if not src.exists():
        raise ImportInputError(src, "not found", "pass the folder (or .h5 file) to import")
    if seg is not None and not seg.is_file():
        raise ImportInputError(seg, "segments CSV not found", "pass an existing file to --segments")
    if size < 14:
        raise ImportInputError(src, f"--size {size} is too small", "use the encoder size, 224")
    report = ImportReport(format=fmt, source=str(src))
    if fmt == "failure":
        from . import failure

        plans, default_fps = failure.plan(src, seg, report)
    elif fmt == "tas":
        from . import tas

        plans, default_fps = tas.plan(src, seg, report, tuple(background) if background else tas.DEFAULT_BACKGROUND)
    elif fmt == "reassemble":
        from . import reassemble

        plans, default_fps = reassemble.plan(src, seg, report, cameras, level)
    elif fmt == "lerobot":
        from . import lerobot

        plans, default_fps = lerobot.plan(src, seg, report)
    else:
        from . import folder

        plans, default_fps = folder.plan(src, seg, report)
    opts = ImportOptions(
        out=out,
        fps=fps,
        cameras=cameras,
        size=size,
        video=video,
        suite=suite,
        keep_going=keep_going,
        split_seed=split_seed,
    )
    extra = {"segments_csv": str(seg) if seg else None}
    return run_import(plans, fmt, str(src), opts, report, extra, default_fps)
