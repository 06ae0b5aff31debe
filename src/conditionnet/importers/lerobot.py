"""LeRobotDataset on disk, codebase versions v2.1 (and v2.0) and v3.0.

v2.1 (lerobot/common/datasets/utils.py before v3.0):
    meta/info.json      codebase_version, fps, features (dtype "video" = a camera), chunks_size,
                        data_path  "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                        video_path "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    meta/episodes.jsonl {"episode_index", "tasks": [...], "length"}; meta/tasks.jsonl {"task_index", "task"}
    episode_chunk = episode_index // chunks_size

v3.0 (src/lerobot/datasets/utils.py):
    meta/episodes/chunk-XXX/file-YYY.parquet  one row per episode: episode_index, tasks, length,
        data/chunk_index, data/file_index, videos/<key>/{chunk_index, file_index, from_timestamp, to_timestamp}
    data_path  "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet" (many episodes per file)
    video_path "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" (episodes concatenated;
        an episode is the frames with from_timestamp <= t < to_timestamp)
    meta/tasks.parquet  task_index, indexed by task text

Frame tables carry timestamp, frame_index, episode_index, index, task_index. Without a segments CSV, the
segments are, in this order of preference: the exact segments of a conditionnet export (the episodes' column
`conditionnet/segments`, `export_lerobot.py`); each run of equal subtask_index (LeRobot's subtask annotations,
texts in meta/subtasks.parquet); each run of equal task_index (its text the task). Runs are split in thirds;
`next.success`, when the dataset records it, decides their success. Features of dtype "image" (PNG bytes inside
the frame table) are cameras too.
"""

from __future__ import annotations

import io
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ImportInputError
from .export_lerobot import EPISODE_ID_COLUMN, NO_SUBTASK, SEGMENTS_COLUMN
from .frames import iter_video, read_image, select_frames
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


def camera_name(key: str, keys: list[str]) -> str:
    short = key.split(".")[-1]
    if sum(1 for k in keys if k.split(".")[-1] == short) > 1:
        short = key
    return re.sub(r"[^A-Za-z0-9_-]", "_", short)


def episode_id(index: int) -> str:
    return f"episode_{index:06d}"


def _resolve(name: str) -> str:
    return episode_id(int(name)) if name.isdigit() else name


FRAME_COLUMNS = ("episode_index", "frame_index", "task_index", "subtask_index", "next.success")


def _read_table(path: Path, columns: tuple[str, ...] | None = None):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise ImportInputError(path, "parquet file not found", "restore the dataset file (or re-download the dataset)")
    try:
        if columns is not None:
            names = pq.read_schema(path).names
            columns = tuple(c for c in columns if c in names)
        return pq.read_table(path, columns=list(columns) if columns is not None else None)
    except (pa.ArrowException, OSError) as exc:
        raise ImportInputError(path, f"unreadable parquet ({exc})", "re-download or re-write the file") from None


def _episode_rows(tables: dict, path: Path, episode: int):
    """The frame rows of one episode; a v3.0 data file holds many episodes, so each file is read once
    (only the columns the importer uses)."""
    import pyarrow.compute as pc

    if path not in tables:
        tables[path] = _read_table(path, FRAME_COLUMNS)
    table = tables[path]
    if "episode_index" in table.column_names:
        table = table.filter(pc.equal(table["episode_index"], episode))
    if "frame_index" in table.column_names:
        table = table.sort_by("frame_index")
    return table


def _jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        raise ImportInputError(path, "not found", "a v2.1 dataset needs meta/episodes.jsonl and meta/tasks.jsonl")
    out = []
    for line, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not text.strip():
            continue
        try:
            out.append(json.loads(text))
        except json.JSONDecodeError as exc:
            raise ImportInputError(path, f"invalid JSON ({exc.msg})", "write one JSON object per line", line) from None
    return out


def _v3_frames(path: Path, name: str, start: float, end: float, length: int, fps: float) -> Iterator:
    """The frames of one episode inside a concatenated v3.0 video, chosen by presentation time."""
    eps = 0.5 / fps
    count = 0
    for t, frame in iter_video(path, name, with_time=True):
        if t is None or t < start - eps:
            continue
        if t >= end - eps or count >= length:
            break
        count += 1
        yield frame


def _parquet_images(root: Path, path: Path, key: str, episode: int) -> Iterator:
    """Frames of an `image` feature: PNG/JPEG bytes in the frame table (HF datasets' Image struct
    {bytes, path}); a row without bytes names a file relative to the dataset root."""
    import pyarrow.compute as pc
    from PIL import Image, UnidentifiedImageError

    table = _read_table(path, (key, "episode_index", "frame_index"))
    if "episode_index" in table.column_names:
        table = table.filter(pc.equal(table["episode_index"], episode))
    if "frame_index" in table.column_names:
        table = table.sort_by("frame_index")
    if key not in table.column_names:
        raise ImportInputError(path, f"has no column {key!r}", "re-write the frame table with LeRobot")
    for i, cell in enumerate(table[key].to_pylist()):
        data = cell.get("bytes") if isinstance(cell, dict) else cell
        try:
            if data:
                with Image.open(io.BytesIO(data)) as im:
                    yield np.asarray(im.convert("RGB"))
            elif isinstance(cell, dict) and cell.get("path"):
                yield read_image(root / cell["path"])
            else:
                raise ImportInputError(
                    path,
                    f"episode {episode} frame {i} of {key} holds no image",
                    "re-write the frame table with LeRobot",
                )
        except (OSError, UnidentifiedImageError) as exc:
            raise ImportInputError(
                path,
                f"episode {episode} frame {i} of {key}: unreadable image ({exc})",
                "re-write the frame table with LeRobot",
            ) from None


def _index_column(table, column: str, texts: dict[int, str], n: int, where: Path, meta_file: str):
    """The per-frame values of `column` checked against `texts`, or None when the table lacks them."""
    if column not in table.column_names or table.num_rows != n:
        return None
    idx = table[column].to_pylist()
    bad = next((i for i, t in enumerate(idx) if t not in texts), None) if texts else None
    if bad is not None:
        raise ImportInputError(
            where,
            f"{column} {idx[bad]} (frame {bad}) is outside the dataset's {meta_file} "
            f"({', '.join(map(str, sorted(texts)))})",
            f"add the text to meta/{meta_file} or correct the frame table",
        )
    return idx


def _segments_from_table(
    table, tasks: dict[int, str], default_task: str, n: int, where: Path, subtasks: dict[int, str] | None = None
):
    """(text, start, end, success, measured) per run of subtask_index (when the dataset has subtasks) or of
    task_index; the whole episode when the table has neither."""
    cols = table.column_names
    success = table["next.success"].to_pylist() if "next.success" in cols and table.num_rows == n else None
    idx = _index_column(table, "task_index", tasks, n, where, "tasks")
    sub = _index_column(table, "subtask_index", subtasks, n, where, "subtasks") if subtasks else None
    if sub is not None:
        idx, tasks = sub, subtasks or {}
    elif idx is None:
        idx = [None] * n
    out = []
    start = 0
    for i in range(1, n + 1):
        if i == n or idx[i] != idx[start]:
            text = tasks.get(idx[start], default_task) if idx[start] is not None else default_task
            ok = True if success is None else bool(any(success[start:i]))
            out.append((text, start, i, ok, success is not None))
            start = i
    return out


def _indexed_texts(path: Path, name: str) -> dict[int, str]:
    """index -> text of meta/tasks.parquet or meta/subtasks.parquet (the text is the pandas index LeRobot
    writes, a column `name` or `__index_level_0__`); {} when the file is absent."""
    if not path.is_file():
        return {}
    t = _read_table(path).to_pydict()
    text_col = next((c for c in (name, "__index_level_0__") if c in t), None)
    if not text_col or f"{name}_index" not in t:
        raise ImportInputError(
            path, f"needs the columns {name}_index and {name} (text)", "re-write the file with LeRobot"
        )
    return {int(i): str(s) for i, s in zip(t[f"{name}_index"], t[text_col])}


def _exported_segments(rows: list[dict[str, Any]], where: Path, eid: str) -> list[PlannedSegment]:
    """The exact segments a conditionnet export stores per episode (`conditionnet/segments`)."""
    out = []
    for i, r in enumerate(rows):
        try:
            ranges = tuple((int(r[f"{p}_start"]), int(r[f"{p}_end"])) for p in ("pre", "core", "post"))
            out.append(
                PlannedSegment(
                    canonical_text(str(r["action"])),
                    ranges,  # type: ignore[arg-type]
                    bool(r["success"]),
                    bool(r["precondition_met"]),
                    str(r["failure"]),
                    str(where),
                    None,
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ImportInputError(
                where,
                f"episode {eid}: {SEGMENTS_COLUMN}[{i}] is malformed ({exc!r})",
                "re-export the dataset with `conditionnet data export --format lerobot`",
            ) from None
    return out


def plan(src: Path, segments_csv: Path | None, report: ImportReport) -> tuple[list[EpisodePlan], float | None]:
    info_path = src / "meta" / "info.json"
    if not info_path.is_file():
        raise ImportInputError(info_path, "not found", "pass the root of a LeRobotDataset (it holds meta/info.json)")
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ImportInputError(info_path, f"invalid JSON ({exc.msg})", "repair info.json", exc.lineno) from None
    version = str(info.get("codebase_version", ""))
    major = version.lstrip("v").split(".")[0]
    if major not in ("2", "3"):
        raise ImportInputError(
            info_path, f"codebase_version {version!r} is not supported", "convert it with LeRobot to v2.1 or v3.0"
        )
    fps = float(info.get("fps") or 0)
    if fps <= 0:
        raise ImportInputError(info_path, "no positive 'fps'", "set fps in info.json")
    features = info.get("features") or {}
    video_keys = [k for k, ft in features.items() if ft.get("dtype") == "video"]
    image_keys = [k for k, ft in features.items() if ft.get("dtype") == "image"]
    if not video_keys and not image_keys:
        raise ImportInputError(
            info_path, "declares no feature with dtype 'video' or 'image'", "record the cameras as videos (or images)"
        )
    cams = {k: camera_name(k, video_keys + image_keys) for k in video_keys + image_keys}
    data_path, video_path = info.get("data_path"), info.get("video_path")
    if not data_path or (video_keys and not video_path):
        raise ImportInputError(info_path, "lacks data_path or video_path", "restore the templates LeRobot writes")
    meta = src / "meta"

    episodes: list[dict[str, Any]] = []
    tasks: dict[int, str] = {}
    subtasks: dict[int, str] = {}
    if major == "2":
        chunks = int(info.get("chunks_size", 1000))
        for row in _jsonl(meta / "tasks.jsonl"):
            tasks[int(row["task_index"])] = str(row["task"])
        for row in _jsonl(meta / "episodes.jsonl"):
            ep = int(row["episode_index"])
            chunk = ep // chunks
            episodes.append(
                {
                    "index": ep,
                    "tasks": list(row.get("tasks") or []),
                    "length": int(row["length"]),
                    "data": src / data_path.format(episode_chunk=chunk, episode_index=ep),
                    "videos": {
                        k: (src / video_path.format(episode_chunk=chunk, video_key=k, episode_index=ep), None, None)
                        for k in video_keys
                    },
                }
            )
    else:
        tasks = _indexed_texts(meta / "tasks.parquet", "task")
        subtasks = _indexed_texts(meta / "subtasks.parquet", "subtask")
        files = sorted((meta / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise ImportInputError(
                meta / "episodes",
                "holds no chunk-*/file-*.parquet",
                "a v3.0 dataset lists its episodes there; re-download the meta folder",
            )
        for file in files:
            for row in _read_table(file).to_pylist():
                ep = int(row["episode_index"])
                try:
                    videos = {
                        k: (
                            src
                            / video_path.format(
                                video_key=k,
                                chunk_index=int(row[f"videos/{k}/chunk_index"]),
                                file_index=int(row[f"videos/{k}/file_index"]),
                            ),
                            float(row[f"videos/{k}/from_timestamp"]),
                            float(row[f"videos/{k}/to_timestamp"]),
                        )
                        for k in video_keys
                    }
                    data = src / data_path.format(
                        chunk_index=int(row["data/chunk_index"]), file_index=int(row["data/file_index"])
                    )
                except KeyError as exc:
                    raise ImportInputError(
                        file, f"episode {ep} lacks column {exc}", "re-create the episode metadata with LeRobot"
                    ) from None
                episodes.append(
                    {
                        "index": ep,
                        "tasks": list(row.get("tasks") or []),
                        "length": int(row["length"]),
                        "data": data,
                        "videos": videos,
                        "id": row.get(EPISODE_ID_COLUMN),
                        "segments": row.get(SEGMENTS_COLUMN),
                        "meta_file": file,
                    }
                )

    plans = []
    natives: dict[str, list] = {}
    exact: dict[str, list[PlannedSegment]] = {}
    tables: dict[Path, object] = {}
    for ep in sorted(episodes, key=lambda e: e["index"]):
        eid = ep.get("id") or episode_id(ep["index"])
        n = ep["length"]
        if len(ep["tasks"]) > 1:
            report.warn(f"{eid}: several tasks {ep['tasks']}; segments follow the per-frame task_index")
        default_task = ep["tasks"][0] if ep["tasks"] else ""
        table = _episode_rows(tables, ep["data"], ep["index"]) if ep["data"].is_file() else None
        if table is None:
            report.warn(f"{eid}: data file {ep['data']} missing; task and success come from the episode metadata")
        sources = {}
        for key, (path, start, end) in ep["videos"].items():
            if not path.is_file():
                raise ImportInputError(
                    path,
                    f"video of camera {key} for {eid} not found",
                    "restore the MP4 (or re-download the dataset's videos/ folder)",
                )
            name = str(path)
            if start is None:
                opener = lambda p=path, nm=name, k=n: select_frames(iter_video(p, nm), range(k), nm)  # noqa: E731
            else:
                opener = lambda p=path, nm=name, s=start, e=end, k=n: _v3_frames(p, nm, s, e, k, fps)  # noqa: E731
            sources[cams[key]] = CameraSource(name, opener)
        for key in image_keys:
            if not ep["data"].is_file():
                raise ImportInputError(
                    ep["data"],
                    f"frame table with the images of {key} for {eid} not found",
                    "restore the parquet file (or re-download the dataset's data/ folder)",
                )
            sources[cams[key]] = CameraSource(
                f"{ep['data']}:{key}", lambda p=ep["data"], k=key, e=ep["index"]: _parquet_images(src, p, k, e)
            )
        if table is not None:
            natives[eid] = _segments_from_table(table, tasks, default_task, n, ep["data"], subtasks)
            if table.num_rows != n:
                report.warn(
                    f"{eid}: {ep['data']} has {table.num_rows} frame rows, the episode metadata says {n}; "
                    "task and success come from the episode metadata"
                )
        else:
            natives[eid] = [(default_task, 0, n, True, False)]
        if ep.get("segments") is not None:
            exact[eid] = _exported_segments(ep["segments"], ep["meta_file"], eid)
        plans.append(
            EpisodePlan(
                eid,
                str(src),
                sources,
                n,
                [],
                source_fps=fps,
                extra={"lerobot_episode_index": ep["index"], "tasks": ep["tasks"], "codebase_version": version},
            )
        )

    rows = (
        rows_by_episode(
            read_segments_csv(segments_csv),
            [p.episode_id for p in plans],
            _resolve,
            f"{src} (episode = episode_index or episode_NNNNNN)",
        )
        if segments_csv
        else {}
    )
    assumed = False
    for p in plans:
        if p.episode_id in rows:
            task = p.extra["tasks"][0] if p.extra["tasks"] else None
            for row in rows[p.episode_id]:
                p.segments.append(
                    segment_from_row(
                        row, task, thirds(0, p.num_frames), None, "fill 'action' (the episode has no task text)"
                    )
                )
            continue
        if p.episode_id in exact:
            p.segments.extend(exact[p.episode_id])
            continue
        for text, s, e, ok, _measured in natives[p.episode_id]:
            default = thirds(s, e)
            if text == NO_SUBTASK:
                continue  # frames a conditionnet export marks as outside every segment
            if not text or default is None:
                report.skip(
                    f"{p.episode_id} frames {s}-{e - 1}",
                    "no task text" if not text else f"{e - s} frame(s): too few for pre/core/post",
                )
                continue
            assumed = True
            p.segments.append(
                PlannedSegment(
                    canonical_text(text), default, ok, True, "none" if ok else "failure", str(src / "meta"), None
                )
            )
    if assumed:
        report.warn(
            "episodes without a --segments row: one segment per task, pre = first third, post = last "
            "third; success from next.success where recorded, else assumed"
        )
    return plans, fps
