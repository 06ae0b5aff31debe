"""`run_import`: the one loop that turns checked plans into a conditionnet dataset, each episode written
atomically through `DatasetWriter`, so an interrupted import keeps its complete episodes and resumes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from conditionnet.datasets.format import Segment
from conditionnet.fileio import write_json_atomic

from .checks import CheckedPlan, check_all, choose_fps, usable_plans
from .errors import ImportInputError
from .frames import ENCODER_SIZE, fit_to_encoder, select_frames
from .plans import EpisodePlan
from .report import REPORT_FILE, ImportReport


@dataclass
class ImportOptions:
    out: Path
    fps: float | None = None
    cameras: Sequence[str] | None = None
    size: int = ENCODER_SIZE
    video: str = "mp4"
    suite: str | None = None
    keep_going: bool = False
    split_seed: int = 0


def run_import(
    plans: Sequence[EpisodePlan],
    fmt: str,
    source: str,
    opts: ImportOptions,
    report: ImportReport,
    dataset_extra: dict[str, Any] | None = None,
    default_fps: float | None = None,
) -> ImportReport:
    """Check all plans, then write them episode by episode (each atomic) and a split; returns the report."""
    from conditionnet.datasets import Dataset, DatasetWriter

    report.resize_rule = (
        f"shorter side scaled to {opts.size} px (bilinear, antialiased), centre crop {opts.size}x{opts.size}"
    )
    plans, cameras = usable_plans(plans, opts.cameras, report, source)
    out_fps = choose_fps(plans, opts.fps, default_fps, report, source)
    checked = check_all(plans, out_fps, opts.keep_going, report)
    writer = DatasetWriter(
        opts.out,
        suite=opts.suite or fmt,
        fps=out_fps,
        cameras=cameras,
        image_size=(opts.size, opts.size),
        video=opts.video,
        extra={"import": {"format": fmt, "source": source, **(dataset_extra or {})}},
    )
    _write_episodes(writer, checked, cameras, fmt, opts, report)
    if len(Dataset(opts.out)) > 0:
        writer.write_split(seed=opts.split_seed)
    write_json_atomic(Path(opts.out) / REPORT_FILE, report.to_json())
    return report


def _write_episodes(
    writer, checked: Sequence[CheckedPlan], cameras: Sequence[str], fmt: str, opts: ImportOptions, report: ImportReport
) -> None:
    from conditionnet.datasets.progress import progress

    try:
        for plan, src_of_out, segments in progress(checked, desc=f"import {fmt}", unit="episode", leave=False):
            if writer.has_episode(plan.episode_id):
                report.skip(plan.episode_id, f"already in {opts.out} (resumed import; delete the folder to redo it)")
                continue
            try:
                _write_episode(writer, plan, src_of_out, segments, cameras, opts.size)
            except ImportInputError as exc:
                if not opts.keep_going:
                    raise
                report.skip(plan.episode_id, str(exc))
                continue
            report.imported.append(_imported_entry(plan, src_of_out, segments, cameras))
    except BaseException as exc:
        # The report of an interrupted import says what is already in DIR (a re-run resumes there).
        report.stopped = str(exc) or type(exc).__name__
        write_json_atomic(Path(opts.out) / REPORT_FILE, report.to_json())
        raise


def _write_episode(
    writer, plan: EpisodePlan, src_of_out: Sequence[int], segments: Sequence[Segment], cameras: Sequence[str], size: int
) -> None:
    with writer.episode(plan.episode_id, extra={"source": plan.source, **plan.extra}) as ep:
        streams = {cam: select_frames(plan.cameras[cam].open(), src_of_out, plan.cameras[cam].name) for cam in cameras}
        for _ in src_of_out:
            ep.add_frame({cam: _fitted(next(streams[cam]), plan.cameras[cam].name, size) for cam in cameras})
        for seg in segments:
            ep.add_segment(seg)


def _fitted(raw: np.ndarray, camera_name: str, size: int) -> np.ndarray:
    try:
        return fit_to_encoder(raw, size)
    except ValueError as exc:
        raise ImportInputError(camera_name, str(exc), "store colour frames (H x W x 3)") from None


def _imported_entry(
    plan: EpisodePlan, src_of_out: Sequence[int], segments: Sequence[Segment], cameras: Sequence[str]
) -> dict[str, Any]:
    return {
        "episode": plan.episode_id,
        "source": plan.source,
        "frames": len(src_of_out),
        "segments": len(segments),
        "cameras": list(cameras),
        "actions": sorted({s.action for s in segments}),
        "failed_segments": sum(1 for s in segments if s.anomalous),
    }
