"""Write datasets episode by episode; each episode appears atomically or not at all."""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from conditionnet.fileio import write_json_atomic

from .format import (
    CameraInfo,
    DatasetFormatError,
    DatasetInfo,
    EpisodeMeta,
    Segment,
    check_episode_id,
    conditions_from_json,
    read_json,
)
from .video import FrameSink


class EpisodeBuilder:
    """Collects one episode's frames (streamed to disk) and segments; committed by DatasetWriter."""

    def __init__(self, tmp_dir: Path, episode_id: str, info: DatasetInfo, extra: dict[str, Any]):
        self.episode_id = episode_id
        self.extra = dict(extra)
        self._tmp = tmp_dir
        self._info = info
        height, width = info.image_size
        suffix = ".mp4" if info.video == "mp4" else ""
        self._files = {cam: f"{cam}{suffix}" for cam in info.cameras}
        self._sinks = {
            cam: FrameSink(tmp_dir / self._files[cam], info.video, info.fps, width, height) for cam in info.cameras
        }
        self.segments: list[Segment] = []
        self.conditions: dict[str, list[int]] = {}  # optional, see EpisodeMeta.conditions
        self.num_frames = 0

    def add_frame(self, frames: Mapping[str, np.ndarray]) -> int:
        """Append one frame for every camera; returns its index."""
        if set(frames) != set(self._sinks):
            raise ValueError(
                f"episode {self.episode_id}: frame {self.num_frames} has cameras {sorted(frames)}, "
                f"the dataset declares {sorted(self._sinks)}"
            )
        for cam, sink in self._sinks.items():
            sink.write(frames[cam])
        self.num_frames += 1
        return self.num_frames - 1

    def add_segment(self, segment: Segment) -> None:
        self.segments.append(segment)

    def _close(self) -> EpisodeMeta:
        for sink in self._sinks.values():
            sink.close()
        # the reader's check, before anything is committed
        conditions = conditions_from_json(
            {a: list(v) for a, v in self.conditions.items()}, self.num_frames, f"episode {self.episode_id}: conditions"
        )
        height, width = self._info.image_size
        return EpisodeMeta(
            episode_id=self.episode_id,
            num_frames=self.num_frames,
            fps=self._info.fps,
            cameras={
                cam: CameraInfo(file=self._files[cam], width=width, height=height, encoding=self._info.video)
                for cam in self._info.cameras
            },
            segments=tuple(self.segments),
            extra=self.extra,
            conditions=conditions,
        )


class DatasetWriter:
    """Creates (or reopens, for resuming) a dataset directory and writes episodes into it.

    Several processes may write to the same directory at once: each episode is built in a private
    temporary folder and renamed into place, so a reader never sees half an episode.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        suite: str,
        fps: float = 10.0,
        cameras: Sequence[str] = ("front", "side"),
        image_size: tuple[int, int] = (224, 224),
        video: str = "mp4",
        extra: dict[str, Any] | None = None,
    ):
        self.root = Path(root)
        self.info = DatasetInfo(
            suite=suite,
            fps=float(fps),
            cameras=tuple(cameras),
            image_size=(int(image_size[0]), int(image_size[1])),
            video=video,
            extra=dict(extra or {}),
        )
        header = self.root / "dataset.json"
        if header.exists():
            existing = DatasetInfo.from_json(read_json(header), str(header))
            mismatched = [
                name
                for name in ("suite", "fps", "cameras", "image_size", "video")
                if getattr(existing, name) != getattr(self.info, name)
            ]
            if mismatched:
                raise DatasetFormatError(
                    f"{header}: existing dataset differs in {', '.join(mismatched)} "
                    f"({', '.join(f'{n}={getattr(existing, n)!r}' for n in mismatched)}); "
                    "write to a new directory or use the same settings to resume"
                )
            self.info = existing
        else:
            self.root.mkdir(parents=True, exist_ok=True)
            write_json_atomic(header, self.info.to_json())
        (self.root / "episodes").mkdir(exist_ok=True)

    def episode_dir(self, episode_id: str) -> Path:
        return self.root / "episodes" / check_episode_id(episode_id)

    def has_episode(self, episode_id: str) -> bool:
        return (self.episode_dir(episode_id) / "episode.json").exists()

    @contextmanager
    def episode(self, episode_id: str, extra: dict[str, Any] | None = None) -> Iterator[EpisodeBuilder]:
        """Build one episode; it is committed on a clean exit and discarded on an exception."""
        final = self.episode_dir(episode_id)
        if final.exists():
            raise FileExistsError(
                f"{final}: episode {episode_id!r} already exists; skip it (has_episode) or delete the folder"
            )
        tmp = self.root / "episodes" / f".tmp-{episode_id}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir(parents=True)
        try:
            builder = EpisodeBuilder(tmp, episode_id, self.info, extra or {})
            yield builder
            meta = builder._close()
            if meta.num_frames == 0:
                raise ValueError(f"episode {episode_id}: no frames were added")
            write_json_atomic(tmp / "episode.json", meta.to_json())
            os.rename(tmp, final)  # atomic on POSIX; fails if another writer won the race
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def write_episode(
        self,
        episode_id: str,
        frames: Iterator[Mapping[str, np.ndarray]],
        segments: Sequence[Segment],
        extra: dict[str, Any] | None = None,
    ) -> None:
        """Convenience: write a whole episode from an iterable of per-camera frame dicts."""
        with self.episode(episode_id, extra) as ep:
            for frame in frames:
                ep.add_frame(frame)
            for seg in segments:
                ep.add_segment(seg)

    def write_split(self, seed: int = 0, train_ratio: float = 0.7) -> dict[str, Any]:
        from .reader import Dataset
        from .split import make_split, write_split

        split = make_split(Dataset(self.root), seed=seed, train_ratio=train_ratio)
        write_split(self.root, split)
        return split
