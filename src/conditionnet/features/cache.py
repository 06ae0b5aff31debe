"""On-disk cache of frozen image-encoder tokens, one safetensors shard per camera video.

Layout (details and the concurrency rules in `conditionnet.features.store`)::

    DIR/features/video_hashes.json                   content hash of each video (by size + mtime)
    DIR/features/<sha256(cache_key)[:16]>/
        index.json                                   format 2, cache key, encoder description
        videos/<video id>.safetensors                tokens (N, T, D) float16, frames (N,) int64
        datasets/<dataset id>.json                   which datasets use this cache, and their videos

The directory name derives from the encoder's ``cache_key`` (name, weights digest, image size, dtype,
preprocessing version), so a different encoder, weights or size never reads stale tokens. Within it
a shard is named by its video's content hash: tokens depend only on the pixels and the frame index,
so editing labels, action text, success or phase boundaries reuses every encoded frame, a dataset
and its relabelled copy share shards, and a re-rendered video is encoded again (that camera only).
Shards are written atomically under a lock and merged, so concurrent builds never tear or lose each
other's frames; a build killed at any point resumes where it stopped.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Generator, Iterable, Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conditionnet.features.store import (
    FEATURES_DIRNAME,
    FORMAT_NAME,
    FORMAT_VERSION,
    CacheDir,
    VideoHashes,
    cache_dir_for,
    features_command,
    features_dir,
    key_hash,
    labelled_frames,
    needed_frames,
    read_shard,
    sibling_dtype_key,
    v1_fingerprint,
)

log = logging.getLogger(__name__)

__all__ = [
    "FEATURES_DIRNAME",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "BuildStats",
    "Executor",
    "FeatureCache",
    "FeaturesMissingError",
    "cache_dir_for",
    "key_hash",
    "labelled_frames",
]


class FeaturesMissingError(FileNotFoundError):
    """Requested features were never computed (or are stale); the message says how to compute them."""


@dataclass(frozen=True)
class Executor:
    """Where `FeatureCache.build` encodes: "local" (this process) or "ray" (`workers` actors, each with
    `threads` torch threads, on a local Ray or the cluster at `address`; docs/scaling.md)."""

    kind: str = "local"
    workers: int = 2
    address: str | None = None
    threads: int = 1

    def __post_init__(self) -> None:
        if self.kind not in ("local", "ray"):
            raise ValueError(f"executor must be 'local' or 'ray', got {self.kind!r}")
        if self.workers < 1 or self.threads < 1:
            raise ValueError(f"workers ({self.workers}) and threads ({self.threads}) must be >= 1")


class VideoEncoderWorker:
    """A Ray actor's state: the dataset and a copy of the encoder; `encode` returns one video's tokens."""

    def __init__(self, data_dir: str, encoder, batch_size: int, threads: int):
        import torch

        from conditionnet.datasets import Dataset
        from conditionnet.datasets.executors import check_visible

        check_visible(Path(data_dir) / "dataset.json", "the dataset whose features are built")
        torch.set_num_threads(threads)
        self.ds, self.encoder, self.batch_size = Dataset(data_dir), encoder, batch_size

    def encode(self, vid: str, eid: str, camera: str, todo: list[int]):
        stats = BuildStats()
        frames, tokens = FeatureCache._encode_frames(
            self.ds, eid, camera, todo, self.encoder, self.batch_size, _Uncounted(), stats
        )
        return frames.numpy(), tokens.numpy(), stats.encode_seconds


class _Uncounted:
    """A progress bar that counts nothing: on Ray the parent counts a video when its tokens arrive."""

    def update(self, n: int = 1) -> None:
        pass


def _encode_on_ray(ds, plan, source, encoder, batch_size, bar, stats, executor: Executor):
    """(video id, frames, tokens) of every planned video, encoded by Ray actors, as they finish."""
    from conditionnet.datasets.executors import map_on_actors, ray_session

    with ray_session(executor.address) as ray:
        actor_class = ray.remote(num_cpus=executor.threads)(VideoEncoderWorker)
        enc = ray.put(encoder)
        workers = max(1, min(executor.workers, len(plan)))
        actors = [actor_class.remote(str(ds.root), enc, batch_size, executor.threads) for _ in range(workers)]
        items = [(vid, *source[vid], todo) for vid, todo in plan]
        with closing(map_on_actors(ray, actors, "encode", items)) as results:
            for (vid, eid, camera, _todo), result in results:
                if isinstance(result, BaseException):
                    raise RuntimeError(
                        f"episode {eid} camera {camera}: encoding on Ray failed ({result}); the videos encoded "
                        "so far are cached, re-run the same command to resume"
                    )
                frames, tokens, seconds = result
                stats.frames_encoded += len(frames)
                stats.encode_seconds += seconds
                bar.update(len(frames))
                yield vid, frames, tokens


@dataclass
class BuildStats:
    shards_written: int = 0
    shards_skipped: int = 0
    frames_encoded: int = 0
    frames_reused: int = 0
    frames_converted: int = 0  # taken over from a format-1 cache without encoding
    frames_dropped: int = 0  # no longer needed by any dataset using the cache
    shards_removed: int = 0
    videos_hashed: int = 0  # content hashes computed (the others came from video_hashes.json)
    videos_changed: list[str] = field(default_factory=list)  # "episode/camera" re-rendered since last run
    seconds: float = 0.0
    encode_seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames_encoded / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> str:
        parts = [
            f"encoded {self.frames_encoded} frames in {self.seconds:.1f} s "
            f"({self.frames_per_second:.2f} frames/s end to end, decode included)",
            f"reused {self.frames_reused} cached frames",
            f"wrote {self.shards_written} shards, {self.shards_skipped} already complete",
        ]
        if self.videos_changed:
            parts.append(f"{len(self.videos_changed)} camera videos changed since their features were computed")
        if self.frames_converted:
            parts.append(f"converted {self.frames_converted} frames from the version-1 cache layout")
        if self.frames_dropped or self.shards_removed:
            parts.append(
                f"dropped {self.frames_dropped} frames no dataset needs ({self.shards_removed} shards removed)"
            )
        return "; ".join(parts)


@dataclass
class _Entry:
    episode_id: str
    camera: str
    video: str  # content id of the camera's video
    file: str  # shard, relative to the cache dir (episode-cameras with identical videos share one)
    frames: list[int] = field(default_factory=list)


class FeatureCache:
    """Read access to the cached tokens of one dataset; `build` computes what is missing."""

    def __init__(self, root: Path, cache_key: str, entries: dict[tuple[str, str], _Entry], encoder_info: dict):
        self.root = Path(root)
        self.cache_key = cache_key
        self.encoder_info = encoder_info
        self._entries = entries
        self._rows: dict[tuple[str, str], dict[int, int]] = {
            k: {f: i for i, f in enumerate(e.frames)} for k, e in entries.items()
        }
        self._handles: dict[str, object] = {}
        self.build_stats: BuildStats | None = None

    # -- opening -----------------------------------------------------------------------------
    @classmethod
    def open(
        cls,
        data_dir: str | os.PathLike,
        encoder,
        require: str | None = "labelled",
        accept_other_dtype: bool = True,
    ) -> FeatureCache:
        """Open the features of ``encoder`` (an ImageEncoder or its cache_key) under ``data_dir``.

        ``require``: "labelled" (default) / "all" check that every labelled / every frame of every
        episode is present and current; None opens whatever is there.

        ``accept_other_dtype``: when this key has no usable cache but the same encoder's cache with
        the other compute dtype (fp32 / bf16) has, serve that one and log it (tokens agree to cosine
        > 0.999, docs/weights.md). False: only this exact key.
        """
        cache_key = encoder if isinstance(encoder, str) else encoder.cache_key
        data_dir = Path(data_dir)
        try:
            return cls._open_key(data_dir, cache_key, require)
        except FeaturesMissingError as exc:
            sibling = sibling_dtype_key(cache_key) if accept_other_dtype else None
            if sibling is None or not (cache_dir_for(data_dir, sibling) / "index.json").exists():
                raise
            try:
                cache = cls._open_key(data_dir, sibling, require)
            except FeaturesMissingError:
                raise exc from None
            log.warning(
                "no usable features for %s in %s; serving the cache of the other dtype (%s)",
                cache_key,
                data_dir,
                sibling,
            )
            return cache

    @classmethod
    def _open_key(cls, data_dir: Path, cache_key: str, require: str | None) -> FeatureCache:
        from conditionnet.datasets import Dataset

        store = CacheDir(cache_dir_for(data_dir, cache_key), cache_key)
        root = store.root
        hint = f"run `{features_command(data_dir, cache_key, require == 'all')}` (with the same --weights)"
        index = store.read_index()
        if index is None:
            fdir = features_dir(data_dir)
            others = []
            for p in sorted(fdir.glob("*/index.json")) if fdir.is_dir() else []:
                other = CacheDir(p.parent, "").read_index() or {}
                others.append(str(other.get("cache_key", "?")))
            found = f"; found features only for: {', '.join(others)}" if others else ""
            raise FeaturesMissingError(f"no cached features for encoder {cache_key} in {root}{found}; {hint}")
        path = store.index_path
        if index.get("format") != FORMAT_NAME:
            raise FeaturesMissingError(f"{path}: not a feature index ({index.get('error', 'wrong format')}); {hint}")
        if index.get("version") == 1:
            raise FeaturesMissingError(
                f"{path}: cache format version 1 (shards keyed by episode.json), which this conditionnet no "
                f"longer reads; {hint} once to convert it: tokens of unchanged episodes are kept, not encoded again"
            )
        if index.get("version") != FORMAT_VERSION:
            raise FeaturesMissingError(
                f"{path}: cache format version {index.get('version')}, this conditionnet reads {FORMAT_VERSION}; "
                f"delete {root} and {hint}"
            )
        if index.get("cache_key") != cache_key:
            raise FeaturesMissingError(f"{path}: written for {index.get('cache_key')}, not {cache_key}; {hint}")

        ds = Dataset(data_dir)
        hashes = VideoHashes(features_dir(data_dir))
        entries: dict[tuple[str, str], _Entry] = {}
        videos: dict[str, str] = {}
        for eid in ds.episode_ids:
            for camera in ds.meta(eid).cameras:
                try:
                    vid = hashes.video_id(ds.camera_path(eid, camera)[0])
                except FileNotFoundError:
                    continue  # reported by missing() below
                videos[f"{eid}/{camera}"] = vid
                frames = store.frames(vid)
                if frames:
                    entries[(eid, camera)] = _Entry(eid, camera, vid, store.shard_file(vid), sorted(frames))
        hashes.save()
        # Recorded so that a `features` run of a dataset sharing this cache keeps our frames. A camera
        # whose new video has no tokens yet keeps its previous id: what it was encoded for, so that
        # `--check` and the next build can say the video changed.
        previous = (store.read_user(data_dir) or {}).get("videos", {})
        store.register(
            data_dir,
            {
                k: previous[k] if previous.get(k, vid) != vid and not store.frames(vid) else vid
                for k, vid in videos.items()
            },
        )
        cache = cls(root, cache_key, entries, index.get("encoder", {}))
        if require is not None:
            missing = cache.missing(ds, all_frames=(require == "all"), hashes=hashes)
            if missing:
                n = sum(len(v) for v in missing.values())
                eids = sorted({eid for eid, _ in missing})
                old = len(store.old_shards())
                note = (
                    f"; {old} shards in the version-1 layout wait in {root / 'shards'} to be converted" if old else ""
                )
                raise FeaturesMissingError(
                    f"features in {root} are incomplete or stale: {n} frames of {len(eids)} episodes missing "
                    f"(e.g. {', '.join(eids[:3])}){note}; {hint}"
                )
        return cache

    # -- building ------------------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        data_dir: str | os.PathLike,
        encoder,
        batch_size: int = 32,
        progress: bool = True,
        all_frames: bool = False,
        episode_ids: Iterable[str] | None = None,
        prune: bool = True,
        executor: Executor | None = None,
        frame_fraction: float = 1.0,
    ) -> FeatureCache:
        """Compute the tokens of every labelled frame (or every frame) not cached yet; resumable.

        Frames are looked up by the video's content, so only frames never encoded for that video are
        encoded. ``prune``: afterwards drop the frames and shards that no dataset using this cache
        needs any more (each dataset's needs are read from its episodes as they are now).
        ``executor``: where the videos are encoded (default: in this process); with ``Executor("ray")``
        each video is a Ray task on an actor holding a copy of ``encoder``, and this process writes the
        shards, so the cache is the same file for file.
        ``frame_fraction`` < 1: only that share of the frames, a fixed choice per episode, camera and frame
        (`conditionnet.encoders.augment.frame_selected`); for augmented views, opened with ``require=None``.
        """
        if not 0.0 < frame_fraction <= 1.0:
            raise ValueError(f"frame_fraction must be in (0, 1], got {frame_fraction}")
        executor = executor or Executor()
        from conditionnet.datasets import Dataset
        from conditionnet.encoders.augment import frame_selected

        t0 = time.perf_counter()
        data_dir = Path(data_dir)
        ds = Dataset(data_dir)
        cache_key = encoder.cache_key
        store = CacheDir(cache_dir_for(data_dir, cache_key), cache_key)
        store.root.mkdir(parents=True, exist_ok=True)
        store.remove_stale_temp_files()
        if (store.read_index() or {}).get("version") == 1:
            log.info(
                "features %s: converting the version-1 cache layout (tokens of unchanged episodes are kept)", store.root
            )
        store.write_index(encoder.describe())  # marks the dir as ours before any long work

        stats = BuildStats()
        hashes = VideoHashes(features_dir(data_dir))
        eids = list(episode_ids) if episode_ids is not None else ds.episode_ids
        previous = (store.read_user(data_dir) or {}).get("videos", {})
        videos: dict[str, str] = {}  # "episode/camera" -> video id
        source: dict[str, tuple[str, str]] = {}  # video id -> an episode-camera to decode it from
        needs: dict[str, set[int]] = {}
        for eid in eids:
            meta = ds.meta(eid)
            labelled = needed_frames(meta, all_frames)
            for camera in meta.cameras:
                vid = hashes.video_id(ds.camera_path(eid, camera)[0])
                k = f"{eid}/{camera}"
                videos[k] = vid
                source.setdefault(vid, (eid, camera))
                needs.setdefault(vid, set()).update(
                    f for f in labelled if frame_selected(eid, camera, f, frame_fraction)
                )
                if previous.get(k) not in (None, vid):
                    stats.videos_changed.append(k)
                    log.info(
                        "episode %s camera %s: video changed since its features were computed (%s -> %s); "
                        "encoding this camera again",
                        eid,
                        camera,
                        previous[k][:12],
                        vid[:12],
                    )
        stats.videos_hashed = hashes.computed
        hashes.save(forget_missing=True)
        # Recorded before encoding, so a concurrent build pruning this cache keeps what we need.
        store.register(
            data_dir,
            videos,
            all_frames=all_frames,
            replaced_episodes=eids if episode_ids is not None else None,
            existing_episodes=ds.episode_ids,
        )
        cls._convert_v1(store, ds, videos, stats)

        plan = []
        for vid, want in needs.items():
            have = store.frames(vid)
            stats.frames_reused += len(want & have)
            todo = sorted(want - have)
            if todo:
                plan.append((vid, todo))
            else:
                stats.shards_skipped += 1

        from conditionnet.datasets.progress import progress as progress_bar

        bar = progress_bar(total=sum(len(p[1]) for p in plan), unit="frame", desc="features", disable=not progress)
        try:
            encoded = (
                _encode_on_ray(ds, plan, source, encoder, batch_size, bar, stats, executor)
                if executor.kind == "ray"
                else cls._encode_here(ds, plan, source, encoder, batch_size, bar, stats)
            )
            with closing(encoded):
                for vid, frames, tokens in encoded:
                    held = store.merge(vid, frames, tokens)
                    for _ in range(2):
                        todo = sorted(needs[vid] - held)
                        if not todo:
                            break
                        log.info(
                            "video %s: %d frames were pruned by a concurrent build meanwhile; encoding them again",
                            vid[:12],
                            len(todo),
                        )
                        f, t = cls._encode_frames(ds, *source[vid], todo, encoder, batch_size, bar, stats)
                        held = store.merge(vid, f.numpy(), t.numpy())
                    stats.shards_written += 1
        finally:
            bar.close()

        if prune:
            snapshot = store.clock_ns()
            stats.frames_dropped, stats.shards_removed = store.prune(store.keep_sets(data_dir, ds), snapshot)
        cache = cls._open_key(data_dir, cache_key, require=None)
        stats.seconds = time.perf_counter() - t0
        cache.build_stats = stats
        log.info("features %s: %s", cache_key, stats.summary())
        return cache

    @staticmethod
    def _convert_v1(store: CacheDir, ds, videos: dict[str, str], stats: BuildStats) -> None:
        """Move format-1 shards whose episode is unchanged into the video-keyed layout (no encoding)."""
        old = store.old_shards()
        if not old:
            return
        left = 0
        for s in old:
            vid = videos.get(f"{s.episode_id}/{s.camera}")
            try:
                same = vid is not None and s.fingerprint == v1_fingerprint(ds, s.episode_id, s.camera)
            except (OSError, KeyError):
                same = False
            if vid is None or not same:
                left += 1  # edited since, or another dataset's shard in a shared cache
                continue
            _, frames, tokens = read_shard(s.path)
            before = store.frames(vid)
            store.merge(vid, frames, tokens)
            stats.frames_converted += len(set(frames.tolist()) - before)
            s.path.unlink(missing_ok=True)
        if left:
            log.info(
                "features %s: %d version-1 shards do not match an unchanged episode of %s (edited since, or "
                "another dataset's); `conditionnet features` on their dataset converts them, or delete %s",
                store.root,
                left,
                ds.root,
                store.root / "shards",
            )
        else:
            try:
                (store.root / "shards").rmdir()
            except OSError:
                pass

    @classmethod
    def _encode_here(
        cls, ds, plan, source, encoder, batch_size, bar, stats
    ) -> Generator[tuple[str, Any, Any], None, None]:
        for vid, todo in plan:
            eid, camera = source[vid]
            frames, tokens = cls._encode_frames(ds, eid, camera, todo, encoder, batch_size, bar, stats)
            yield vid, frames.numpy(), tokens.numpy()

    @staticmethod
    def _encode_frames(ds, eid, camera, todo, encoder, batch_size, bar, stats):
        """Stream the camera's frames once (video decode is sequential) and encode the wanted ones."""
        import torch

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

    # -- reading ----------------------------------------------------------------------------
    def _handle(self, key: tuple[str, str]):
        e = self._entries[key]
        h = self._handles.get(e.file)
        if h is None:
            from safetensors import safe_open

            try:
                h = safe_open(str(self.root / e.file), framework="pt")  # memory-mapped
            except FileNotFoundError:
                raise FeaturesMissingError(
                    f"{self.root / e.file}: removed since this cache was opened (a concurrent `conditionnet "
                    "features` run dropped it); open the cache again"
                ) from None
            frames = h.get_tensor("frames").tolist()
            if frames != e.frames:  # rewritten by a build since open: row numbers follow the file
                for k, other in self._entries.items():
                    if other.file == e.file:
                        other.frames = list(frames)
                        self._rows[k] = {f: i for i, f in enumerate(frames)}
            self._handles[e.file] = h
        return h

    def _locate(self, episode_id: str, camera: str, frames: list[int]) -> tuple[Any, list[int]]:
        key = (episode_id, camera)
        h = self._handle(key) if key in self._entries else None
        rows = self._rows.get(key, {})
        absent = [f for f in frames if f not in rows]
        if h is None or absent:
            raise KeyError(
                f"no cached tokens for episode {episode_id!r} camera {camera!r} frame {absent[0] if absent else frames[0]}"
                f" in {self.root}; run `conditionnet features DIR` (add --all-frames for unlabelled frames)"
            )
        return h, [rows[f] for f in frames]

    def has(self, episode_id: str, camera: str, frame: int) -> bool:
        rows = self._rows.get((episode_id, camera))
        return rows is not None and frame in rows

    def tokens(self, episode_id: str, camera: str, frame: int):
        """float16 (257, 384) tokens of one frame; token 0 is cls."""
        h, (row,) = self._locate(episode_id, camera, [frame])
        return h.get_slice("tokens")[row]

    def tokens_many(self, episode_id: str, camera: str, frames: Iterable[int]):
        """float16 (N, 257, 384) for several frames of one episode-camera, in the given order."""
        import torch

        frames = list(frames)
        if not frames:
            n, d = self.encoder_info.get("num_tokens", 257), self.encoder_info.get("dim", 384)
            return torch.empty(0, n, d, dtype=torch.float16)
        h, rows = self._locate(episode_id, camera, frames)
        lo, hi = min(rows), max(rows) + 1
        block = h.get_slice("tokens")[lo:hi]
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

    def missing(
        self, ds, all_frames: bool = False, hashes: VideoHashes | None = None
    ) -> dict[tuple[str, str], list[int]]:
        """(episode, camera) -> frames of dataset ``ds`` not cached for the camera's current video."""
        store = CacheDir(self.root, self.cache_key)
        hashes = hashes if hashes is not None else VideoHashes(features_dir(ds.root))
        out = {}
        for eid in ds.episode_ids:
            meta = ds.meta(eid)
            needed = set(needed_frames(meta, all_frames))
            for camera in meta.cameras:
                try:
                    vid = hashes.video_id(ds.camera_path(eid, camera)[0])
                except FileNotFoundError:
                    vid = None
                e = self._entries.get((eid, camera))
                have = (
                    set() if vid is None else set(e.frames) if e is not None and e.video == vid else store.frames(vid)
                )
                if needed - have:
                    out[(eid, camera)] = sorted(needed - have)
        hashes.save()
        return out

    def __getstate__(self) -> dict:
        # Open safetensors handles cannot be pickled (DataLoader workers, multiprocessing): reopen lazily.
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def __repr__(self) -> str:
        return f"FeatureCache({self.root}, key={self.cache_key}, frames={len(self)})"
