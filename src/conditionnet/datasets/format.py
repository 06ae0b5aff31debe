"""The on-disk dataset format (version 1): typed records and their JSON (de)serialisation.

Layout (see docs/dataset_format.md):

    DIR/dataset.json                      format, version, suite, fps, cameras, image size, video codec
    DIR/split.json                        seeded stratified train/val split of episode ids
    DIR/episodes/<episode_id>/episode.json  frames, cameras, action segments, free-form `extra`
    DIR/episodes/<episode_id>/<camera>.mp4  one video per camera (or <camera>/000000.png ... frames)

Frame ranges are half-open `[start, end)` indices into the episode's frames, shared by all cameras.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

FORMAT_NAME = "conditionnet-dataset"
FORMAT_VERSION = 1

#: Condition classes predicted by ConditionNET, in logit order.
CONDITION_CLASSES: tuple[str, ...] = ("precondition", "effect", "unsatisfied")
PRECONDITION, EFFECT, UNSATISFIED = 0, 1, 2
UNKNOWN_CONDITION = -1  # in EpisodeMeta.conditions: the state was not measured at that frame

#: Known failure kinds; importers and suites may add their own (any lowercase identifier is accepted).
FAILURE_KINDS: tuple[str, ...] = (
    "none",
    "grasp_miss",
    "drop",
    "spill",
    "missing_object",
    "knocked_over",
    "cup_missing",
    "dirt_left",
    "topple",
    "pushed",
    "stopped_short",  # a push that ended before its mark (tabletop)
    "overshoot",  # a push that ran past its mark
    "off_line",  # a push that left its line
    "outside_box",  # an object put beside a box rather than in it
    "failure",  # unspecified failure (e.g. imported data that only says success/failure)
)

PHASES: tuple[str, ...] = ("pre", "core", "post")
VIDEO_ENCODINGS: tuple[str, ...] = ("mp4", "png")
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_FAILURE_RE = re.compile(r"^[a-z][a-z0-9_]*$")


class DatasetFormatError(ValueError):
    """A dataset file is malformed; the message names the file, the field and how to fix it."""


def check_episode_id(episode_id: str) -> str:
    if not isinstance(episode_id, str) or not _ID_RE.match(episode_id):
        raise DatasetFormatError(
            f"episode id {episode_id!r} is not valid: use letters, digits, '_', '-', '.' "
            "and start with a letter or digit"
        )
    return episode_id


@dataclass(frozen=True)
class Segment:
    """One action inside an episode, with its pre/core/post phases as half-open frame ranges."""

    action: str
    pre: tuple[int, int]
    core: tuple[int, int]
    post: tuple[int, int]
    success: bool = True
    precondition_met: bool = True
    failure: str = "none"

    @property
    def anomalous(self) -> bool:
        """The paper's anomaly: the action failed or could not proceed."""
        return not (self.success and self.precondition_met)

    def phase_of(self, frame: int) -> str | None:
        for name in PHASES:
            start, end = getattr(self, name)
            if start <= frame < end:
                return name
        return None

    def frame_labels(self) -> dict[int, int]:
        """Per-frame condition label (index into CONDITION_CLASSES); core frames carry none."""
        labels: dict[int, int] = {}
        pre_label = PRECONDITION if self.precondition_met else UNSATISFIED
        post_label = EFFECT if self.success else UNSATISFIED
        labels.update({f: pre_label for f in range(*self.pre)})
        labels.update({f: post_label for f in range(*self.post)})
        return labels

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        for name in PHASES:
            data[name] = list(data[name])
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str = "segment") -> Segment:
        if not isinstance(data, dict):
            raise DatasetFormatError(f"{where}: expected an object, got {type(data).__name__}")
        missing = [k for k in ("action", "pre", "core", "post") if k not in data]
        if missing:
            raise DatasetFormatError(f"{where}: missing field(s) {', '.join(missing)}")
        ranges = {}
        for name in PHASES:
            value = data[name]
            if (
                not isinstance(value, (list, tuple))
                or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            ):
                raise DatasetFormatError(f"{where}.{name}: expected [start, end] integer frame indices, got {value!r}")
            ranges[name] = (int(value[0]), int(value[1]))
        for flag in ("success", "precondition_met"):
            if flag in data and not isinstance(data[flag], bool):
                raise DatasetFormatError(f"{where}.{flag}: expected true/false, got {data[flag]!r}")
        action = data["action"]
        if not isinstance(action, str) or not action.strip():
            raise DatasetFormatError(f"{where}.action: expected a non-empty action sentence")
        failure = data.get("failure", "none")
        if not isinstance(failure, str) or not _FAILURE_RE.match(failure):
            raise DatasetFormatError(
                f"{where}.failure: {failure!r} is not a failure kind; use a lowercase identifier "
                f"such as {', '.join(FAILURE_KINDS[:6])}"
            )
        return cls(
            action=" ".join(action.split()),
            pre=ranges["pre"],
            core=ranges["core"],
            post=ranges["post"],
            success=bool(data.get("success", True)),
            precondition_met=bool(data.get("precondition_met", True)),
            failure=failure,
        )


@dataclass(frozen=True)
class CameraInfo:
    """One camera stream of an episode: its file (relative to the episode folder) and frame size."""

    file: str
    width: int
    height: int
    encoding: str = "mp4"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str) -> CameraInfo:
        try:
            info = cls(
                file=str(data["file"]),
                width=int(data["width"]),
                height=int(data["height"]),
                encoding=str(data.get("encoding", "mp4")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetFormatError(f"{where}: needs file, width, height ({exc})") from None
        if info.encoding not in VIDEO_ENCODINGS:
            raise DatasetFormatError(
                f"{where}.encoding: {info.encoding!r} unknown; use one of {', '.join(VIDEO_ENCODINGS)}"
            )
        return info


@dataclass(frozen=True)
class EpisodeMeta:
    """Everything about an episode except its pixels."""

    episode_id: str
    num_frames: int
    fps: float
    cameras: dict[str, CameraInfo]
    segments: tuple[Segment, ...]
    extra: dict[str, Any] = field(default_factory=dict)
    #: Optional measured state of every task action at every frame: action -> one class index per frame
    #: (CONDITION_CLASSES order, UNKNOWN_CONDITION where not measured). Only a simulator can write it; the
    #: training sampler uses it to label frames for actions other than the segment's own.
    conditions: dict[str, tuple[int, ...]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        data = {
            "episode_id": self.episode_id,
            "num_frames": self.num_frames,
            "fps": self.fps,
            "cameras": {name: cam.to_json() for name, cam in self.cameras.items()},
            "segments": [s.to_json() for s in self.segments],
            "extra": self.extra,
        }
        if self.conditions:  # absent, not empty, so episodes without it keep their bytes
            data["conditions"] = {a: list(v) for a, v in self.conditions.items()}
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str) -> EpisodeMeta:
        if not isinstance(data, dict):
            raise DatasetFormatError(f"{where}: expected a JSON object")
        for key in ("episode_id", "num_frames", "fps", "cameras", "segments"):
            if key not in data:
                raise DatasetFormatError(f"{where}: missing field '{key}'")
        if not isinstance(data["cameras"], dict) or not data["cameras"]:
            raise DatasetFormatError(f"{where}.cameras: expected a non-empty object camera -> file")
        if not isinstance(data["segments"], list):
            raise DatasetFormatError(f"{where}.segments: expected a list")
        return cls(
            episode_id=str(data["episode_id"]),
            num_frames=int(data["num_frames"]),
            fps=float(data["fps"]),
            cameras={str(k): CameraInfo.from_json(v, f"{where}.cameras.{k}") for k, v in data["cameras"].items()},
            segments=tuple(Segment.from_json(s, f"{where}.segments[{i}]") for i, s in enumerate(data["segments"])),
            extra=dict(data.get("extra") or {}),
            conditions=conditions_from_json(data.get("conditions"), int(data["num_frames"]), f"{where}.conditions"),
        )


def conditions_from_json(data: Any, num_frames: int, where: str) -> dict[str, tuple[int, ...]]:
    """`EpisodeMeta.conditions` from its JSON form, checked (the writer checks with it too)."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise DatasetFormatError(f"{where}: expected an object action -> list of per-frame classes, or leave it out")
    allowed = {UNKNOWN_CONDITION, PRECONDITION, EFFECT, UNSATISFIED}
    out = {}
    for action, values in data.items():
        if not isinstance(values, list) or len(values) != num_frames:
            raise DatasetFormatError(
                f"{where}.{action}: expected a list of {num_frames} per-frame classes (one class per frame), "
                f"got {type(values).__name__} of length {len(values) if isinstance(values, list) else '-'}"
            )
        bad = next((v for v in values if isinstance(v, bool) or v not in allowed), None)
        if bad is not None:
            raise DatasetFormatError(
                f"{where}.{action}: {bad!r} is not a class; use 0 precondition, 1 effect, 2 unsatisfied, "
                f"{UNKNOWN_CONDITION} not measured"
            )
        out[" ".join(str(action).split())] = tuple(int(v) for v in values)
    return out


@dataclass(frozen=True)
class DatasetInfo:
    """The dataset-wide header, `dataset.json`."""

    suite: str
    fps: float
    cameras: tuple[str, ...]
    image_size: tuple[int, int]  # (height, width)
    video: str = "mp4"
    version: int = FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": self.version,
            "suite": self.suite,
            "fps": self.fps,
            "cameras": list(self.cameras),
            "image_size": list(self.image_size),
            "video": self.video,
            "extra": self.extra,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str) -> DatasetInfo:
        if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
            raise DatasetFormatError(
                f"{where}: not a conditionnet dataset (field 'format' must be {FORMAT_NAME!r}); "
                "create datasets with `conditionnet sim generate` or `conditionnet data import`"
            )
        version = data.get("version")
        if version != FORMAT_VERSION:
            raise DatasetFormatError(
                f"{where}.version: {version!r} is not supported (this conditionnet reads version "
                f"{FORMAT_VERSION}); re-create or convert the dataset"
            )
        try:
            size = tuple(int(v) for v in data["image_size"])
            if len(size) != 2:
                raise ValueError
            return cls(
                suite=str(data["suite"]),
                fps=float(data["fps"]),
                cameras=tuple(str(c) for c in data["cameras"]),
                image_size=size,  # type: ignore[arg-type]
                video=str(data.get("video", "mp4")),
                version=int(version),
                extra=dict(data.get("extra") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetFormatError(
                f"{where}: needs suite, fps, cameras and image_size [height, width] ({exc!r})"
            ) from None


def read_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
