"""Pieces shared by every importer: errors, the segments CSV, the resize rule, frame sampling, the report,
and the one loop that turns planned episodes into a conditionnet dataset.

An importer only *plans*: it reads the source's metadata and returns `EpisodePlan`s (frame sources that are
opened lazily, segments in source frame indices, provenance). `run_import` then checks every plan against
every rule before the first pixel is written, and writes each episode atomically through `DatasetWriter`.
"""

from __future__ import annotations

import bisect
import csv
import io
import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from conditionnet.datasets.format import PHASES, DatasetFormatError, Segment, check_episode_id
from conditionnet.fileio import write_json_atomic

log = logging.getLogger(__name__)

#: Side length of the square frames the image encoder (DINOv2 ViT-S/14) takes.
ENCODER_SIZE = 224
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
REPORT_FILE = "import_report.json"


class ImportInputError(Exception):
    """Bad import input. The message names the file (and line), what is wrong and how to fix it."""

    def __init__(self, file: str | os.PathLike, problem: str, fix: str, line: int | None = None):
        self.file = str(file)
        self.line = line
        self.problem = problem
        self.fix = fix
        where = f"{self.file}:{line}" if line is not None else self.file
        super().__init__(f"{where}: {problem} -> fix: {fix}")


# --------------------------------------------------------------------------------------------- resize rule


def fit_to_encoder(image: np.ndarray, size: int = ENCODER_SIZE) -> np.ndarray:
    """THE resize rule of every importer: scale the shorter side to `size` (bilinear, antialiased),
    then crop the centre `size`×`size` square. Aspect ratio is kept, nothing is padded; for a landscape
    frame the left and right edges are cut equally (an odd leftover pixel is cut on the right/bottom).
    Grey, RGBA and 16-bit frames become 8-bit RGB first.
    """
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        # 16-bit or float frames: scale to 0..255 by their dtype's range, not by the frame's own maximum,
        # so brightness stays comparable across frames.
        if np.issubdtype(arr.dtype, np.integer):
            arr = (arr.astype(np.float64) * 255.0 / np.iinfo(arr.dtype).max).round().astype(np.uint8)
        else:
            arr = (np.clip(arr, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    elif arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[:, :, :3]
    elif arr.ndim == 3 and arr.shape[2] == 1:
        arr = np.repeat(arr, 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"frame of shape {np.asarray(image).shape} is not an image")
    h, w = arr.shape[:2]
    if (h, w) == (size, size):
        return np.ascontiguousarray(arr)
    scale = size / min(h, w)
    new_w, new_h = max(size, round(w * scale)), max(size, round(h * scale))
    im = Image.fromarray(arr).resize((new_w, new_h), Image.BILINEAR)
    left, top = (new_w - size) // 2, (new_h - size) // 2
    return np.asarray(im.crop((left, top, left + size, top + size)))


# --------------------------------------------------------------------------------------------- pixels in


def read_image(path: Path) -> np.ndarray:
    """One image file as an array; an unreadable file is an ImportInputError naming it."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                return np.asarray(im)
            return np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise ImportInputError(
            path, f"unreadable image ({exc})", "re-export this frame as PNG or JPEG, or delete it and its timestamp file"
        ) from None


def natural_key(name: str) -> list:
    """Sort 'img_2' before 'img_10' (frame files are not always zero-padded)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: natural_key(p.name),
    )


def iter_images(paths: Sequence[Path]) -> Iterator[np.ndarray]:
    for p in paths:
        yield read_image(p)


def _open_container(source: Path | bytes, name: str):
    import av

    try:
        return av.open(io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else str(source))
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise ImportInputError(
            name, f"unreadable video ({exc})", "re-encode it as H.264 MP4 (e.g. `ffmpeg -i IN -c:v libx264 OUT.mp4`)"
        ) from None


def probe_video(source: Path | bytes, name: str) -> tuple[int, float | None]:
    """(frame count, frame rate) of a video; counts by demuxing packets (no decoding)."""
    import av

    with _open_container(source, name) as container:
        if not container.streams.video:
            raise ImportInputError(name, "has no video stream", "store the camera as an MP4 video stream")
        stream = container.streams.video[0]
        rate = float(stream.average_rate) if stream.average_rate else None
        try:
            count = sum(1 for packet in container.demux(stream) if packet.size > 0)
        except av.error.FFmpegError as exc:
            raise ImportInputError(name, f"corrupt video ({exc})", "re-encode it as H.264 MP4") from None
    return count, rate


def iter_video(source: Path | bytes, name: str, with_time: bool = False) -> Iterator[Any]:
    """Decode RGB frames one at a time (with their presentation time in seconds when asked)."""
    import av

    container = _open_container(source, name)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        base = float(stream.time_base) if stream.time_base else 0.0
        try:
            for frame in container.decode(stream):
                rgb = frame.to_ndarray(format="rgb24")
                if with_time:
                    yield (frame.pts * base if frame.pts is not None else None), rgb
                else:
                    yield rgb
        except av.error.FFmpegError as exc:
            raise ImportInputError(name, f"video cannot be decoded ({exc})", "re-encode it as H.264 MP4") from None
    finally:
        container.close()


def pick(frames: Iterator[np.ndarray], indices: Sequence[int], name: str) -> Iterator[np.ndarray]:
    """Stream the frames at non-decreasing `indices` (repeats allowed) out of a frame iterator."""
    it = iter(frames)
    pos, current = -1, None
    for want in indices:
        while pos < want:
            try:
                current = next(it)
            except StopIteration:
                raise ImportInputError(
                    name, f"ends after {pos + 1} frames, but frame {want} is needed",
                    "the file is truncated: re-export it, or fix the frame count the metadata declares",
                ) from None
            pos += 1
        yield current


# --------------------------------------------------------------------------------------------- frame rate


def estimate_fps(timestamps: Sequence[float]) -> float | None:
    """Median frame rate of a timestamp series; rounded to an integer when within 2% of one."""
    ts = np.asarray(timestamps, dtype=np.float64)
    if ts.size < 2:
        return None
    dt = np.diff(ts)
    dt = dt[dt > 0]
    if dt.size == 0:
        return None
    fps = 1.0 / float(np.median(dt))
    return float(round(fps)) if abs(fps - round(fps)) <= 0.02 * fps else round(fps, 3)


def sample_indices(timestamps: Sequence[float], out_fps: float) -> list[int]:
    """Source frame for each output tick t0 + j/out_fps: the nearest frame in time (non-decreasing)."""
    ts = np.asarray(timestamps, dtype=np.float64)
    if ts.size == 0:
        return []
    ticks = ts[0] + np.arange(0, math.floor((ts[-1] - ts[0]) * out_fps + 1e-6) + 1) / out_fps
    right = np.searchsorted(ts, ticks, side="left").clip(0, ts.size - 1)
    left = (right - 1).clip(0, ts.size - 1)
    nearest = np.where(np.abs(ts[left] - ticks) <= np.abs(ts[right] - ticks), left, right)
    return np.maximum.accumulate(nearest).astype(int).tolist()


# --------------------------------------------------------------------------------------------- segments CSV

RANGE_COLUMNS = ("pre_start", "pre_end", "core_start", "core_end", "post_start", "post_end")
SEGMENT_COLUMNS = (
    "episode", "label", "action", "object1", "object2", *RANGE_COLUMNS, "success", "precondition_met", "failure",
)
_TRUE = {"1", "true", "yes", "y", "t"}
_FALSE = {"0", "false", "no", "n", "f"}
_FAILURE_RE = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class SegmentRow:
    """One data row of a segments CSV; `line` is its 1-based line in the file (header = line 1)."""

    file: str
    line: int
    episode: str
    label: str | None = None
    action: str | None = None
    object1: str | None = None
    object2: str | None = None
    ranges: tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None = None
    success: bool | None = None
    precondition_met: bool | None = None
    failure: str | None = None

    def error(self, problem: str, fix: str) -> ImportInputError:
        return ImportInputError(self.file, problem, fix, line=self.line)


def parse_bool(value: str, file: str, line: int, column: str) -> bool:
    v = value.strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise ImportInputError(file, f"column {column!r} is {value!r}, outside its range", "write 1 or 0 (true/false)", line)


def read_segments_csv(path: str | os.PathLike) -> list[SegmentRow]:
    """Parse and check a segments CSV (columns in docs/import.md); every error names its line."""
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise ImportInputError(path, "segments CSV not found", "pass an existing file to --segments")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ImportInputError(path, f"cannot read ({exc})", "save the CSV as UTF-8 text") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise ImportInputError(path, "is empty", f"write a header line: {','.join(SEGMENT_COLUMNS)}", 1) from None
    unknown = [h for h in header if h not in SEGMENT_COLUMNS]
    if unknown:
        raise ImportInputError(
            path, f"unknown column(s) {', '.join(map(repr, unknown))}",
            f"use only the documented columns {', '.join(SEGMENT_COLUMNS)} (see docs/import.md)", 1,
        )
    if "episode" not in header:
        raise ImportInputError(path, "has no 'episode' column", "add an 'episode' column naming each row's episode", 1)
    present_ranges = [c for c in RANGE_COLUMNS if c in header]
    if present_ranges and len(present_ranges) != len(RANGE_COLUMNS):
        missing = [c for c in RANGE_COLUMNS if c not in header]
        raise ImportInputError(path, f"has {', '.join(present_ranges)} but not {', '.join(missing)}",
                               "give all six phase columns or none", 1)
    rows: list[SegmentRow] = []
    for line, values in enumerate(reader, start=2):
        if not values or all(not v.strip() for v in values):
            continue
        if values[0].lstrip().startswith("#"):
            continue
        if len(values) != len(header):
            raise ImportInputError(path, f"has {len(values)} cells, the header has {len(header)}",
                                   "give every row one cell per column (empty cells are allowed)", line)
        cell = {h: v.strip() for h, v in zip(header, values)}
        if not cell["episode"]:
            raise ImportInputError(path, "empty 'episode' cell", "name the episode this row belongs to", line)
        ranges = None
        filled = [c for c in RANGE_COLUMNS if cell.get(c)]
        if filled and len(filled) != len(RANGE_COLUMNS):
            raise ImportInputError(path, f"only {', '.join(filled)} given", "fill all six phase cells or leave all empty", line)
        if filled:
            nums = []
            for c in RANGE_COLUMNS:
                try:
                    n = int(cell[c])
                except ValueError:
                    raise ImportInputError(path, f"{c}={cell[c]!r} is not a frame index",
                                           "write a whole number >= 0", line) from None
                if n < 0:
                    raise ImportInputError(path, f"{c}={n} is negative", "frame indices start at 0", line)
                nums.append(n)
            ranges = ((nums[0], nums[1]), (nums[2], nums[3]), (nums[4], nums[5]))
            for (s, e), ph in zip(ranges, PHASES):
                if e <= s:
                    raise ImportInputError(path, f"{ph} phase [{s}, {e}) is empty or reversed",
                                           f"ranges are half-open: {ph}_end must be greater than {ph}_start", line)
            if ranges[0][1] > ranges[1][0] or ranges[1][1] > ranges[2][0]:
                raise ImportInputError(path, f"phases overlap or are out of order (pre {ranges[0]}, core {ranges[1]}, post {ranges[2]})",
                                       "order them pre_end <= core_start and core_end <= post_start", line)
        failure = cell.get("failure") or None
        if failure is not None and not _FAILURE_RE.match(failure):
            raise ImportInputError(path, f"failure={failure!r} is not a failure kind",
                                   "use a lowercase identifier such as none, grasp_miss, drop, spill, failure", line)
        rows.append(
            SegmentRow(
                file=name,
                line=line,
                episode=cell["episode"],
                label=cell.get("label") or None,
                action=" ".join(cell["action"].split()) if cell.get("action") else None,
                object1=cell.get("object1") or None,
                object2=cell.get("object2") or None,
                ranges=ranges,
                success=parse_bool(cell["success"], name, line, "success") if cell.get("success") else None,
                precondition_met=(
                    parse_bool(cell["precondition_met"], name, line, "precondition_met")
                    if cell.get("precondition_met") else None
                ),
                failure=failure,
            )
        )
    return rows


def group_rows(rows: Sequence[SegmentRow], known: Iterable[str], resolve: Callable[[str], str] | None = None,
               source: str = "the source") -> dict[str, list[SegmentRow]]:
    """Rows per episode id; a row naming an episode the source does not have is an error on its line."""
    known = list(known)
    known_set = set(known)
    out: dict[str, list[SegmentRow]] = {}
    for row in rows:
        eid = resolve(row.episode) if resolve else row.episode
        if eid not in known_set:
            sample = ", ".join(known[:5]) + (", ..." if len(known) > 5 else "")
            raise row.error(f"episode {row.episode!r} is not in {source}",
                            f"use one of the episode names {sample or '(none found)'} or delete the row")
        out.setdefault(eid, []).append(row)
    return out


def thirds(start: int, end: int) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None:
    """FINO-Net's own split of an execution: first third pre, middle core, last third post (None if < 3 frames)."""
    n = end - start
    if n < 3:
        return None
    k = n // 3
    return (start, start + k), (start + k, end - k), (end - k, end)


# --------------------------------------------------------------------------------------------- plans


@dataclass
class PlannedSegment:
    """A segment in *source* frame indices, with where it came from (for error messages)."""

    action: str
    ranges: tuple[tuple[int, int], tuple[int, int], tuple[int, int]]
    success: bool = True
    precondition_met: bool = True
    failure: str = "none"
    origin_file: str = ""
    origin_line: int | None = None

    def error(self, problem: str, fix: str) -> ImportInputError:
        return ImportInputError(self.origin_file, problem, fix, line=self.origin_line)


@dataclass
class CameraSource:
    """One camera of one episode: opens a fresh iterator over its source frames (any size), in order."""

    name: str  # file or folder shown in errors
    open: Callable[[], Iterator[np.ndarray]]


@dataclass
class EpisodePlan:
    episode_id: str
    source: str
    cameras: dict[str, CameraSource]
    num_frames: int  # source frames (all cameras aligned to these indices)
    segments: list[PlannedSegment]
    timestamps: Sequence[float] | None = None  # source time (s) of each frame; None: i / source_fps
    source_fps: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def apply_row(row: SegmentRow, action: str | None, default_ranges, success: bool | None,
              fix_action: str = "fill the 'action' column") -> PlannedSegment:
    """A PlannedSegment from a CSV row, with the format's defaults for cells the row leaves empty."""
    text = row.action or action
    if not text:
        raise row.error("no action text", fix_action)
    ranges = row.ranges or default_ranges
    if ranges is None:
        raise row.error("no phase boundaries and the segment is too short (< 3 frames) to split in thirds",
                        "fill pre_start..post_end")
    ok = row.success if row.success is not None else (True if success is None else success)
    failure = row.failure or ("none" if ok else "failure")
    return PlannedSegment(
        action=canonical_text(text), ranges=ranges, success=ok,
        precondition_met=True if row.precondition_met is None else row.precondition_met,
        failure=failure, origin_file=row.file, origin_line=row.line,
    )


# --------------------------------------------------------------------------------------------- report


@dataclass
class ImportReport:
    format: str
    source: str
    imported: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    resize_rule: str = ""
    stopped: str | None = None  # the error that ended an incomplete import

    def skip(self, item: str, reason: str) -> None:
        self.skipped.append({"item": item, "reason": reason})
        log.debug("skipped %s: %s", item, reason)  # printed with the summary

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)
            log.debug(message)  # printed with the summary

    def to_json(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "source": self.source,
            "resize_rule": self.resize_rule,
            "imported": self.imported,
            "skipped": self.skipped,
            "warnings": self.warnings,
            "stopped": self.stopped,
        }

    def summary(self) -> str:
        segs = sum(e["segments"] for e in self.imported)
        frames = sum(e["frames"] for e in self.imported)
        lines = [f"imported {len(self.imported)} episode(s), {segs} segment(s), {frames} frame(s) per camera "
                 f"from {self.source} ({self.format})"]
        if self.skipped:
            lines.append(f"skipped {len(self.skipped)}:")
            lines += [f"  {s['item']}: {s['reason']}" for s in self.skipped]
        if self.warnings:
            lines.append(f"warnings {len(self.warnings)}:")
            lines += [f"  {w}" for w in self.warnings]
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------- the loop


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


def _map_range(src_of_out: Sequence[int], rng: tuple[int, int]) -> tuple[int, int]:
    return bisect.bisect_left(src_of_out, rng[0]), bisect.bisect_left(src_of_out, rng[1])


def check_plan(plan: EpisodePlan, out_fps: float) -> tuple[list[int], list[Segment]]:
    """Output frame -> source frame map and the segments in output indices; raises on any bad segment."""
    n = plan.num_frames
    for seg in plan.segments:
        for (s, e), ph in zip(seg.ranges, PHASES):
            if e > n:
                raise seg.error(
                    f"episode {plan.episode_id}: {ph} phase [{s}, {e}) is beyond the last frame "
                    f"({n} frames, indices 0..{n - 1})",
                    "correct the boundaries (half-open: end may equal the frame count) or the episode name",
                )
    src_fps = plan.source_fps
    if plan.timestamps is None and src_fps is not None and abs(src_fps - out_fps) > 1e-6:
        timestamps: Sequence[float] | None = [i / src_fps for i in range(n)]
    elif plan.timestamps is not None and (src_fps is None or abs(src_fps - out_fps) > 1e-6):
        timestamps = plan.timestamps
    else:
        timestamps = None
    src_of_out = list(range(n)) if timestamps is None else sample_indices(timestamps, out_fps)
    segments = []
    for seg in plan.segments:
        mapped = tuple(_map_range(src_of_out, r) for r in seg.ranges)
        if any(e <= s for s, e in mapped):
            raise seg.error(
                f"episode {plan.episode_id}: a phase of {seg.action!r} has no frame left at {out_fps:g} fps "
                f"(source ranges {seg.ranges})",
                "import at a higher --fps or widen the phase",
            )
        segments.append(Segment(seg.action, mapped[0], mapped[1], mapped[2], seg.success,
                                seg.precondition_met, seg.failure))
    return src_of_out, segments


def choose_cameras(plans: Sequence[EpisodePlan], wanted: Sequence[str] | None, report: ImportReport,
                   source: str) -> list[str]:
    found: list[str] = []
    for p in plans:
        for c in p.cameras:
            if c not in found:
                found.append(c)
    if wanted:
        missing = [c for c in wanted if c not in found]
        if missing:
            raise ImportInputError(source, f"camera(s) {', '.join(missing)} not found",
                                   f"choose --cameras from {', '.join(found) or '(none)'}")
        return list(wanted)
    common = [c for c in found if all(c in p.cameras for p in plans)]
    if not common:
        raise ImportInputError(source, f"no camera is present in every episode (found {', '.join(found)})",
                               "choose cameras with --cameras; episodes lacking one are skipped")
    dropped = [c for c in found if c not in common]
    if dropped:
        report.warn(f"camera(s) {', '.join(dropped)} are missing from some episodes and were not imported "
                    "(name them with --cameras to import them and skip the episodes that lack them)")
    return common


def run_import(plans: Sequence[EpisodePlan], fmt: str, source: str, opts: ImportOptions,
               report: ImportReport, dataset_extra: dict[str, Any] | None = None,
               default_fps: float | None = None) -> ImportReport:
    """Check all plans, then write them episode by episode (each atomic) and a split; returns the report."""
    from conditionnet.datasets import DatasetWriter

    report.resize_rule = (f"shorter side scaled to {opts.size} px (bilinear, antialiased), centre crop "
                          f"{opts.size}x{opts.size}")
    with_segments = []
    for p in plans:
        if p.segments:
            with_segments.append(p)
        else:
            report.skip(p.episode_id, "no action segments")
    plans = with_segments
    if not plans:
        raise ImportInputError(source, "nothing to import (no episode with action segments)",
                               "check the layout against docs/import.md; the skipped items say why")
    ids = [p.episode_id for p in plans]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise ImportInputError(source, f"episode id(s) {', '.join(dupes)} occur twice", "rename the source recordings")
    for p in plans:
        try:
            check_episode_id(p.episode_id)
        except DatasetFormatError as exc:
            raise ImportInputError(p.source, str(exc), "rename the recording (letters, digits, '_', '-', '.')") from None
    cameras = choose_cameras(plans, opts.cameras, report, source)
    kept = []
    for p in plans:
        lacking = [c for c in cameras if c not in p.cameras]
        if lacking:
            report.skip(p.episode_id, f"has no camera {', '.join(lacking)}")
        else:
            kept.append(p)
    plans = kept

    out_fps = opts.fps
    if out_fps is None:
        rates = sorted({p.source_fps for p in plans if p.source_fps})
        if rates:
            out_fps = rates[0]
            if len(rates) > 1:
                report.warn(f"source frame rates differ ({', '.join(f'{r:g}' for r in rates)}); "
                            f"all episodes are resampled to {out_fps:g} fps (set --fps to choose)")
        else:
            out_fps = default_fps or 10.0
            report.warn(f"the source does not say its frame rate; assumed {out_fps:g} fps (set --fps)")
    if out_fps <= 0:
        raise ImportInputError(source, f"--fps {out_fps:g} is not positive", "pass a frame rate > 0")
    for p in plans:
        if p.source_fps and out_fps > p.source_fps * 1.001:
            report.warn(f"{p.episode_id}: --fps {out_fps:g} is above the source's {p.source_fps:g} fps; frames repeat")

    # Every plan is checked before the first episode is written: a bad CSV row fails the run up front.
    checked = []
    for p in plans:
        try:
            checked.append((p, *check_plan(p, out_fps)))
        except ImportInputError as exc:
            if not opts.keep_going:
                raise
            report.skip(p.episode_id, str(exc))

    writer = DatasetWriter(
        opts.out, suite=opts.suite or fmt, fps=out_fps, cameras=cameras, image_size=(opts.size, opts.size),
        video=opts.video, extra={"import": {"format": fmt, "source": source, **(dataset_extra or {})}},
    )
    from tqdm import tqdm

    try:
        for plan, src_of_out, segments in tqdm(checked, desc=f"import {fmt}", unit="episode", leave=False):
            if writer.has_episode(plan.episode_id):
                report.skip(plan.episode_id, f"already in {opts.out} (resumed import; delete the folder to redo it)")
                continue
            try:
                with writer.episode(plan.episode_id, extra={"source": plan.source, **plan.extra}) as ep:
                    streams = {
                        cam: pick(plan.cameras[cam].open(), src_of_out, plan.cameras[cam].name) for cam in cameras
                    }
                    for _ in src_of_out:
                        frame = {}
                        for cam in cameras:
                            raw = next(streams[cam])
                            try:
                                frame[cam] = fit_to_encoder(raw, opts.size)
                            except ValueError as exc:
                                raise ImportInputError(plan.cameras[cam].name, str(exc),
                                                       "store colour frames (H x W x 3)") from None
                        ep.add_frame(frame)
                    for seg in segments:
                        ep.add_segment(seg)
            except ImportInputError as exc:
                if not opts.keep_going:
                    raise
                report.skip(plan.episode_id, str(exc))
                continue
            report.imported.append({
                "episode": plan.episode_id, "source": plan.source, "frames": len(src_of_out),
                "segments": len(segments), "cameras": list(cameras),
                "actions": sorted({s.action for s in segments}),
                "failed_segments": sum(1 for s in segments if s.anomalous),
            })
    except BaseException as exc:
        # The report of an interrupted import says what is already in DIR (a re-run resumes there).
        report.stopped = str(exc) or type(exc).__name__
        write_json_atomic(Path(opts.out) / REPORT_FILE, report.to_json())
        raise
    from conditionnet.datasets import Dataset

    if len(Dataset(opts.out)) > 0:
        writer.write_split(seed=opts.split_seed)
    write_json_atomic(Path(opts.out) / REPORT_FILE, report.to_json())
    return report


def canonical_text(text: str) -> str:
    """Action text as the dataset stores it: lower case, single spaces, no trailing full stop."""
    return " ".join(text.replace("_", " ").split()).rstrip(".").strip().lower()

