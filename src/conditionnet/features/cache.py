"""On-disk cache of frozen image-encoder tokens, one safetensors shard per (episode, camera).

Layout::

    DIR/features/<sha256(cache_key)[:16]>/
        index.json                              cache key, encoder description, one entry per shard
        shards/<episode>__<camera>.safetensors  tokens (N, 257, 384) float16, frames (N,) int64

The directory name derives from the encoder's ``cache_key`` (name, weights digest, image size, dtype,
preprocessing version), so a different encoder, weights, size or dtype never reads stale tokens.
Each shard also records a fingerprint of its episode (episode.json digest + video size): a
re-generated episode is recomputed. Shards and the index are written atomically (temp file +
rename); the shards are the truth and the index is rebuilt from their headers, so a build killed at
any point resumes where it stopped and loses at most the shard in progress.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import torch

from conditionnet.fileio import atomic_path

log = logging.getLogger(__name__)

FORMAT_NAME = "conditionnet-features"
FORMAT_VERSION = 1
FEATURES_DIRNAME = "features"


class FeaturesMissingError(FileNotFoundError):
    """Requested features were never computed (or are stale); the message says how to compute them."""


@dataclass
class BuildStats:
    shards_written: int = 0
    shards_skipped: int = 0
    frames_encoded: int = 0
    frames_reused: int = 0
    seconds: float = 0.0
    encode_seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames_encoded / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> str:
        return (
            f"encoded {self.frames_encoded} frames in {self.seconds:.1f} s "
            f"({self.frames_per_second:.2f} frames/s end to end, decode included); "
            f"reused {self.frames_reused} cached frames; wrote {self.shards_written} shards, "
            f"{self.shards_skipped} already complete"
        )


@dataclass
class _Entry:
    episode_id: str
    camera: str
    file: str  # relative to the cache dir
    fingerprint: str
    frames: list[int] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "episode_id": self.episode_id,
            "camera": self.camera,
            "file": self.file,
            "fingerprint": self.fingerprint,
            "num_frames": len(self.frames),
        }


def key_hash(cache_key: str) -> str:
    return hashlib.sha256(cache_key.encode()).hexdigest()[:16]


def cache_dir_for(data_dir: str | os.PathLike, cache_key: str) -> Path:
    return Path(data_dir) / FEATURES_DIRNAME / key_hash(cache_key)


def episode_fingerprint(ds, episode_id: str, camera: str) -> str:
    """Changes when the episode's metadata or this camera's frames file is replaced."""
    h = hashlib.sha256()
    h.update((ds.episode_dir(episode_id) / "episode.json").read_bytes())
    path, encoding = ds.camera_path(episode_id, camera)
    if path.is_dir():
        h.update(str(sum(1 for _ in path.glob("*.png"))).encode())
        h.update(str(sum(p.stat().st_size for p in path.glob("*.png"))).encode())
    elif path.exists():
        h.update(str(path.stat().st_size).encode())
    h.update(camera.encode() + encoding.encode())
    return h.hexdigest()[:24]


def labelled_frames(meta) -> list[int]:
    """Frames in some segment's pre or post phase (the frames that carry a condition label)."""
    frames: set[int] = set()
    for seg in meta.segments:
        frames.update(seg.frame_labels())
    return sorted(f for f in frames if 0 <= f < meta.num_frames)


def _shard_name(episode_id: str, camera: str) -> str:
    return f"shards/{episode_id}__{camera}.safetensors"


def _atomic_write_bytes(path: Path, write) -> None:
    with atomic_path(path) as tmp:
        write(str(tmp))


def _atomic_write_json(path: Path, data) -> None:
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1)
            fh.write("\n")

    _atomic_write_bytes(path, write)


class FeatureCache:
    """Read access to cached tokens; `build` computes what is missing."""

    def __init__(self, root: Path, cache_key: str, entries: dict[tuple[str, str], _Entry], encoder_info: dict):
        self.root = Path(root)
        self.cache_key = cache_key
        self.encoder_info = encoder_info
        self._entries = entries
        self._rows: dict[tuple[str, str], dict[int, int]] = {
            k: {f: i for i, f in enumerate(e.frames)} for k, e in entries.items()
        }
        self._handles: dict[tuple[str, str], object] = {}
        self.build_stats: BuildStats | None = None

    # -- construction ---------------------------------------------------------------------
    @staticmethod
    def _scan(root: Path, cache_key: str) -> dict[tuple[str, str], _Entry]:
        """Read every shard header (cheap: no tensor data) into entries."""
        from safetensors import safe_open

        entries: dict[tuple[str, str], _Entry] = {}
        shard_dir = root / "shards"
        if not shard_dir.is_dir():
            return entries
        for path in sorted(shard_dir.glob("*.safetensors")):
            try:
                with safe_open(str(path), framework="pt") as f:
                    meta = f.metadata() or {}
                    frames = f.get_tensor("frames").tolist()
                if meta.get("cache_key") != cache_key:
                    log.warning("ignoring shard %s written for another encoder (%s)", path, meta.get("cache_key"))
                    continue
                e = _Entry(meta["episode_id"], meta["camera"], str(path.relative_to(root)), meta["fingerprint"], frames)
            except Exception as exc:  # noqa: BLE001 - a torn/foreign file is recomputed, not fatal
                log.warning("ignoring unreadable feature shard %s (%s)", path, exc)
                continue
            entries[(e.episode_id, e.camera)] = e
        return entries

    @staticmethod
    def _write_index(root: Path, cache_key: str, encoder_info: dict, entries: dict[tuple[str, str], _Entry]) -> None:
        _atomic_write_json(
            root / "index.json",
            {
                "format": FORMAT_NAME,
                "version": FORMAT_VERSION,
                "cache_key": cache_key,
                "encoder": encoder_info,
                "tokens_shape": [encoder_info.get("num_tokens"), encoder_info.get("dim")],
                "dtype": "float16",
                "entries": [e.to_json() for _, e in sorted(entries.items())],
            },
        )

    @classmethod
    def open(cls, data_dir: str | os.PathLike, encoder, require: str | None = "labelled") -> "FeatureCache":
        """Open the features of ``encoder`` (an ImageEncoder or its cache_key) under ``data_dir``.

        ``require``: "labelled" (default) / "all" check that every labelled / every frame of every
        episode is present and current; None opens whatever is there.
        """
        cache_key = encoder if isinstance(encoder, str) else encoder.cache_key
        data_dir = Path(data_dir)
        root = cache_dir_for(data_dir, cache_key)
        flag = " --all-frames" if require == "all" else ""
        hint = f"run `conditionnet features {data_dir}{flag}` with the same encoder settings (--dtype, --weights)"
        index = root / "index.json"
        if not index.exists():
            others = sorted(
                json.loads((p / "index.json").read_text()).get("cache_key", "?")
                for p in (data_dir / FEATURES_DIRNAME).glob("*")
                if (p / "index.json").exists()
            ) if (data_dir / FEATURES_DIRNAME).is_dir() else []
            found = f"; found features only for: {', '.join(others)}" if others else ""
            raise FeaturesMissingError(f"no cached features for encoder {cache_key} in {root}{found}; {hint}")
        data = json.loads(index.read_text())
        if data.get("format") != FORMAT_NAME or data.get("version") != FORMAT_VERSION:
            raise FeaturesMissingError(f"{index}: not a version-{FORMAT_VERSION} feature index; {hint}")
        if data.get("cache_key") != cache_key:
            raise FeaturesMissingError(f"{index}: written for {data.get('cache_key')}, not {cache_key}; {hint}")
        entries = cls._scan(root, cache_key)
        cache = cls(root, cache_key, entries, data.get("encoder", {}))
        if require is not None:
            from conditionnet.datasets import Dataset

            missing = cache.missing(Dataset(data_dir), all_frames=(require == "all"))
            if missing:
                n = sum(len(v) for v in missing.values())
                eids = sorted({eid for eid, _ in missing})
                raise FeaturesMissingError(
                    f"features in {root} are incomplete or stale: {n} frames of {len(eids)} episodes missing "
                    f"(e.g. {', '.join(eids[:3])}); {hint}"
                )
        return cache

    @classmethod
    def build(
        cls,
        data_dir: str | os.PathLike,
        encoder,
        batch_size: int = 32,
        progress: bool = True,
        all_frames: bool = False,
        episode_ids: Iterable[str] | None = None,
    ) -> "FeatureCache":
        """Compute the tokens of every labelled frame (or every frame) not cached yet; resumable."""
        from conditionnet.datasets import Dataset

        t0 = time.perf_counter()
        ds = Dataset(data_dir)
        cache_key = encoder.cache_key
        root = cache_dir_for(data_dir, cache_key)
        root.mkdir(parents=True, exist_ok=True)
        info = encoder.describe()
        cls._remove_stale_temp_files(root)
        entries = cls._scan(root, cache_key)
        cls._write_index(root, cache_key, info, entries)  # marks the dir as ours before any long work

        # Plan first (metadata only) so the progress bar knows the total.
        plan = []
        stats = BuildStats()
        for eid in episode_ids if episode_ids is not None else ds.episode_ids:
            meta = ds.meta(eid)
            needed = list(range(meta.num_frames)) if all_frames else labelled_frames(meta)
            for camera in meta.cameras:
                fp = episode_fingerprint(ds, eid, camera)
                old = entries.get((eid, camera))
                have = set(old.frames) if old is not None and old.fingerprint == fp else set()
                todo = sorted(set(needed) - have)
                if todo:
                    plan.append((eid, camera, fp, todo, old if have else None))
                else:
                    stats.shards_skipped += 1

        from tqdm.auto import tqdm

        bar = tqdm(total=sum(len(p[3]) for p in plan), unit="frame", desc="features", disable=not progress)
        try:
            for eid, camera, fp, todo, old in plan:
                new_frames, new_tokens = cls._encode_frames(ds, eid, camera, todo, encoder, batch_size, bar, stats)
                frames, tokens = new_frames, new_tokens
                if old is not None:  # keep what is cached (e.g. labelled frames when adding --all-frames)
                    from safetensors.torch import load_file

                    prev = load_file(str(root / old.file))
                    frames = torch.cat([prev["frames"], new_frames])
                    tokens = torch.cat([prev["tokens"], new_tokens])
                    stats.frames_reused += len(prev["frames"])
                    order = torch.argsort(frames)
                    frames, tokens = frames[order], tokens[order]
                entry = _Entry(eid, camera, _shard_name(eid, camera), fp, frames.tolist())
                cls._write_shard(root / entry.file, frames, tokens, cache_key, entry)
                entries[(eid, camera)] = entry
                cls._write_index(root, cache_key, info, entries)
                stats.shards_written += 1
        finally:
            bar.close()
        stats.seconds = time.perf_counter() - t0
        cache = cls(root, cache_key, entries, info)
        cache.build_stats = stats
        log.info("features %s: %s", cache_key, stats.summary())
        return cache

    @staticmethod
    def _remove_stale_temp_files(root: Path, older_than_s: float = 600.0) -> None:
        """Temp files of a killed run; recent ones may belong to a concurrent build and are kept."""
        now = time.time()
        for tmp in list(root.glob(".*.tmp")) + list((root / "shards").glob(".*.tmp")):
            try:
                if now - tmp.stat().st_mtime > older_than_s:
                    tmp.unlink()
            except FileNotFoundError:
                pass

    @staticmethod
    def _encode_frames(ds, eid, camera, todo, encoder, batch_size, bar, stats) -> tuple[torch.Tensor, torch.Tensor]:
        """Stream the camera's frames once (video decode is sequential) and encode the wanted ones."""
        wanted = set(todo)
        last = todo[-1]
        out_frames: list[int] = []
        out_tokens: list[torch.Tensor] = []
        batch: list[np.ndarray] = []
        batch_idx: list[int] = []

        def flush():
            t = time.perf_counter()
            out_tokens.append(encoder.encode(batch, batch_size=batch_size).to("cpu", torch.float16))
            stats.encode_seconds += time.perf_counter() - t
            out_frames.extend(batch_idx)
            stats.frames_encoded += len(batch)
            bar.update(len(batch))
            batch.clear()
            batch_idx.clear()

        for i, frame in enumerate(ds.iter_frames(eid, camera)):
            if i > last:
                break
            if i in wanted:
                batch.append(frame)
                batch_idx.append(i)
                if len(batch) == batch_size:
                    flush()
        if batch:
            flush()
        got = set(out_frames)
        if got != wanted:
            raise FeaturesMissingError(
                f"episode {eid} camera {camera}: frames {sorted(wanted - got)[:5]} could not be read "
                f"(video shorter than episode.json's num_frames?); check it with `conditionnet data validate`"
            )
        return torch.tensor(out_frames, dtype=torch.int64), torch.cat(out_tokens)

    @staticmethod
    def _write_shard(path: Path, frames: torch.Tensor, tokens: torch.Tensor, cache_key: str, entry: _Entry) -> None:
        from safetensors.torch import save_file

        meta = {
            "format": FORMAT_NAME,
            "cache_key": cache_key,
            "episode_id": entry.episode_id,
            "camera": entry.camera,
            "fingerprint": entry.fingerprint,
        }
        tensors = {"frames": frames.contiguous(), "tokens": tokens.to(torch.float16).contiguous()}
        _atomic_write_bytes(path, lambda tmp: save_file(tensors, tmp, metadata=meta))

    # -- reading ----------------------------------------------------------------------------
    def _handle(self, key: tuple[str, str]):
        h = self._handles.get(key)
        if h is None:
            from safetensors import safe_open

            h = safe_open(str(self.root / self._entries[key].file), framework="pt")  # memory-mapped
            self._handles[key] = h
        return h

    def _row(self, episode_id: str, camera: str, frame: int) -> int:
        rows = self._rows.get((episode_id, camera))
        if rows is None or frame not in rows:
            raise KeyError(
                f"no cached tokens for episode {episode_id!r} camera {camera!r} frame {frame} in {self.root}; "
                "run `conditionnet features DIR` (add --all-frames for unlabelled frames)"
            )
        return rows[frame]

    def has(self, episode_id: str, camera: str, frame: int) -> bool:
        rows = self._rows.get((episode_id, camera))
        return rows is not None and frame in rows

    def tokens(self, episode_id: str, camera: str, frame: int) -> torch.Tensor:
        """float16 (257, 384) tokens of one frame; token 0 is cls."""
        row = self._row(episode_id, camera, frame)
        return self._handle((episode_id, camera)).get_slice("tokens")[row]

    def tokens_many(self, episode_id: str, camera: str, frames: Iterable[int]) -> torch.Tensor:
        """float16 (N, 257, 384) for several frames of one episode-camera, in the given order."""
        frames = list(frames)
        rows = [self._row(episode_id, camera, f) for f in frames]
        if not rows:
            n, d = self.encoder_info.get("num_tokens", 257), self.encoder_info.get("dim", 384)
            return torch.empty(0, n, d, dtype=torch.float16)
        lo, hi = min(rows), max(rows) + 1
        block = self._handle((episode_id, camera)).get_slice("tokens")[lo:hi]
        return block[torch.tensor(rows) - lo]

    def frames(self, episode_id: str, camera: str) -> list[int]:
        e = self._entries.get((episode_id, camera))
        return list(e.frames) if e else []

    def keys(self) -> Iterator[tuple[str, str, int]]:
        """(episode_id, camera, frame) of every cached frame."""
        for (eid, cam), e in sorted(self._entries.items()):
            for f in e.frames:
                yield eid, cam, f

    def __len__(self) -> int:
        return sum(len(e.frames) for e in self._entries.values())

    def missing(self, ds, all_frames: bool = False) -> dict[tuple[str, str], list[int]]:
        """(episode, camera) -> frames that are absent or stale for dataset ``ds``."""
        out = {}
        for eid in ds.episode_ids:
            meta = ds.meta(eid)
            needed = set(range(meta.num_frames)) if all_frames else set(labelled_frames(meta))
            for camera in meta.cameras:
                e = self._entries.get((eid, camera))
                have = set(e.frames) if e is not None and e.fingerprint == episode_fingerprint(ds, eid, camera) else set()
                if needed - have:
                    out[(eid, camera)] = sorted(needed - have)
        return out

    def __getstate__(self) -> dict:
        # Open safetensors handles cannot be pickled (DataLoader workers, multiprocessing): reopen lazily.
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def __repr__(self) -> str:
        return f"FeatureCache({self.root}, key={self.cache_key}, frames={len(self)})"
