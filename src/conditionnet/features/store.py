"""Storage layer of the feature cache, torch-free (the dataset validator uses it too).

Layout of one encoder's cache (format version 2)::

    DIR/features/
        video_hashes.json                  content hash of each camera video, with the size and mtime
                                           it was computed for (shared by every dataset using DIR/features)
        <sha256(cache_key)[:16]>/
            index.json                     format, version, cache key, encoder description
            videos/<video id>.safetensors  tokens (N, T, D) float16 and frames (N,) int64 of one video
            datasets/<dataset id>.json     one per dataset that uses this cache: its path, whether it
                                           keeps every frame, and the video id of each episode-camera
            shards/                        version-1 shards (keyed by episode), converted by `features`

A shard's name is the video's content hash (sha256 of the mp4 file, or of the PNG folder's files,
first 32 hex digits), so tokens are keyed by what they depend on: the pixels and the frame index,
under the encoder key. Editing labels, text, success or phase boundaries never invalidates a shard;
a re-rendered video gets a new id; two datasets with the same videos share shards. The per-dataset
records say which frames each user needs, so a `features` run drops only frames that no dataset using
the cache needs.

Writers hold ``<key>/.write.lock`` (flock) around each read-merge-write of a shard, and write atomically
(temp file + rename): concurrent builds add to a shard without losing each other's frames, and a
reader never sees a torn file. Pruning skips shards modified after it read the dataset records, so
it never removes what a concurrent build just added; a build that starts while another prunes may
at worst find frames missing at open, with a message saying to run `conditionnet features` again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from conditionnet.fileio import atomic_path, write_json_atomic

log = logging.getLogger(__name__)

FORMAT_NAME = "conditionnet-features"
FORMAT_VERSION = 2
FEATURES_DIRNAME = "features"
VIDEOS_DIRNAME = "videos"
USERS_DIRNAME = "datasets"
OLD_SHARDS_DIRNAME = "shards"  # format 1: <episode>__<camera>.safetensors
HASHES_FILE = "video_hashes.json"
VIDEO_ID_LEN = 32
ALL = None  # in a keep-set map: every frame of the video is kept

_DTYPE_IN_KEY = re.compile(r"(-\d+px-)(fp32|bf16)(-)")
_SIZE_DTYPE_IN_KEY = re.compile(r"-(\d+)px-(fp32|bf16)-")


class ShardError(ValueError):
    """A shard file is torn, foreign or of another encoder."""


# -- names -------------------------------------------------------------------------------------
def key_hash(cache_key: str) -> str:
    return hashlib.sha256(cache_key.encode()).hexdigest()[:16]


def features_dir(data_dir: str | os.PathLike) -> Path:
    return Path(data_dir) / FEATURES_DIRNAME


def cache_dir_for(data_dir: str | os.PathLike, cache_key: str) -> Path:
    return features_dir(data_dir) / key_hash(cache_key)


def sibling_dtype_key(cache_key: str) -> str | None:
    """The same encoder key with the other compute dtype (fp32 <-> bf16), or None if the key has none."""
    m = _DTYPE_IN_KEY.search(cache_key)
    if m is None:
        return None
    other = "bf16" if m.group(2) == "fp32" else "fp32"
    return cache_key[: m.start()] + m.group(1) + other + m.group(3) + cache_key[m.end() :]


def key_settings(cache_key: str) -> tuple[int, str] | None:
    """(image size, dtype) written in an image-encoder cache key, for messages that give the flags."""
    m = _SIZE_DTYPE_IN_KEY.search(cache_key)
    return (int(m.group(1)), m.group(2)) if m else None


def features_command(data_dir, cache_key: str, all_frames: bool = False) -> str:
    settings = key_settings(cache_key)
    flags = f" --image-size {settings[0]} --dtype {settings[1]}" if settings else ""
    return f"conditionnet features {data_dir}{flags}{' --all-frames' if all_frames else ''}"


def dataset_id(data_dir: str | os.PathLike) -> str:
    return hashlib.sha256(os.path.realpath(data_dir).encode()).hexdigest()[:16]


def labelled_frames(meta) -> list[int]:
    """Frames in some segment's pre or post phase (the frames that carry a condition label)."""
    frames: set[int] = set()
    for seg in meta.segments:
        frames.update(seg.frame_labels())
    return sorted(f for f in frames if 0 <= f < meta.num_frames)


def needed_frames(meta, all_frames: bool) -> list[int]:
    return list(range(meta.num_frames)) if all_frames else labelled_frames(meta)


# -- locking -------------------------------------------------------------------------------------
@contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Exclusive advisory lock on ``path`` (created if absent); a no-op where flock does not exist."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: atomic renames still prevent torn files
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


# -- video content hashes ------------------------------------------------------------------------
def _signature(path: Path) -> list[int]:
    """What must stay equal for a cached hash to stay valid: size and mtime (a PNG folder: of its files)."""
    if path.is_dir():
        stats = [p.stat() for p in path.glob("*.png")]
        return [len(stats), sum(s.st_size for s in stats), max((s.st_mtime_ns for s in stats), default=0)]
    st = path.stat()
    return [st.st_size, st.st_mtime_ns]


def hash_video(path: Path) -> str:
    """sha256 of an mp4 file's bytes (equal to `sha256sum`), or of a PNG folder's names and bytes."""
    h = hashlib.sha256()

    def feed(file: Path) -> None:
        with open(file, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)

    if path.is_dir():
        for file in sorted(path.glob("*.png")):
            h.update(file.name.encode() + b"\0" + str(file.stat().st_size).encode() + b"\0")
            feed(file)
    else:
        feed(path)
    return h.hexdigest()


class VideoHashes:
    """Content hashes of camera videos, cached in DIR/features/video_hashes.json by real path.

    A hash is recomputed only when the file's size or mtime changed (for a PNG folder: its file
    count, total size or newest mtime), so opening a cache costs a stat per video.
    """

    def __init__(self, fdir: Path):
        self.path = Path(fdir) / HASHES_FILE
        self._entries: dict[str, dict] = {}
        self._dirty: set[str] = set()
        self.computed = 0
        try:
            data = json.loads(self.path.read_text())
            if isinstance(data, dict) and isinstance(data.get("videos"), dict):
                self._entries = data["videos"]
        except FileNotFoundError:
            pass
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable %s (%s); video hashes are recomputed", self.path, exc)

    def video_id(self, path: Path) -> str:
        """The first 32 hex digits of the video's content hash (raises FileNotFoundError if absent)."""
        key = os.path.realpath(path)
        if not os.path.exists(key):
            raise FileNotFoundError(
                f"{path}: camera video not found; check the episode with `conditionnet data validate`"
            )
        sig = _signature(Path(key))
        e = self._entries.get(key)
        if e is None or e.get("signature") != sig:
            e = {"signature": sig, "sha256": hash_video(Path(key))}
            if _signature(Path(key)) != sig:  # written to while we hashed: do not remember it
                return e["sha256"][:VIDEO_ID_LEN]
            self._entries[key] = e
            self._dirty.add(key)
            self.computed += 1
        return e["sha256"][:VIDEO_ID_LEN]

    def save(self, forget_missing: bool = False) -> None:
        """Merge our new hashes into the file (others may have added theirs meanwhile); best effort."""
        if not self._dirty and not forget_missing:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with file_lock(self.path.parent / f".{HASHES_FILE}.lock"):
                try:
                    current = json.loads(self.path.read_text()).get("videos", {})
                    if not isinstance(current, dict):
                        current = {}
                except (OSError, ValueError):
                    current = {}
                current.update({k: self._entries[k] for k in self._dirty})
                if forget_missing:
                    current = {k: v for k, v in current.items() if os.path.exists(k)}
                write_json_atomic(self.path, {"format": "conditionnet-video-hashes", "videos": current}, indent=0)
            self._entries = current
            self._dirty.clear()
        except OSError as exc:  # a read-only dataset still opens; hashes are recomputed next time
            log.debug("could not save %s (%s)", self.path, exc)


# -- shard files ---------------------------------------------------------------------------------
def read_shard_header(path: Path) -> tuple[dict, np.ndarray]:
    """(metadata, frames) of a safetensors shard without reading its tokens; ShardError if torn."""
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            raw = fh.read(8)
            if len(raw) != 8:
                raise ShardError(f"{path}: shorter than a safetensors header")
            n = int.from_bytes(raw, "little")
            if not 0 < n <= min(size - 8, 100_000_000):
                raise ShardError(f"{path}: not a safetensors file (header length {n})")
            header = json.loads(fh.read(n))
            info = header.get("frames")
            ends = [v["data_offsets"][1] for k, v in header.items() if k != "__metadata__"]
            if not isinstance(info, dict) or info.get("dtype") != "I64" or "tokens" not in header:
                raise ShardError(f"{path}: no frames/tokens tensors")
            if 8 + n + max(ends) != size:
                raise ShardError(f"{path}: truncated ({size} bytes, header says {8 + n + max(ends)})")
            start, end = info["data_offsets"]
            fh.seek(8 + n + start)
            frames = np.frombuffer(fh.read(end - start), dtype="<i8")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if isinstance(exc, (ShardError, FileNotFoundError)):
            raise
        raise ShardError(f"{path}: unreadable ({exc})") from None
    return dict(header.get("__metadata__") or {}), frames


def read_shard(path: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """(metadata, frames, tokens) of a shard, tokens loaded into memory."""
    from safetensors.numpy import load_file

    meta, _ = read_shard_header(path)
    data = load_file(str(path))
    return meta, data["frames"], data["tokens"]


def write_shard(path: Path, frames: np.ndarray, tokens: np.ndarray, meta: dict) -> None:
    from safetensors.numpy import save_file

    order = np.argsort(frames, kind="stable")
    tensors: dict[str, np.ndarray] = {
        "frames": np.ascontiguousarray(frames[order], dtype=np.int64),
        "tokens": np.ascontiguousarray(tokens[order], dtype=np.float16),
    }
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={k: str(v) for k, v in meta.items()})


def v1_fingerprint(ds, episode_id: str, camera: str) -> str:
    """Format-1 shard fingerprint (episode.json digest + frames file size): used to convert old caches."""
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


@dataclass
class OldShard:
    path: Path
    episode_id: str
    camera: str
    fingerprint: str
    frames: list[int]


class CacheDir:
    """One encoder key's directory: its index, video shards, dataset records and format-1 leftovers."""

    def __init__(self, root: Path, cache_key: str):
        self.root = Path(root)
        self.cache_key = cache_key
        self._frames: dict[str, frozenset[int]] = {}

    # paths
    @property
    def index_path(self) -> Path:
        return self.root / "index.json"

    def shard_path(self, video_id: str) -> Path:
        return self.root / VIDEOS_DIRNAME / f"{video_id}.safetensors"

    def shard_file(self, video_id: str) -> str:
        return f"{VIDEOS_DIRNAME}/{video_id}.safetensors"

    @contextmanager
    def lock(self) -> Iterator[None]:
        with file_lock(self.root / ".write.lock"):
            yield

    # index
    def read_index(self) -> dict | None:
        try:
            data = json.loads(self.index_path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            return {"format": "?", "version": None, "error": str(exc)}
        return data if isinstance(data, dict) else {"format": "?", "version": None}

    def write_index(self, encoder_info: dict) -> None:
        data = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "cache_key": self.cache_key,
            "encoder": encoder_info,
            "tokens_shape": [encoder_info.get("num_tokens"), encoder_info.get("dim")],
            "dtype": "float16",
            "layout": "videos/<first 32 hex digits of the video's sha256>.safetensors; datasets/<id>.json",
        }
        if self.read_index() != data:
            write_json_atomic(self.index_path, data, indent=1)

    # shards
    def frames(self, video_id: str) -> frozenset[int]:
        """Frames cached for a video (empty if none or unreadable); header read once per instance."""
        got = self._frames.get(video_id)
        if got is None:
            got = frozenset()
            path = self.shard_path(video_id)
            if path.exists():
                try:
                    meta, frames = read_shard_header(path)
                    self._check_meta(path, meta, video_id)
                    got = frozenset(int(f) for f in frames)
                except FileNotFoundError:
                    pass
                except ShardError as exc:
                    log.warning("ignoring feature shard %s (%s); its frames are encoded again", path, exc)
            self._frames[video_id] = got
        return got

    def _check_meta(self, path: Path, meta: dict, video_id: str) -> None:
        if meta.get("format") != FORMAT_NAME or meta.get("version") != str(FORMAT_VERSION):
            raise ShardError(f"{path}: not a version-{FORMAT_VERSION} feature shard")
        if meta.get("cache_key") != self.cache_key:
            raise ShardError(f"{path}: written for encoder {meta.get('cache_key')}, not {self.cache_key}")
        if meta.get("video") != video_id:
            raise ShardError(f"{path}: holds video {meta.get('video')}, not {video_id}")

    def _read_current(self, video_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        path = self.shard_path(video_id)
        try:
            meta, frames, tokens = read_shard(path)
            self._check_meta(path, meta, video_id)
            return frames, tokens
        except FileNotFoundError:
            return None
        except (ShardError, OSError, ValueError) as exc:
            log.warning("replacing unreadable feature shard %s (%s)", path, exc)
            return None

    def merge(self, video_id: str, frames: np.ndarray, tokens: np.ndarray) -> frozenset[int]:
        """Add (frames, tokens) of a video to its shard; frames already there are kept as they are.

        Under the write lock the shard is re-read, so frames a concurrent build added meanwhile stay.
        Returns the frames the shard holds afterwards.
        """
        frames = np.asarray(frames, dtype=np.int64)
        with self.lock():
            current = self._read_current(video_id)
            tokens = np.asarray(tokens)
            out: tuple[np.ndarray, np.ndarray] | None = (frames, tokens)
            if current is not None:
                have = set(current[0].tolist())
                new = np.array([f not in have for f in frames.tolist()], dtype=bool)
                out = (
                    (np.concatenate([current[0], frames[new]]), np.concatenate([current[1], tokens[new]]))
                    if new.any()
                    else None
                )  # nothing new: identical content, no rewrite
            if out is not None:
                meta = {
                    "format": FORMAT_NAME,
                    "version": FORMAT_VERSION,
                    "cache_key": self.cache_key,
                    "video": video_id,
                }
                write_shard(self.shard_path(video_id), out[0], out[1], meta)
                result = frozenset(int(f) for f in out[0])
            else:
                assert current is not None  # out is None only when the shard already held every frame
                result = frozenset(current[0].tolist())
        self._frames[video_id] = result
        return result

    def video_ids(self) -> list[str]:
        folder = self.root / VIDEOS_DIRNAME
        return sorted(p.stem for p in folder.glob("*.safetensors")) if folder.is_dir() else []

    # dataset records
    def user_path(self, data_dir) -> Path:
        return self.root / USERS_DIRNAME / f"{dataset_id(data_dir)}.json"

    def read_user(self, data_dir) -> dict | None:
        return _read_json_or_none(self.user_path(data_dir))

    def register(
        self,
        data_dir,
        videos: dict[str, str],
        all_frames: bool | None = None,
        replaced_episodes: Iterable[str] | None = None,
        existing_episodes: Iterable[str] | None = None,
    ) -> None:
        """Record that ``data_dir`` uses this cache, with the video id of each episode-camera.

        ``replaced_episodes``: the episodes ``videos`` covers (others keep their previous record while
        they still exist); None: ``videos`` is complete. ``all_frames`` None keeps the recorded mode.
        Best effort: a read-only cache still opens.
        """
        path = self.user_path(data_dir)
        prev = _read_json_or_none(path) or {}
        merged = dict(videos)
        if replaced_episodes is not None:
            replaced = set(replaced_episodes)
            existing = set(existing_episodes) if existing_episodes is not None else None
            for k, v in (prev.get("videos") or {}).items():
                eid = k.rsplit("/", 1)[0]
                if eid not in replaced and (existing is None or eid in existing) and k not in merged:
                    merged[k] = v
        mode = bool(prev.get("all_frames", False)) if all_frames is None else bool(all_frames)
        record = {"dataset": os.path.realpath(data_dir), "all_frames": mode, "videos": dict(sorted(merged.items()))}
        if {k: prev.get(k) for k in record} == record:
            return
        try:
            write_json_atomic(path, {**record, "updated": time.strftime("%Y-%m-%dT%H:%M:%S")}, indent=0)
        except OSError as exc:
            log.debug("could not record %s as a user of %s (%s)", data_dir, self.root, exc)

    def users(self) -> list[tuple[Path, dict]]:
        folder = self.root / USERS_DIRNAME
        out = []
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
            data = _read_json_or_none(path)
            if isinstance(data, dict) and isinstance(data.get("dataset"), str):
                out.append((path, data))
        return out

    def reaches_us(self, data_dir) -> bool:
        """Whether ``data_dir``'s features/ resolves to this very directory (not a copy of it)."""
        return os.path.realpath(cache_dir_for(data_dir, self.cache_key)) == os.path.realpath(self.root)

    # format-1 shards
    def old_shards(self) -> list[OldShard]:
        folder = self.root / OLD_SHARDS_DIRNAME
        out = []
        for path in sorted(folder.glob("*.safetensors")) if folder.is_dir() else []:
            try:
                meta, frames = read_shard_header(path)
            except (ShardError, FileNotFoundError):
                continue
            if meta.get("cache_key") != self.cache_key or "fingerprint" not in meta:
                continue
            out.append(
                OldShard(
                    path,
                    meta.get("episode_id", ""),
                    meta.get("camera", ""),
                    meta["fingerprint"],
                    sorted(int(f) for f in frames),
                )
            )
        return out

    def remove_stale_temp_files(self, older_than_s: float = 600.0) -> None:
        """Temp files of a killed run; recent ones may belong to a concurrent build and are kept."""
        now = time.time()
        for folder in (
            self.root,
            self.root / VIDEOS_DIRNAME,
            self.root / USERS_DIRNAME,
            self.root / OLD_SHARDS_DIRNAME,
        ):
            for tmp in list(folder.glob(".*.tmp")) if folder.is_dir() else []:
                try:
                    if now - tmp.stat().st_mtime > older_than_s:
                        tmp.unlink()
                except FileNotFoundError:
                    pass

    # pruning
    def clock_ns(self) -> int:
        """Now on the file system's clock, which stamps shard mtimes (coarser than time.time_ns())."""
        stamp = self.root / ".clock"
        stamp.touch()
        return stamp.stat().st_mtime_ns

    def keep_sets(self, own_dir=None, own_ds=None) -> dict[str, frozenset[int] | None]:
        """Video id -> frames some dataset using this cache needs (ALL: every frame).

        Each user's needs come from its episodes as they are now; a record whose dataset is gone, or
        whose features/ no longer leads here, is forgotten.
        """
        from conditionnet.datasets import Dataset

        keep: dict[str, set[int] | None] = {}
        own = os.path.realpath(own_dir) if own_dir is not None else None
        for path, rec in self.users():
            root = Path(rec["dataset"])
            if not (root / "dataset.json").exists() or not self.reaches_us(root):
                log.info(
                    "features %s: dropping the record of %s (no dataset there, or its features/ is another "
                    "directory, e.g. this one was copied)",
                    self.root,
                    root,
                )
                path.unlink(missing_ok=True)
                continue
            try:
                ds = own_ds if own is not None and os.path.realpath(root) == own else Dataset(root)
            except Exception:  # noqa: BLE001 - unreadable now: keep all it had, drop nothing of it
                for vid in (rec.get("videos") or {}).values():
                    keep[vid] = ALL
                continue
            all_frames = bool(rec.get("all_frames"))
            for k, vid in (rec.get("videos") or {}).items():
                eid = k.rsplit("/", 1)[0]
                if keep.get(vid, ()) is ALL:
                    continue
                try:
                    meta = ds.meta(eid)
                except KeyError:
                    continue  # episode deleted
                except Exception:  # noqa: BLE001 - malformed now: keep all of it
                    keep[vid] = ALL
                    continue
                kept = keep.setdefault(vid, set())
                if kept is not ALL:
                    kept.update(needed_frames(meta, all_frames))
        return {k: (ALL if v is ALL else frozenset(v)) for k, v in keep.items()}

    def prune(self, keep: dict[str, frozenset[int] | None], snapshot_ns: int) -> tuple[int, int]:
        """Drop frames no user needs and shards no user has; (frames dropped, shards removed).

        Shards modified after ``snapshot_ns`` (taken before ``keep`` was read) belong to a concurrent
        build whose needs ``keep`` may not include, and are left alone.
        """
        dropped = removed = 0
        for vid in self.video_ids():
            path = self.shard_path(vid)
            wanted = keep.get(vid, frozenset())
            if wanted is ALL:
                continue
            with self.lock():
                try:
                    if path.stat().st_mtime_ns > snapshot_ns:
                        continue
                    meta, frames = read_shard_header(path)
                except (FileNotFoundError, ShardError):
                    continue
                if meta.get("cache_key") != self.cache_key:
                    continue
                present = set(frames.tolist())
                extra = present - wanted
                if not extra:
                    continue
                if not present & wanted:
                    path.unlink()
                    removed += 1
                else:
                    _, frames_all, tokens = read_shard(path)
                    rows = np.array([f in wanted for f in frames_all.tolist()], dtype=bool)
                    write_shard(path, frames_all[rows], tokens[rows], meta)
                dropped += len(extra)
                self._frames.pop(vid, None)
        return dropped, removed


def _read_json_or_none(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


# -- status (for `conditionnet features --check` and `conditionnet data validate`) -----------------
@dataclass
class CameraStatus:
    camera: str
    video_id: str | None
    needed: int = 0
    cached: int = 0
    stale: int = 0  # encoded for this episode-camera's previous video (re-rendered since)
    old_format: int = 0  # in a format-1 shard whose episode is unchanged: converted without encoding
    missing: int = 0  # never encoded (e.g. newly labelled)
    extra: int = 0  # cached for this video but not needed by this dataset
    error: str | None = None


@dataclass
class EpisodeStatus:
    episode_id: str
    cameras: list[CameraStatus] = field(default_factory=list)
    error: str | None = None

    def total(self, name: str) -> int:
        return sum(getattr(c, name) for c in self.cameras)


@dataclass
class CacheStatus:
    data_dir: Path
    cache_key: str
    root: Path
    index_version: int | None  # None: no index
    all_frames: bool
    episodes: list[EpisodeStatus] = field(default_factory=list)
    other_keys: list[str] = field(default_factory=list)

    def total(self, name: str) -> int:
        return sum(e.total(name) for e in self.episodes)

    @property
    def complete(self) -> bool:
        return (
            self.index_version == FORMAT_VERSION
            and self.total("cached") == self.total("needed")
            and not any(e.error for e in self.episodes)
        )

    def incomplete_episodes(self) -> list[str]:
        return [e.episode_id for e in self.episodes if e.error or e.total("cached") < e.total("needed")]


def check_cache(
    data_dir,
    cache_key: str,
    all_frames: bool = False,
    episode_ids: Iterable[str] | None = None,
    ds=None,
    hashes: VideoHashes | None = None,
    frame_fraction: float = 1.0,
) -> CacheStatus:
    """What is cached, stale or missing for each episode-camera of a dataset; encodes nothing.

    Reads episode metadata, stats the videos (hashing those whose size or mtime changed) and reads
    shard headers. ``frame_fraction`` < 1 checks only that share of the frames (an augmented view's cache,
    built with the same fraction: `conditionnet.encoders.augment.frame_selected`).
    """
    from conditionnet.datasets import Dataset
    from conditionnet.encoders.augment import frame_selected

    ds = ds if ds is not None else Dataset(data_dir)
    store = CacheDir(cache_dir_for(data_dir, cache_key), cache_key)
    index = store.read_index()
    version = None if index is None else index.get("version")
    status = CacheStatus(Path(data_dir), cache_key, store.root, version, all_frames)
    fdir = features_dir(data_dir)
    if index is None and fdir.is_dir():
        for p in sorted(fdir.glob("*/index.json")):
            other = _read_json_or_none(p)
            if isinstance(other, dict) and other.get("cache_key"):
                status.other_keys.append(str(other["cache_key"]))
    hashes = hashes if hashes is not None else VideoHashes(fdir)
    prev = (store.read_user(data_dir) or {}).get("videos", {}) if index is not None else {}
    old = {(s.episode_id, s.camera): s for s in store.old_shards()} if index is not None else {}
    for eid in episode_ids if episode_ids is not None else ds.episode_ids:
        es = EpisodeStatus(eid)
        status.episodes.append(es)
        try:
            meta = ds.meta(eid)
        except Exception as exc:  # noqa: BLE001 - reported per episode; the validator names the field
            es.error = str(exc)
            continue
        labelled = needed_frames(meta, all_frames)
        for cam in meta.cameras:
            needed = {f for f in labelled if frame_selected(eid, cam, f, frame_fraction)}
            cs = CameraStatus(cam, None, needed=len(needed))
            es.cameras.append(cs)
            try:
                path, _ = ds.camera_path(eid, cam)
                cs.video_id = hashes.video_id(path)
            except (OSError, KeyError) as exc:
                cs.error = str(exc)
                cs.missing = len(needed)
                continue
            have = store.frames(cs.video_id) if index is not None else frozenset()
            cs.cached = len(needed & have)
            cs.extra = len(have - needed)
            rest = needed - have
            o = old.get((eid, cam))
            if rest and o is not None:
                in_old = rest & set(o.frames)
                try:
                    unchanged = o.fingerprint == v1_fingerprint(ds, eid, cam)
                except OSError:
                    unchanged = False
                if unchanged:
                    cs.old_format = len(in_old)
                else:
                    cs.stale += len(in_old)
                rest -= in_old
            before = prev.get(f"{eid}/{cam}")
            if rest and before is not None and before != cs.video_id and store.frames(before) & rest:
                cs.stale += len(rest & store.frames(before))
                rest -= store.frames(before)
            cs.missing = len(rest)
    hashes.save()
    return status


def format_status(status: CacheStatus, per_episode: bool = True) -> list[str]:
    """Lines of the `conditionnet features --check` report."""
    lines = []
    what = "all frames" if status.all_frames else "labelled frames"
    if status.index_version is None:
        lines.append(f"no cache for this encoder at {status.root}")
        if status.other_keys:
            lines.append(f"caches present for other encoder settings: {', '.join(status.other_keys)}")
    elif status.index_version != FORMAT_VERSION:
        lines.append(
            f"{status.root}: cache format version {status.index_version} (this conditionnet reads "
            f"{FORMAT_VERSION}); `conditionnet features` converts it"
        )
    show_old = status.total("old_format") > 0
    if per_episode:
        w = max([len("episode")] + [len(e.episode_id) for e in status.episodes])
        lines.append(
            f"{'episode':<{w}}  cameras  needed  cached  stale  missing" + ("  old-format" if show_old else "")
        )
        for e in status.episodes:
            if e.error:
                lines.append(f"{e.episode_id:<{w}}  error: {e.error}")
                continue
            row = (
                f"{e.episode_id:<{w}}  {len(e.cameras):>7}  {e.total('needed'):>6}  {e.total('cached'):>6}  "
                f"{e.total('stale'):>5}  {e.total('missing'):>7}"
            )
            errs = [f"{c.camera}: {c.error}" for c in e.cameras if c.error]
            lines.append(
                row
                + (f"  {e.total('old_format'):>10}" if show_old else "")
                + (f"  ({'; '.join(errs)})" if errs else "")
            )
    n_inc = len(status.incomplete_episodes())
    lines.append(
        f"total: {len(status.episodes)} episodes ({n_inc} incomplete), {status.total('needed')} {what} needed "
        f"(frames x cameras): {status.total('cached')} cached, {status.total('stale')} stale (video changed since), "
        f"{status.total('missing')} missing"
        + (f", {status.total('old_format')} in the old cache layout (converted without encoding)" if show_old else "")
        + f"; {status.total('extra')} more cached frames this dataset does not need"
    )
    return lines


def cache_problems(root: str | Path) -> list:
    """A warning (`datasets.validate.Problem`) per encoder cache under DIR/features/ that lacks labelled
    frames (stale or never encoded) or is in an older format; `conditionnet data validate` prints them."""
    from conditionnet.datasets.format import read_json
    from conditionnet.datasets.validate import Problem

    root = Path(root)
    fdir = root / "features"
    if not fdir.is_dir():
        return []
    out: list[Problem] = []
    for index in sorted(fdir.glob("*/index.json")):
        field = f"features/{index.parent.name}"
        try:
            header = read_json(index)
            key, version = header.get("cache_key", ""), header.get("version")
            if version != FORMAT_VERSION:
                out.append(
                    Problem(
                        "-",
                        field,
                        f"feature cache for {key} is in format version {version}; training will not read it",
                        f"run `{features_command(root, key)}` once to convert it",
                        "warning",
                    )
                )
                continue
            status = check_cache(root, key)
        except Exception as exc:  # noqa: BLE001 - the cache is optional; a broken one is worth a warning only
            out.append(
                Problem(
                    "-",
                    field,
                    f"could not check the feature cache: {exc}",
                    f"delete {index.parent} or re-run `conditionnet features`",
                    "warning",
                )
            )
            continue
        stale, missing = status.total("stale") + status.total("old_format"), status.total("missing")
        if stale or missing:
            eids = status.incomplete_episodes()
            out.append(
                Problem(
                    "-",
                    field,
                    f"feature cache for {key} lacks {stale + missing} of {status.total('needed')} labelled frames "
                    f"(per camera; {stale} stale: video changed or old layout, {missing} never encoded) in "
                    f"{len(eids)} episodes, e.g. {', '.join(eids[:3])}",
                    f"run `{features_command(root, key)}` (with the weights it was built with)",
                    "warning",
                )
            )
    return out
