"""A team's own recordings: a folder of per-episode videos or frame folders plus a segments CSV.

    SRC/<episode>/<camera>.mp4          one video per camera (.mp4 .avi .mov .mkv .webm), or
    SRC/<episode>/<camera>/*.png        one frame folder per camera (.png .jpg ...; sorted by name), or
    SRC/<episode>.mp4 | SRC/<episode>/*.png   a single camera, named `main`
    SRC/segments.csv                    the segments (or pass --segments FILE)

Every segment comes from the CSV (`episode, action, pre_start..post_end, success, ...`); an episode with no
row is skipped and reported. Frame rate: the videos' own rate, else --fps.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ImportInputError
from .frames import VIDEO_SUFFIXES, iter_images, iter_video, list_images, probe_video
from .plans import CameraSource, EpisodePlan, segment_from_row, thirds
from .report import ImportReport
from .segments_csv import read_segments_csv, rows_by_episode

SINGLE_CAMERA = "main"


def _camera(path: Path):
    """(frame count, fps or None, opener) of a video file or frame folder, or None if it is neither."""
    if path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES:
        n, rate = probe_video(path, str(path))
        return n, rate, (lambda p=path: iter_video(p, str(p))), path
    if path.is_dir():
        files = list_images(path)
        if files:
            return len(files), None, (lambda fr=files: iter_images(fr)), path
    return None


def plan(src: Path, segments_csv: Path | None, report: ImportReport) -> tuple[list[EpisodePlan], float | None]:
    if not src.is_dir():
        raise ImportInputError(src, "folder not found", "pass the folder holding one sub-folder or video per episode")
    csv_path = segments_csv or src / "segments.csv"
    if not csv_path.is_file():
        raise ImportInputError(
            csv_path,
            "segments CSV not found",
            "write SRC/segments.csv or pass --segments FILE (columns in docs/import.md)",
        )
    plans = []
    for entry in sorted(src.iterdir()):
        if entry.name.startswith(".") or entry == csv_path:
            continue
        cams: dict[str, tuple] = {}
        if entry.is_file():
            if entry.suffix.lower() not in VIDEO_SUFFIXES:
                continue
            cams[SINGLE_CAMERA] = _camera(entry)
            eid = entry.stem
        elif entry.is_dir():
            eid = entry.name
            if list_images(entry):
                cams[SINGLE_CAMERA] = _camera(entry)
            else:
                for sub in sorted(entry.iterdir()):
                    got = _camera(sub)
                    if got is not None:
                        cams[sub.stem if sub.is_file() else sub.name] = got
        else:
            continue
        if not cams:
            report.skip(str(entry), "no video file or image frames inside")
            continue
        counts = {c: v[0] for c, v in cams.items()}
        n = min(counts.values())
        if n == 0:
            raise ImportInputError(
                entry,
                f"camera(s) {', '.join(c for c, k in counts.items() if k == 0)} have no frames",
                "re-export the video or remove it",
            )
        if len(set(counts.values())) > 1:
            report.warn(f"{entry}: cameras have {counts} frames; the first {n} of each are imported")
        rates = {v[1] for v in cams.values() if v[1]}
        plans.append(
            EpisodePlan(
                eid,
                str(entry),
                {c: CameraSource(str(v[3]), v[2]) for c, v in cams.items()},
                n,
                [],
                source_fps=min(rates) if rates else None,
            )
        )
    rows = rows_by_episode(read_segments_csv(csv_path), [p.episode_id for p in plans], None, str(src))
    for p in plans:
        for row in rows.get(p.episode_id, []):
            if row.success is None:
                report.warn(f"{csv_path}: rows with an empty 'success' cell are taken as successful")
            p.segments.append(
                segment_from_row(
                    row, None, thirds(0, p.num_frames), None, "fill the 'action' column with the action sentence"
                )
            )
    for p in plans:
        if not p.segments:
            report.skip(p.episode_id, f"no row in {csv_path}")
    return [p for p in plans if p.segments], None
