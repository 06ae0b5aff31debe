"""Check a dataset directory and report every problem with its episode, field and a fix."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .format import (
    FAILURE_KINDS,
    PHASES,
    DatasetFormatError,
    DatasetInfo,
    EpisodeMeta,
    read_json,
)
from .split import SPLIT_FILE
from .video import iter_frames


@dataclass(frozen=True)
class Problem:
    episode: str  # episode id, or "-" for dataset-wide problems
    field: str
    message: str
    fix: str
    severity: str = "error"  # "error" or "warning"

    def __str__(self) -> str:
        return f"[{self.severity}] episode {self.episode}: {self.field}: {self.message} -> fix: {self.fix}"


def validate_dataset(
    root: str | Path,
    check_frames: bool = True,
    progress: Callable | None = None,
) -> list[Problem]:
    """All problems found in the dataset at `root` (empty list: valid).

    `check_frames` decodes every video to count frames and check their size; without it only the
    metadata is checked (fast).
    """
    root = Path(root)
    problems: list[Problem] = []
    header = root / "dataset.json"
    if not root.is_dir():
        return [Problem("-", "path", f"{root} is not a directory", "pass the dataset folder")]
    if not header.exists():
        return [
            Problem(
                "-",
                "dataset.json",
                f"{header} is missing",
                "create the dataset with `conditionnet sim generate` or `conditionnet data import`",
            )
        ]
    try:
        info = DatasetInfo.from_json(read_json(header), str(header))
    except DatasetFormatError as exc:
        return [Problem("-", "dataset.json", str(exc), "rewrite dataset.json as documented in docs/dataset_format.md")]

    folder = root / "episodes"
    if not folder.is_dir():
        return [Problem("-", "episodes/", f"{folder} is missing", "write episodes with DatasetWriter")]
    entries = sorted(folder.iterdir())
    ids: list[str] = []
    for entry in entries:
        if entry.name.startswith(".tmp-"):
            problems.append(
                Problem(
                    "-",
                    f"episodes/{entry.name}",
                    "left over from an interrupted write",
                    "delete it, or re-run the generator/importer (it resumes)",
                    "warning",
                )
            )
            continue
        if entry.is_dir():
            ids.append(entry.name)
    iterator = progress(ids) if progress else ids
    for eid in iterator:
        problems.extend(_validate_episode(root, info, eid, check_frames))

    split_path = root / SPLIT_FILE
    if split_path.exists():
        try:
            split = read_json(split_path)
            known = set(ids)
            for part in ("train", "val"):
                for eid in split.get(part, []):
                    if eid not in known:
                        problems.append(
                            Problem(
                                eid,
                                f"{SPLIT_FILE}.{part}",
                                "names an episode that does not exist",
                                f"re-create the split with `conditionnet data split {root}`",
                            )
                        )
            overlap = set(split.get("train", [])) & set(split.get("val", []))
            for eid in sorted(overlap):
                problems.append(
                    Problem(
                        eid,
                        SPLIT_FILE,
                        "episode is in both train and val",
                        f"re-create the split with `conditionnet data split {root}`",
                    )
                )
        except DatasetFormatError as exc:
            problems.append(Problem("-", SPLIT_FILE, str(exc), "delete it and run `conditionnet data split`"))
    else:
        problems.append(
            Problem("-", SPLIT_FILE, "no train/val split", f"run `conditionnet data split {root}`", "warning")
        )
    return problems


def _validate_episode(root: Path, info: DatasetInfo, eid: str, check_frames: bool) -> list[Problem]:
    out: list[Problem] = []
    path = root / "episodes" / eid / "episode.json"
    if not path.exists():
        return [Problem(eid, "episode.json", f"{path} is missing", "delete the folder and re-write the episode")]
    try:
        meta = EpisodeMeta.from_json(read_json(path), str(path))
    except DatasetFormatError as exc:
        return [Problem(eid, "episode.json", str(exc), "fix the field as documented in docs/dataset_format.md")]
    except (TypeError, ValueError) as exc:
        return [Problem(eid, "episode.json", f"{path}: {exc}", "fix the field types (num_frames int, fps number)")]
    if meta.episode_id != eid:
        out.append(
            Problem(
                eid,
                "episode_id",
                f"says {meta.episode_id!r} but the folder is {eid!r}",
                "rename the folder or fix episode_id",
            )
        )
    if meta.num_frames <= 0:
        out.append(Problem(eid, "num_frames", f"is {meta.num_frames}", "an episode needs at least one frame"))
    if meta.fps <= 0:
        out.append(Problem(eid, "fps", f"is {meta.fps}", "set the recording rate in frames per second"))

    height, width = info.image_size
    for cam, cinfo in meta.cameras.items():
        field = f"cameras.{cam}"
        if cam not in info.cameras:
            out.append(
                Problem(
                    eid,
                    field,
                    f"unknown camera {cam!r} (dataset.json declares {list(info.cameras)})",
                    "rename the camera or add it to dataset.json 'cameras'",
                )
            )
        if (cinfo.height, cinfo.width) != (height, width):
            out.append(
                Problem(
                    eid,
                    field,
                    f"image size {cinfo.height}x{cinfo.width} differs from the dataset's {height}x{width}",
                    "resize the frames (importers do this) and re-write the episode",
                )
            )
        file = root / "episodes" / eid / cinfo.file
        if not file.exists():
            out.append(Problem(eid, f"{field}.file", f"{file} does not exist", "re-write the episode's frames"))
            continue
        if check_frames:
            out.extend(_check_frames(eid, field, file, cinfo.encoding, meta.num_frames, height, width))
    for cam in info.cameras:
        if cam not in meta.cameras:
            out.append(
                Problem(
                    eid,
                    "cameras",
                    f"camera {cam!r} declared by dataset.json is missing",
                    "record that camera or drop it from dataset.json",
                    "warning",
                )
            )

    if not meta.segments:
        out.append(Problem(eid, "segments", "no action segments", "add at least one segment", "warning"))
    for i, seg in enumerate(meta.segments):
        field = f"segments[{i}]"
        prev_end = None
        for phase in PHASES:
            start, end = getattr(seg, phase)
            if end <= start:
                out.append(
                    Problem(
                        eid,
                        f"{field}.{phase}",
                        f"empty or reversed range [{start}, {end})",
                        "give each phase at least one frame, start < end (end exclusive)",
                    )
                )
            if start < 0 or end > meta.num_frames:
                out.append(
                    Problem(
                        eid,
                        f"{field}.{phase}",
                        f"range [{start}, {end}) outside the episode's {meta.num_frames} frames",
                        f"keep ranges within [0, {meta.num_frames})",
                    )
                )
            if prev_end is not None and start < prev_end:
                out.append(
                    Problem(
                        eid,
                        f"{field}.{phase}",
                        f"overlaps the previous phase (starts at {start}, previous ends at {prev_end})",
                        "order phases pre < core < post without overlap",
                    )
                )
            prev_end = end
        if seg.failure not in FAILURE_KINDS:
            out.append(
                Problem(
                    eid,
                    f"{field}.failure",
                    f"failure kind {seg.failure!r} is not a built-in kind",
                    f"use one of {', '.join(FAILURE_KINDS)} if one fits",
                    "warning",
                )
            )
        if seg.failure == "none" and seg.anomalous:
            out.append(
                Problem(
                    eid,
                    f"{field}.failure",
                    "segment failed but failure kind is 'none'",
                    "name the failure kind (e.g. 'failure' when unknown)",
                    "warning",
                )
            )
    return out


def _check_frames(eid, field, file, encoding, num_frames, height, width) -> list[Problem]:
    count = 0
    bad_shape = None
    try:
        for frame in iter_frames(file, encoding):
            if bad_shape is None and frame.shape != (height, width, 3):
                bad_shape = (count, frame.shape)
            count += 1
    except Exception as exc:  # noqa: BLE001 - any decoder failure means the file is unreadable
        return [
            Problem(
                eid,
                f"{field}.file",
                f"{file} is unreadable after {count} frames: {exc}",
                "re-encode the video (H.264 MP4) or re-write the episode",
            )
        ]
    out = []
    if bad_shape is not None:
        out.append(
            Problem(
                eid,
                f"{field}.file",
                f"frame {bad_shape[0]} has shape {bad_shape[1]}, expected ({height}, {width}, 3)",
                "resize the frames and re-write the episode",
            )
        )
    if count != num_frames:
        kind = "missing frames" if count < num_frames else "extra frames"
        out.append(
            Problem(
                eid,
                f"{field}.file",
                f"{kind}: file has {count}, episode.json says num_frames={num_frames}",
                "re-write the episode, or correct num_frames",
            )
        )
    return out
