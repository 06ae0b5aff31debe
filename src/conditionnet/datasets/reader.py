"""Read a dataset lazily: headers on demand, frames one at a time per camera."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from .format import DatasetFormatError, DatasetInfo, EpisodeMeta, read_json
from .split import read_split
from .video import iter_frames, read_frames


class Dataset:
    """A dataset directory in the conditionnet format (see docs/dataset_format.md)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        header = self.root / "dataset.json"
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: dataset directory not found")
        if not header.exists():
            raise DatasetFormatError(
                f"{header}: missing; {self.root} is not a conditionnet dataset "
                "(create one with `conditionnet sim generate` or `conditionnet data import`)"
            )
        self.info = DatasetInfo.from_json(read_json(header), str(header))
        self._meta = lru_cache(maxsize=None)(self._load_meta)

    @property
    def episode_ids(self) -> list[str]:
        """Committed episodes (folders with an episode.json), sorted; temporary folders are ignored."""
        folder = self.root / "episodes"
        if not folder.is_dir():
            return []
        return sorted(p.name for p in folder.iterdir() if not p.name.startswith(".") and (p / "episode.json").exists())

    def episode_dir(self, episode_id: str) -> Path:
        return self.root / "episodes" / episode_id

    def _load_meta(self, episode_id: str) -> EpisodeMeta:
        path = self.episode_dir(episode_id) / "episode.json"
        if not path.exists():
            raise KeyError(f"{path}: episode {episode_id!r} not in dataset {self.root}")
        return EpisodeMeta.from_json(read_json(path), str(path))

    def meta(self, episode_id: str) -> EpisodeMeta:
        return self._meta(episode_id)

    def camera_path(self, episode_id: str, camera: str) -> tuple[Path, str]:
        meta = self.meta(episode_id)
        if camera not in meta.cameras:
            raise KeyError(f"episode {episode_id}: no camera {camera!r} (has {', '.join(sorted(meta.cameras))})")
        cam = meta.cameras[camera]
        return self.episode_dir(episode_id) / cam.file, cam.encoding

    def iter_frames(self, episode_id: str, camera: str) -> Iterator[np.ndarray]:
        path, encoding = self.camera_path(episode_id, camera)
        return iter_frames(path, encoding)

    def read_frames(self, episode_id: str, camera: str, indices: Sequence[int]) -> list[np.ndarray]:
        path, encoding = self.camera_path(episode_id, camera)
        return read_frames(path, encoding, indices)

    def split(self) -> dict:
        """The stored split (episode ids under 'train' and 'val')."""
        return read_split(self.root)

    def segments(self, episode_ids: Sequence[str] | None = None):
        """(episode_id, segment_index, Segment) for the given episodes (default: all)."""
        for eid in episode_ids if episode_ids is not None else self.episode_ids:
            for i, seg in enumerate(self.meta(eid).segments):
                yield eid, i, seg

    def __len__(self) -> int:
        return len(self.episode_ids)

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, suite={self.info.suite!r}, episodes={len(self)})"
