"""`export_lerobot`: a conditionnet dataset as a LeRobotDataset, codebase version v3.0, with its condition labels.

Layout written (LeRobot's v3.0 templates; docs/import.md, "Export to LeRobot"):

    OUT/meta/info.json                                   codebase_version v3.0, fps, features, path templates
    OUT/meta/tasks.parquet                               task_index, indexed by the task text
    OUT/meta/subtasks.parquet                            subtask_index, indexed by the subtask (action) text
    OUT/meta/episodes/chunk-000/file-000.parquet         one row per episode: tasks, length, data and video
                                                         locations, and `conditionnet/segments` (exact ranges)
    OUT/meta/conditionnet.json                           the source dataset.json (provenance)
    OUT/data/chunk-000/file-000.parquet                  one row per frame (columns below)
    OUT/videos/observation.images.<camera>/chunk-CCC/file-FFF.mp4   H.264, episodes concatenated

Each action segment is a subtask (LeRobot's subtask convention: `meta/subtasks.parquet` and a per-frame
`subtask_index`). Every frame has one active subtask: the segment whose pre/core/post holds it, the later one
where the post of action k overlaps the pre of action k+1; frames outside every segment get the subtask
`NO_SUBTASK`. Per frame, for the active subtask: `condition.phase` (pre/core/post/none), `condition.label`
(precondition/effect/unsatisfied/none), `condition.label_index` (0/1/2, -1 = no label), `subtask.success`,
`subtask.precondition_met` and `subtask.failure`. The exact segments (overlaps included) are stored per episode,
so `data import --format lerobot` gives back the same episodes, segments and labels.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from conditionnet.datasets.format import CONDITION_CLASSES, EpisodeMeta, Segment

from .errors import ImportInputError

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
CAMERA_PREFIX = "observation.images."
PROVENANCE_FILE = "meta/conditionnet.json"
#: the subtask of frames that lie outside every segment
NO_SUBTASK = "no action"
NONE = "none"
CHUNKS_SIZE = 1000  # files per chunk folder, as LeRobot
VIDEO_FILE_MB = 200  # a camera's video file is closed after the episode that takes it past this size
SEGMENTS_COLUMN = "conditionnet/segments"
EPISODE_ID_COLUMN = "conditionnet/episode_id"
SEGMENT_FIELDS = (
    "action",
    "subtask_index",
    "pre_start",
    "pre_end",
    "core_start",
    "core_end",
    "post_start",
    "post_end",
    "success",
    "precondition_met",
    "failure",
)
FRAME_FEATURES: dict[str, str] = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
    "subtask_index": "int64",
    "condition.phase": "string",
    "condition.label": "string",
    "condition.label_index": "int64",
    "subtask.success": "bool",
    "subtask.precondition_met": "bool",
    "subtask.failure": "string",
}


@dataclass
class ExportReport:
    out: Path
    episodes: int = 0
    frames: int = 0
    segments: int = 0
    cameras: tuple[str, ...] = ()
    video_files: int = 0

    def summary(self) -> str:
        return (
            f"exported {self.episodes} episode(s), {self.segments} segment(s), {self.frames} frame(s) per camera, "
            f"cameras {', '.join(self.cameras)} ({self.video_files} video file(s)) to {self.out} (LeRobot v3.0)"
        )


# ---------------------------------------------------------------------------------------------- per frame


def active_segments(meta: EpisodeMeta) -> list[int]:
    """Per frame, the index of its active segment (-1: none); on an overlap the later segment wins."""
    active = [-1] * meta.num_frames
    for k, seg in enumerate(meta.segments):
        for start, end in (seg.pre, seg.core, seg.post):
            for f in range(max(0, start), min(end, meta.num_frames)):
                active[f] = k
    return active


def frame_columns(meta: EpisodeMeta, subtask_index: dict[str, int]) -> dict[str, list]:
    """The subtask and condition columns of one episode's frames (module docstring)."""
    cols: dict[str, list] = {k: [] for k in FRAME_FEATURES if k.startswith(("subtask", "condition"))}
    for f, k in enumerate(active_segments(meta)):
        seg = meta.segments[k] if k >= 0 else None
        phase = seg.phase_of(f) if seg is not None else None
        label = seg.frame_labels().get(f) if seg is not None else None
        cols["subtask_index"].append(subtask_index[seg.action if seg is not None else NO_SUBTASK])
        cols["condition.phase"].append(phase or NONE)
        cols["condition.label"].append(CONDITION_CLASSES[label] if label is not None else NONE)
        cols["condition.label_index"].append(label if label is not None else -1)
        cols["subtask.success"].append(bool(seg.success) if seg is not None else False)
        cols["subtask.precondition_met"].append(bool(seg.precondition_met) if seg is not None else False)
        cols["subtask.failure"].append(seg.failure if seg is not None else NONE)
    return cols


def segment_rows(segments: Sequence[Segment], subtask_index: dict[str, int]) -> list[dict[str, Any]]:
    return [
        {
            "action": s.action,
            "subtask_index": subtask_index[s.action],
            "pre_start": s.pre[0],
            "pre_end": s.pre[1],
            "core_start": s.core[0],
            "core_end": s.core[1],
            "post_start": s.post[0],
            "post_end": s.post[1],
            "success": s.success,
            "precondition_met": s.precondition_met,
            "failure": s.failure,
        }
        for s in segments
    ]


def episode_task(meta: EpisodeMeta) -> str:
    """The episode's LeRobot task: its actions in order (an episode without segments: NO_SUBTASK)."""
    actions = [s.action for s in meta.segments]
    return ", then ".join(actions) if actions else NO_SUBTASK


# ---------------------------------------------------------------------------------------------- parquet


def write_indexed_table(path: Path, index_name: str, index_column: str, texts: Sequence[str]) -> None:
    """`index_column` = 0..n-1 with the text as the (pandas) index named `index_name`, as LeRobot writes
    meta/tasks.parquet: `pandas.read_parquet` then gives a frame indexed by the text."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({index_column: pa.array(range(len(texts)), pa.int64()), index_name: pa.array(texts, pa.string())})
    pandas_meta = {
        "index_columns": [index_name],
        "column_indexes": [],
        "columns": [
            {"name": index_column, "field_name": index_column, "pandas_type": "int64", "numpy_type": "int64"},
            {"name": index_name, "field_name": index_name, "pandas_type": "unicode", "numpy_type": "object"},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    for col in pandas_meta["columns"]:
        col["metadata"] = None
    table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    pq.write_table(table, path)


def _frame_table(rows: dict[str, list]):
    import pyarrow as pa

    types = {"float32": pa.float32(), "int64": pa.int64(), "string": pa.string(), "bool": pa.bool_()}
    return pa.table({k: pa.array(rows[k], types[FRAME_FEATURES[k]]) for k in FRAME_FEATURES})


def _segments_type():
    import pyarrow as pa

    types = {"action": pa.string(), "failure": pa.string(), "success": pa.bool_(), "precondition_met": pa.bool_()}
    return pa.list_(pa.struct([(k, types.get(k, pa.int64())) for k in SEGMENT_FIELDS]))


def _episodes_table(rows: list[dict[str, Any]]):
    import pyarrow as pa

    columns = {k: [r[k] for r in rows] for k in rows[0]}
    arrays = {k: pa.array(v, _segments_type()) if k == SEGMENTS_COLUMN else pa.array(v) for k, v in columns.items()}
    return pa.table(arrays)


# ---------------------------------------------------------------------------------------------- video


class _CameraVideo:
    """One camera's concatenated H.264 files: frames of consecutive episodes in one stream, a new file past
    VIDEO_FILE_MB (after a whole episode, so an episode never spans two files)."""

    def __init__(self, root: Path, key: str, fps: float, width: int, height: int, crf: int, max_mb: float):
        self.root, self.key, self.fps = root, key, fps
        self.width, self.height, self.crf, self.max_mb = width, height, crf, max_mb
        self.chunk_index, self.file_index = 0, 0
        self.frames_in_file = 0
        self.files = 0
        self._container = None
        self._stream = None

    @property
    def path(self) -> Path:
        return self.root / VIDEO_PATH.format(
            video_key=self.key, chunk_index=self.chunk_index, file_index=self.file_index
        )

    def _open(self) -> None:
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        rate = int(self.fps) if float(self.fps).is_integer() else Fraction(self.fps).limit_denominator(1000)
        # keyframe every 2 frames, as LeRobot encodes, so readers can seek to any frame cheaply
        stream = self._container.add_stream("libx264", rate=rate, options={"crf": str(self.crf), "g": "2"})
        stream.width, stream.height = self.width, self.height
        # yuv420p is what every LeRobot decoder reads; it needs even sides
        stream.pix_fmt = "yuv420p" if self.width % 2 == 0 and self.height % 2 == 0 else "yuv444p"
        self._stream = stream
        self.frames_in_file = 0
        self.files += 1

    def start_episode(self) -> dict[str, Any]:
        if self._container is None:
            self._open()
        return {
            f"videos/{self.key}/chunk_index": self.chunk_index,
            f"videos/{self.key}/file_index": self.file_index,
            f"videos/{self.key}/from_timestamp": self.frames_in_file / self.fps,
        }

    def write(self, frame) -> None:
        import av
        import numpy as np

        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.frames_in_file += 1

    def end_episode(self) -> dict[str, Any]:
        row = {f"videos/{self.key}/to_timestamp": self.frames_in_file / self.fps}
        if self.path.stat().st_size / 2**20 >= self.max_mb:
            self.close()
            self.file_index += 1
            if self.file_index == CHUNKS_SIZE:
                self.chunk_index, self.file_index = self.chunk_index + 1, 0
        return row

    def close(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            self._container = None


# ---------------------------------------------------------------------------------------------- export


def _features(info, fps: float) -> dict[str, dict[str, Any]]:
    height, width = info.image_size
    features: dict[str, dict[str, Any]] = {}
    for cam in info.cameras:
        features[CAMERA_PREFIX + cam] = {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": height,
                "video.width": width,
                "video.codec": "h264",
                "video.pix_fmt": "yuv420p" if height % 2 == 0 and width % 2 == 0 else "yuv444p",
                "video.is_depth_map": False,
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
            },
        }
    for key, dtype in FRAME_FEATURES.items():
        features[key] = {"dtype": dtype, "shape": [1], "names": None}
    return features


def _prepare_out(out: Path) -> Path:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ImportInputError(out, "already exists and is not empty", "pass a new --out folder (or delete this one)")
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".tmp-{out.name}-", dir=out.parent))


def export_lerobot(
    src: str | os.PathLike,
    out: str | os.PathLike,
    episode_ids: Sequence[str] | None = None,
    crf: int = 12,
    video_file_mb: float = VIDEO_FILE_MB,
    progress: bool = True,
) -> ExportReport:
    """Write the conditionnet dataset `src` as a LeRobot v3.0 dataset in the new folder `out` (atomic: built
    beside it and renamed into place when complete)."""
    from conditionnet.datasets import Dataset
    from conditionnet.datasets.progress import progress as progress_bar

    ds = Dataset(src)
    out = Path(out)
    eids = list(episode_ids) if episode_ids is not None else ds.episode_ids
    if not eids:
        raise ImportInputError(ds.root / "episodes", "holds no episode to export", "generate or import episodes first")
    metas = [ds.meta(e) for e in eids]
    fps = ds.info.fps
    subtasks = sorted({s.action for m in metas for s in m.segments})
    if any(k < 0 for m in metas for k in active_segments(m)):
        subtasks.append(NO_SUBTASK)
    subtask_index = {t: i for i, t in enumerate(subtasks)}
    tasks = sorted({episode_task(m) for m in metas})
    task_index = {t: i for i, t in enumerate(tasks)}

    tmp = _prepare_out(out)
    report = ExportReport(out, cameras=tuple(ds.info.cameras))
    height, width = ds.info.image_size
    videos = {
        cam: _CameraVideo(tmp, CAMERA_PREFIX + cam, fps, width, height, crf, video_file_mb) for cam in ds.info.cameras
    }
    frames: dict[str, list] = {k: [] for k in FRAME_FEATURES}
    episode_rows: list[dict[str, Any]] = []
    try:
        for ep_index, meta in enumerate(
            progress_bar(metas, desc="export lerobot", unit="episode", disable=not progress)
        ):
            row = _export_episode(ds, meta, ep_index, report.frames, videos, frames, subtask_index, task_index)
            episode_rows.append(row)
            report.episodes += 1
            report.frames += meta.num_frames
            report.segments += len(meta.segments)
        for video in videos.values():
            video.close()
        report.video_files = sum(v.files for v in videos.values())
        _write_meta(tmp, ds, frames, episode_rows, tasks, subtasks, report, video_file_mb)
        if out.exists():
            out.rmdir()  # empty: _prepare_out refused anything else
        os.replace(tmp, out)
    except BaseException:
        for video in videos.values():
            try:
                video.close()
            except Exception:  # the original error is the one to report
                pass
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


def _export_episode(ds, meta, ep_index, first_index, videos, frames, subtask_index, task_index) -> dict[str, Any]:
    n = meta.num_frames
    row: dict[str, Any] = {"episode_index": ep_index, "tasks": [episode_task(meta)], "length": n}
    for cam, video in videos.items():
        if cam not in meta.cameras:
            raise ImportInputError(
                ds.episode_dir(meta.episode_id) / "episode.json",
                f"has no camera {cam!r}, which dataset.json lists",
                "export a dataset whose episodes all have its cameras (`conditionnet data validate`)",
            )
        row.update(video.start_episode())
        count = 0
        for frame in ds.iter_frames(meta.episode_id, cam):
            if count == n:
                break
            video.write(frame)
            count += 1
        if count < n:
            raise ImportInputError(
                ds.camera_path(meta.episode_id, cam)[0],
                f"ends after {count} of {n} frames",
                "re-write the episode (`conditionnet data validate` lists such videos)",
            )
        row.update(video.end_episode())
    fps = ds.info.fps
    frames["timestamp"] += [i / fps for i in range(n)]
    frames["frame_index"] += list(range(n))
    frames["episode_index"] += [ep_index] * n
    frames["index"] += list(range(first_index, first_index + n))
    frames["task_index"] += [task_index[episode_task(meta)]] * n
    for key, values in frame_columns(meta, subtask_index).items():
        frames[key] += values
    row.update(
        {
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": first_index,
            "dataset_to_index": first_index + n,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            EPISODE_ID_COLUMN: meta.episode_id,
            SEGMENTS_COLUMN: segment_rows(meta.segments, subtask_index),
        }
    )
    return row


def _write_meta(tmp: Path, ds, frames, episode_rows, tasks, subtasks, report, video_file_mb: float) -> None:
    import pyarrow.parquet as pq

    from conditionnet.datasets.split import read_split
    from conditionnet.fileio import write_json_atomic

    fps = ds.info.fps
    data = tmp / DATA_PATH.format(chunk_index=0, file_index=0)
    data.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_frame_table(frames), data)
    episodes = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_episodes_table(episode_rows), episodes)
    write_indexed_table(tmp / "meta" / "tasks.parquet", "task", "task_index", tasks)
    write_indexed_table(tmp / "meta" / "subtasks.parquet", "subtask", "subtask_index", subtasks)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": None,
        "total_episodes": report.episodes,
        "total_frames": report.frames,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": max(1, int(video_file_mb)),
        "fps": int(fps) if float(fps).is_integer() else fps,
        "splits": {"train": f"0:{report.episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": _features(ds.info, fps),
    }
    write_json_atomic(tmp / "meta" / "info.json", info)
    try:
        split = read_split(ds.root)
    except FileNotFoundError:
        split = None
    write_json_atomic(tmp / PROVENANCE_FILE, {"source": str(ds.root), "dataset": ds.info.to_json(), "split": split})
