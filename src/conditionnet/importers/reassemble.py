"""REASSEMBLE HDF5 recordings (TU Wien ASL): one `<date_time>.h5` file per episode.

    /<camera>                    MP4-encoded video as an opaque byte string (hama1, hama2, hand, capture_node)
    /<camera>_audio              MP3 audio (ignored)
    /timestamps/<camera>         one time (s) per video frame, shape N or N x 1
    /segments_info/<i>/{start, end, success, text}       high-level action i (times in the timestamps' clock)
    /segments_info/<i>/low_level/<j>/{start, end, success, text}   its low-level skills ("Grasp", "Lift", ...)

Frames follow the reference camera (the first camera imported); other cameras take their frame nearest in
time. A segment covers the reference frames with start <= t <= end. With `level="low"` (default) every
low-level skill becomes an action segment, its text the skill verb plus the high-level object
(`grasp round peg 1`); a high-level action without low-level skills is kept whole. `No action.` is skipped.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ImportInputError
from .frames import iter_video, probe_video, select_frames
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
from .timing import estimate_fps

LEVELS = ("low", "high", "both")


def _is_video(ds) -> bool:
    import h5py

    return isinstance(ds, h5py.Dataset) and ds.shape == () and ds.dtype.kind in ("V", "S", "O")


def _blob(path: Path, key: str) -> bytes:
    import h5py

    with h5py.File(path, "r") as f:
        value = f[key][()]
    return value.tobytes() if isinstance(value, np.void) else bytes(value)


def _scalar(group, name: str, file: Path) -> Any:
    if name not in group:
        raise ImportInputError(
            file, f"{group.name}/{name} is missing", "every segment needs start, end, success and text datasets"
        )
    value = group[name][()]
    if isinstance(value, np.ndarray):
        value = value.reshape(-1)[0] if value.size else None
    if isinstance(value, (bytes, np.bytes_)):
        value = bytes(value).decode("utf-8")
    return value


def _low_level(group):
    for key in group:
        if key.lower() == "low_level":
            return group[key]
    return None


def _sorted_keys(group) -> list[str]:
    return sorted(group.keys(), key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))


def _files(src: Path) -> list[Path]:
    if src.is_file():
        return [src]
    if not src.is_dir():
        raise ImportInputError(src, "not found", "pass a REASSEMBLE .h5 file or a folder of them")
    files = sorted(p for p in src.rglob("*.h5"))
    if not files:
        raise ImportInputError(src, "holds no .h5 files", "pass the folder with the REASSEMBLE recordings")
    return files


def plan(
    src: Path, segments_csv: Path | None, report: ImportReport, cameras: Sequence[str] | None = None, level: str = "low"
) -> tuple[list[EpisodePlan], float | None]:
    import h5py

    if level not in LEVELS:
        raise ImportInputError(src, f"level {level!r} unknown", f"use one of {', '.join(LEVELS)}")
    plans = []
    natives: dict[str, list[tuple[str, PlannedSegment | None, tuple[int, int]]]] = {}
    for path in _files(src):
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise ImportInputError(
                path, f"unreadable HDF5 file ({exc})", "re-download or re-export the recording"
            ) from None
        with f:
            videos = [k for k in f.keys() if not k.endswith("_audio") and _is_video(f[k])]
            if "timestamps" not in f or "segments_info" not in f:
                raise ImportInputError(
                    path, "lacks /timestamps or /segments_info", "this is not a REASSEMBLE recording"
                )
            stamps = {}
            for cam in videos:
                if cam not in f["timestamps"]:
                    report.warn(f"{path}: camera {cam} has no /timestamps/{cam}; not imported")
                    continue
                stamps[cam] = np.asarray(f["timestamps"][cam][()], dtype=np.float64).reshape(-1)
            usable = [c for c in (cameras or sorted(stamps, key=lambda c: (c != "hama1", c))) if c in stamps]
            if not usable:
                report.skip(
                    str(path),
                    f"none of the cameras {', '.join(cameras or videos) or '(none)'} has a video and timestamps",
                )
                continue
            ref = usable[0]
            counts = {}
            for cam in usable:
                n_video, _ = probe_video(_blob(path, cam), f"{path}:/{cam}")
                n = min(n_video, stamps[cam].size)
                if n_video != stamps[cam].size:
                    report.warn(f"{path}: /{cam} has {n_video} frames but {stamps[cam].size} timestamps; using {n}")
                counts[cam] = n
            t_ref = stamps[ref][: counts[ref]]
            if t_ref.size == 0 or np.any(np.diff(t_ref) < 0):
                raise ImportInputError(
                    path,
                    f"/timestamps/{ref} is empty or not increasing",
                    "repair the timestamps of the reference camera or pick another with --cameras",
                )
            sources = {}
            for cam in usable:
                if cam == ref:
                    idx = list(range(t_ref.size))
                else:
                    t = stamps[cam][: counts[cam]]
                    right = np.searchsorted(t, t_ref).clip(0, t.size - 1)
                    left = (right - 1).clip(0, t.size - 1)
                    near = np.where(np.abs(t[left] - t_ref) <= np.abs(t[right] - t_ref), left, right)
                    idx = np.maximum.accumulate(near).tolist()
                name = f"{path}:/{cam}"
                sources[cam] = CameraSource(
                    name, lambda p=path, c=cam, i=idx, nm=name: select_frames(iter_video(_blob(p, c), nm), i, nm)
                )

            def frames_of(start: float, end: float, where: str) -> tuple[int, int]:
                s = int(np.searchsorted(t_ref, start, side="left"))
                e = int(np.searchsorted(t_ref, end, side="right"))
                if s >= t_ref.size or e <= s:
                    raise ImportInputError(
                        path,
                        f"{where}: [{start:.3f}, {end:.3f}] s is beyond the last frame of /{ref} "
                        f"(frames span {t_ref[0]:.3f}..{t_ref[-1]:.3f} s)",
                        "correct the segment times, or import another camera with --cameras",
                    )
                return s, e

            eid = path.stem
            native: list[tuple[str, PlannedSegment | None, tuple[int, int]]] = []
            info = f["segments_info"]
            for i in _sorted_keys(info):
                g = info[i]
                where = f"/segments_info/{i}"
                text = str(_scalar(g, "text", path))
                if canonical_text(text) in ("no action", ""):
                    report.skip(f"{path}:{where}", f"{text!r} is not an action")
                    continue
                low = _low_level(g)
                words = canonical_text(text).split()
                obj = " ".join(words[1:])
                entries = []
                if level in ("high", "both") or low is None or len(low) == 0:
                    entries.append((i, text, g, where))
                if level in ("low", "both") and low is not None:
                    for j in _sorted_keys(low):
                        sub_text = str(_scalar(low[j], "text", path))
                        entries.append(
                            (
                                f"{i}/{j}",
                                f"{canonical_text(sub_text)} {obj}".strip(),
                                low[j],
                                f"{where}/{low.name.rsplit('/', 1)[-1]}/{j}",
                            )
                        )
                for key, action, grp, at in entries:
                    rng = frames_of(float(_scalar(grp, "start", path)), float(_scalar(grp, "end", path)), at)
                    ok = bool(_scalar(grp, "success", path))
                    default = thirds(*rng)
                    seg = (
                        None
                        if default is None
                        else PlannedSegment(
                            canonical_text(action), default, ok, True, "none" if ok else "failure", f"{path}:{at}", None
                        )
                    )
                    native.append((key, seg, rng))
            natives[eid] = native
            plans.append(
                EpisodePlan(
                    eid,
                    str(path),
                    sources,
                    int(t_ref.size),
                    [],
                    timestamps=t_ref.tolist(),
                    source_fps=estimate_fps(t_ref),
                    extra={"reference_camera": ref, "level": level},
                )
            )

    rows = (
        rows_by_episode(
            read_segments_csv(segments_csv),
            [p.episode_id for p in plans],
            None,
            "the .h5 files (episode = file name without .h5)",
        )
        if segments_csv
        else {}
    )
    assumed = False
    for p in plans:
        by_key = {key: (seg, rng) for key, seg, rng in natives[p.episode_id]}
        refined = {}
        for row in rows.get(p.episode_id, []):
            if not row.label or row.label not in by_key:
                raise row.error(
                    f"label {row.label!r} names no segment of {p.episode_id}",
                    f"use a segment index such as {', '.join(list(by_key)[:4])} ('3/1' = low-level 1 of 3)",
                )
            seg, rng = by_key[row.label]
            base = seg.action if seg else None
            refined[row.label] = segment_from_row(row, base, thirds(*rng), seg.success if seg else None)
        for key, seg, rng in natives[p.episode_id]:
            if key in refined:
                p.segments.append(refined[key])
            elif seg is None:
                report.skip(
                    f"{p.source}:/segments_info/{key}", f"{rng[1] - rng[0]} frame(s): too few for pre/core/post"
                )
            else:
                assumed = True
                p.segments.append(seg)
    if assumed:
        report.warn(
            "REASSEMBLE segments carry no phase boundaries: pre is the first third of each segment's "
            "frames and post the last third; give boundaries in a segments CSV (label = segment index)"
        )
    return plans, None
