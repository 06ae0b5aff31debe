"""Every plan checked before the first pixel is written: episodes with segments and valid, unique ids; one
camera set; one output frame rate; and each segment's ranges against its episode and that rate. A bad CSV
row thus fails the import up front instead of after hours of decoding."""

from __future__ import annotations

from collections.abc import Sequence

from conditionnet.datasets.format import (
    PHASES,
    DatasetFormatError,
    Segment,
    check_episode_id,
)

from .errors import ImportInputError
from .plans import EpisodePlan, PlannedSegment
from .report import ImportReport
from .timing import map_range, source_frame_map

#: A plan ready to write: the source frame of each output frame, and the segments in output frames.
CheckedPlan = tuple[EpisodePlan, list[int], list[Segment]]


def usable_plans(
    plans: Sequence[EpisodePlan], wanted_cameras: Sequence[str] | None, report: ImportReport, source: str
) -> tuple[list[EpisodePlan], list[str]]:
    """The plans to import and the dataset's cameras; episodes without segments or lacking a camera are
    skipped (reported), nothing left to import or a bad episode id is an error."""
    with_segments = []
    for p in plans:
        if p.segments:
            with_segments.append(p)
        else:
            report.skip(p.episode_id, "no action segments")
    if not with_segments:
        raise ImportInputError(
            source,
            "nothing to import (no episode with action segments)",
            "check the layout against docs/import.md; the skipped items say why",
        )
    _check_episode_ids(with_segments, source)
    cameras = choose_cameras(with_segments, wanted_cameras, report, source)
    kept = []
    for p in with_segments:
        lacking = [c for c in cameras if c not in p.cameras]
        if lacking:
            report.skip(p.episode_id, f"has no camera {', '.join(lacking)}")
        else:
            kept.append(p)
    return kept, cameras


def _check_episode_ids(plans: Sequence[EpisodePlan], source: str) -> None:
    ids = [p.episode_id for p in plans]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise ImportInputError(source, f"episode id(s) {', '.join(dupes)} occur twice", "rename the source recordings")
    for p in plans:
        try:
            check_episode_id(p.episode_id)
        except DatasetFormatError as exc:
            raise ImportInputError(
                p.source, str(exc), "rename the recording (letters, digits, '_', '-', '.')"
            ) from None


def choose_cameras(
    plans: Sequence[EpisodePlan], wanted: Sequence[str] | None, report: ImportReport, source: str
) -> list[str]:
    """`wanted` when every one exists somewhere, else (none wanted) the cameras every episode has."""
    found: list[str] = []
    for p in plans:
        for c in p.cameras:
            if c not in found:
                found.append(c)
    if wanted:
        missing = [c for c in wanted if c not in found]
        if missing:
            raise ImportInputError(
                source,
                f"camera(s) {', '.join(missing)} not found",
                f"choose --cameras from {', '.join(found) or '(none)'}",
            )
        return list(wanted)
    common = [c for c in found if all(c in p.cameras for p in plans)]
    if not common:
        raise ImportInputError(
            source,
            f"no camera is present in every episode (found {', '.join(found)})",
            "choose cameras with --cameras; episodes lacking one are skipped",
        )
    dropped = [c for c in found if c not in common]
    if dropped:
        report.warn(
            f"camera(s) {', '.join(dropped)} are missing from some episodes and were not imported "
            "(name them with --cameras to import them and skip the episodes that lack them)"
        )
    return common


def choose_fps(
    plans: Sequence[EpisodePlan], fps: float | None, default_fps: float | None, report: ImportReport, source: str
) -> float:
    """The dataset's frame rate: `fps` if given, else the lowest source rate, else the format's default."""
    out_fps = fps
    if out_fps is None:
        rates = sorted({p.source_fps for p in plans if p.source_fps})
        if rates:
            out_fps = rates[0]
            if len(rates) > 1:
                report.warn(
                    f"source frame rates differ ({', '.join(f'{r:g}' for r in rates)}); "
                    f"all episodes are resampled to {out_fps:g} fps (set --fps to choose)"
                )
        else:
            out_fps = default_fps or 10.0
            report.warn(f"the source does not say its frame rate; assumed {out_fps:g} fps (set --fps)")
    if out_fps <= 0:
        raise ImportInputError(source, f"--fps {out_fps:g} is not positive", "pass a frame rate > 0")
    for p in plans:
        if p.source_fps and out_fps > p.source_fps * 1.001:
            report.warn(f"{p.episode_id}: --fps {out_fps:g} is above the source's {p.source_fps:g} fps; frames repeat")
    return out_fps


def check_all(
    plans: Sequence[EpisodePlan], out_fps: float, keep_going: bool, report: ImportReport
) -> list[CheckedPlan]:
    """`check_plan` for every plan; with `keep_going` a bad plan is skipped (reported) instead of raising."""
    checked = []
    for p in plans:
        try:
            checked.append((p, *check_plan(p, out_fps)))
        except ImportInputError as exc:
            if not keep_going:
                raise
            report.skip(p.episode_id, str(exc))
    return checked


def check_plan(plan: EpisodePlan, out_fps: float) -> tuple[list[int], list[Segment]]:
    """Output frame -> source frame map and the segments in output indices; raises on any bad segment."""
    for seg in plan.segments:
        _check_within_episode(plan, seg)
    src_of_out = source_frame_map(plan.num_frames, plan.timestamps, plan.source_fps, out_fps)
    return src_of_out, [_output_segment(plan.episode_id, seg, src_of_out, out_fps) for seg in plan.segments]


def _check_within_episode(plan: EpisodePlan, seg: PlannedSegment) -> None:
    n = plan.num_frames
    for (s, e), ph in zip(seg.ranges, PHASES):
        if e > n:
            raise seg.error(
                f"episode {plan.episode_id}: {ph} phase [{s}, {e}) is beyond the last frame "
                f"({n} frames, indices 0..{n - 1})",
                "correct the boundaries (half-open: end may equal the frame count) or the episode name",
            )


def _output_segment(episode_id: str, seg: PlannedSegment, src_of_out: Sequence[int], out_fps: float) -> Segment:
    mapped = tuple(map_range(src_of_out, r) for r in seg.ranges)
    if any(e <= s for s, e in mapped):
        raise seg.error(
            f"episode {episode_id}: a phase of {seg.action!r} has no frame left at {out_fps:g} fps "
            f"(source ranges {seg.ranges})",
            "import at a higher --fps or widen the phase",
        )
    return Segment(seg.action, mapped[0], mapped[1], mapped[2], seg.success, seg.precondition_met, seg.failure)
