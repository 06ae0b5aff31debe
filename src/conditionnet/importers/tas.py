"""The INVERSE_TAS_lib layout (TU Wien ASL), used for (Im)PerfectPour.

    SRC/mapping.txt                        `<index> <label>` per line, e.g. `0 pick_up_bottle`
    SRC/annotations/<recording>.txt        one label per frame (a name from mapping.txt, or its index)
    SRC/frames/<recording>_<camera>/00000.png ...   frames per camera (`scripts/preprocess.py` names them so)
    SRC/frames/<recording>/...             a recording with one unnamed camera (camera name `main`)
    SRC/videos/<recording>_<camera>.mp4    used for a recording without frame folders

Each run of equal, non-background labels is one action segment; its text is the label with `_` as spaces.
The segments CSV refines runs: a row's `label` names the mapping label and the n-th row with that label (per
episode) refines the n-th run of it; it gives `success`, `precondition_met`, `failure` and phase boundaries.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ImportInputError
from .frames import (
    VIDEO_SUFFIXES,
    iter_images,
    iter_video,
    list_images,
    probe_video,
    select_frames,
)
from .plans import (
    CameraSource,
    EpisodePlan,
    PlannedSegment,
    canonical_text,
    segment_from_row,
    thirds,
)
from .report import ImportReport
from .segments_csv import read_segments_csv, rows_by_episode

DEFAULT_BACKGROUND = ("no_action", "background", "idle", "none", "sil", "null", "bg")
SINGLE_CAMERA = "main"


def read_mapping(path: Path) -> dict[int, str]:
    if not path.is_file():
        raise ImportInputError(path, "not found", "write mapping.txt with one `<index> <label>` per line")
    out: dict[int, str] = {}
    for line, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not text.strip():
            continue
        parts = text.split()
        if len(parts) != 2 or not parts[0].lstrip("-").isdigit():
            raise ImportInputError(
                path, f"{text.strip()!r} is not `<index> <label>`", "write e.g. `0 pick_up_bottle`", line
            )
        idx = int(parts[0])
        if idx in out or parts[1] in out.values():
            raise ImportInputError(path, f"index {idx} or label {parts[1]!r} appears twice", "make both unique", line)
        out[idx] = parts[1]
    if not out:
        raise ImportInputError(path, "is empty", "write one `<index> <label>` per action")
    return out


def read_labels(path: Path, mapping: dict[int, str]) -> list[str]:
    names = set(mapping.values())
    labels = []
    lines = path.read_text(encoding="utf-8").splitlines()
    for line, text in enumerate(lines, start=1):
        label = text.strip()
        if not label:
            if any(t.strip() for t in lines[line:]):
                raise ImportInputError(
                    path, "empty line inside the labels", "write one label on every frame's line", line
                )
            break
        if label not in names:
            if label.lstrip("-").isdigit() and int(label) in mapping:
                label = mapping[int(label)]
            else:
                sample = ", ".join(sorted(names)[:6])
                raise ImportInputError(
                    path,
                    f"label {label!r} is outside mapping.txt ({sample}, ...)",
                    "add it to mapping.txt or correct the label",
                    line,
                )
        labels.append(label)
    if not labels:
        raise ImportInputError(path, "holds no labels", "write one label per frame")
    return labels


def runs(labels: list[str]) -> list[tuple[str, int, int]]:
    out = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((labels[start], start, i))
            start = i
    return out


def _camera_entries(entries: list[Path], recordings: list[str], name=lambda p: p.name) -> dict[str, dict[str, Path]]:
    """recording -> camera -> path; `<rec>_<cam>` is split at the longest recording name that matches,
    since both recording and camera names may contain underscores."""
    out: dict[str, dict[str, Path]] = {r: {} for r in recordings}
    by_length = sorted(recordings, key=len, reverse=True)
    for entry in entries:
        for rec in by_length:
            if name(entry) == rec:
                out[rec][SINGLE_CAMERA] = entry
                break
            if name(entry).startswith(rec + "_"):
                out[rec][name(entry)[len(rec) + 1 :]] = entry
                break
    return out


def plan(
    src: Path, segments_csv: Path | None, report: ImportReport, background: tuple[str, ...] = DEFAULT_BACKGROUND
) -> tuple[list[EpisodePlan], float | None]:
    mapping = read_mapping(src / "mapping.txt")
    ann_dir, frames_root, videos_root = src / "annotations", src / "frames", src / "videos"
    if not ann_dir.is_dir():
        raise ImportInputError(
            ann_dir, "folder not found", "pass the dataset root holding annotations/, frames/ and mapping.txt"
        )
    if not frames_root.is_dir() and not videos_root.is_dir():
        raise ImportInputError(
            frames_root,
            "folder not found (and no videos/ either)",
            "extract frames to frames/<recording>_<camera>/ or put the MP4s in videos/",
        )
    ann_files = sorted(ann_dir.glob("*.txt"))
    recordings = [f.stem for f in ann_files]
    folders = _camera_entries(
        sorted(p for p in frames_root.iterdir() if p.is_dir()) if frames_root.is_dir() else [], recordings
    )
    # videos/<recording>_<camera>.mp4 stand in for a recording whose frames were not extracted
    videos = _camera_entries(
        sorted(p for p in videos_root.glob("*") if p.suffix.lower() in VIDEO_SUFFIXES) if videos_root.is_dir() else [],
        recordings,
        name=lambda p: p.stem,
    )
    background_set = {b.lower() for b in background}
    plans: list[EpisodePlan] = []
    for ann in ann_files:
        rec = ann.stem
        labels = read_labels(ann, mapping)
        cams = folders[rec] or videos[rec]
        if not cams:
            report.skip(rec, f"no frame folder frames/{rec}_<camera>/ (nor video videos/{rec}_<camera>.mp4) for {ann}")
            continue
        n = len(labels)
        cameras = {}
        for cam, entry in sorted(cams.items()):
            if entry.is_dir():
                files = list_images(entry)
                count = len(files)
                opener = lambda fr=files[:n]: iter_images(fr)  # noqa: E731
            else:
                count, _ = probe_video(entry, str(entry))
                opener = lambda p=entry, k=n: select_frames(iter_video(p, str(p)), range(k), str(p))  # noqa: E731
            if count < n:
                raise ImportInputError(
                    entry,
                    f"has {count} frames but {ann} labels {n}",
                    "extract every frame, or cut the annotation to the frames that exist",
                )
            if count > n:
                report.warn(f"{entry}: {count - n} frame(s) after the last labelled one were dropped")
            cameras[cam] = CameraSource(str(entry), opener)
        native = [(lab, s, e) for lab, s, e in runs(labels) if lab.lower() not in background_set]
        plans.append(EpisodePlan(rec, str(ann), cameras, n, [], extra={"runs": [list(r) for r in native]}))

    # Rows may name any annotated recording; those of a skipped recording are then ignored (it is reported).
    rows = rows_by_episode(read_segments_csv(segments_csv), recordings, None, str(ann_dir)) if segments_csv else {}
    assumed = False
    for p in plans:
        native = [tuple(r) for r in p.extra["runs"]]
        by_label: dict[str, list[tuple[str, int, int]]] = {}
        for r in native:
            by_label.setdefault(r[0], []).append(r)
        refined: dict[tuple[str, int, int], PlannedSegment] = {}
        used: dict[str, int] = {}
        for row in rows.get(p.episode_id, []):
            if not row.label:
                raise row.error("no 'label' cell", "name the mapping.txt label of the run this row refines")
            k = used.get(row.label, 0)
            candidates = by_label.get(row.label, [])
            if k >= len(candidates):
                raise row.error(
                    f"episode {p.episode_id} has {len(candidates)} run(s) of label {row.label!r}, "
                    f"this is row {k + 1} for it",
                    "delete the row or correct its label/episode",
                )
            used[row.label] = k + 1
            run = candidates[k]
            refined[run] = segment_from_row(row, canonical_text(row.label), thirds(run[1], run[2]), None)
        for run in native:
            if run in refined:
                p.segments.append(refined[run])
                continue
            default = thirds(run[1], run[2])
            if default is None:
                report.skip(
                    f"{p.episode_id} frames {run[1]}-{run[2] - 1}",
                    f"run of {run[0]!r} has {run[2] - run[1]} frame(s), too few for pre/core/post",
                )
                continue
            assumed = True
            p.segments.append(PlannedSegment(canonical_text(run[0]), default, True, True, "none", p.source, run[1] + 1))
    if assumed:
        report.warn(
            "label runs without a --segments row were imported as successful, with the first third of "
            "the run as pre and the last third as post; give success and phases in a segments CSV"
        )
    return plans, 15.0
