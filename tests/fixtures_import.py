"""Tiny source datasets in each layout the importers read, written the way the original tools write them.

Frames are small (24x32, landscape) flat colours whose grey level encodes (episode, frame), so a test can tell
after resizing, cropping and H.264 which source frame landed where: level(e, i) = 30 + 60*e + 12*i.
"""

from __future__ import annotations

import io
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
from PIL import Image

H, W = 24, 32


def level(episode: int, frame: int) -> int:
    return (30 + 60 * episode + 12 * frame) % 256


def frame(episode: int, i: int, h: int = H, w: int = W) -> np.ndarray:
    img = np.full((h, w, 3), level(episode, i), np.uint8)
    img[:, : w // 8, 0] = 255  # a red stripe on the far left: cut off by the centre crop
    return img


def encode_mp4(frames, fps: float, target) -> None:
    """H.264 yuv420p MP4 (what LeRobot writes with vcodec='h264'); target is a path or a BytesIO."""
    import av

    container = av.open(target if isinstance(target, io.BytesIO) else str(target), mode="w", format="mp4")
    stream = container.add_stream(
        "libx264", rate=Fraction(fps).limit_denominator(1000), options={"crf": "10", "g": "2"}
    )
    first = frames[0]
    stream.height, stream.width = first.shape[:2]
    stream.pix_fmt = "yuv420p"
    for f in frames:
        for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()


def mp4_bytes(frames, fps: float) -> bytes:
    buf = io.BytesIO()
    encode_mp4(frames, fps, buf)
    return buf.getvalue()


# ------------------------------------------------------------------------------------------------ FAILURE


def make_failure(root: Path, bags=None, fps: float = 30.0) -> Path:
    """imgs_awb/<action>/<bag>/NNNN.png (+ NNNN.txt timestamps) and annotation/<action>.csv (name,label)."""
    bags = bags or {"place": [(3, 0, 9), (7, 1, 9)], "pour": [(2, 1, 6)]}  # (bag, label, frames)
    e = 0
    for action, items in bags.items():
        lines = ["name,label"]
        for bag, label, n in items:
            d = root / "imgs_awb" / action / str(bag)
            d.mkdir(parents=True)
            for i in range(n):
                Image.fromarray(frame(e, i)).save(d / f"{i:04d}.png")
                (d / f"{i:04d}.txt").write_text(f"{1600000000.0 + i / fps:.6f}\n")
            lines.append(f"{bag},{label}")
            e += 1
        (root / "annotation").mkdir(exist_ok=True)
        (root / "annotation" / f"{action}.csv").write_text("\n".join(lines) + "\n")
    return root


# ------------------------------------------------------------------------------------------------ INVERSE_TAS


def make_tas(root: Path) -> Path:
    """mapping.txt, annotations/<rec>.txt (a label per frame), frames/<rec>_<camera>/00000.png."""
    (root / "annotations").mkdir(parents=True)
    (root / "mapping.txt").write_text("0 pick_up_bottle\n1 pour_juice_into_cup\n2 no_action")
    recs = {
        "pour_01": ["no_action"] * 2 + ["pick_up_bottle"] * 6 + ["pour_juice_into_cup"] * 6 + ["no_action"] * 2,
        "pour_02": ["pick_up_bottle"] * 6 + ["no_action"] * 3,
    }
    for e, (rec, labels) in enumerate(recs.items()):
        (root / "annotations" / f"{rec}.txt").write_text("\n".join(labels) + "\n")
        for cam in ("front", "wrist_cam"):
            d = root / "frames" / f"{rec}_{cam}"
            d.mkdir(parents=True)
            for i in range(len(labels)):
                Image.fromarray(frame(e, i)).save(d / f"{i:05d}.png")
    return root


# ------------------------------------------------------------------------------------------------ REASSEMBLE


def make_reassemble(path: Path, n: int = 24, fps: float = 10.0) -> Path:
    """One REASSEMBLE-style .h5: videos as opaque MP4 byte strings, timestamps, nested segments_info."""
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = 1736500000.0
    with h5py.File(path, "w") as f:
        f["hama1"] = np.void(mp4_bytes([frame(0, i) for i in range(n)], fps))
        # the wrist camera runs at twice the rate: nearest-in-time alignment must pick every other frame
        f["hand"] = np.void(mp4_bytes([frame(1, i // 2) for i in range(2 * n)], 2 * fps))
        f["hand_audio"] = np.void(b"ID3 not really mp3")
        f["timestamps/hama1"] = (t0 + np.arange(n) / fps).reshape(-1, 1)
        f["timestamps/hand"] = (t0 + np.arange(2 * n) / (2 * fps)).reshape(-1, 1)
        f["robot_state/joint_positions"] = np.zeros((n, 7))

        def seg(group, index, text, start, end, success):
            g = group.create_group(str(index))
            g["index"] = index
            g["start"] = t0 + start / fps
            g["end"] = t0 + end / fps
            g["success"] = success
            g["text"] = np.bytes_(text.encode())
            return g

        info = f.create_group("segments_info")
        seg(info, 0, "No action.", 0, 3, True)
        pick = seg(info, 1, "Pick round peg 1.", 3, 15, True)
        low = pick.create_group("low_level")
        seg(low, 0, "Approach", 3, 8, True)
        seg(low, 1, "Grasp", 8, 15, True)
        seg(info, 2, "Insert round peg 1.", 15, 23, False)  # no low-level skills: kept whole
    return path


# ------------------------------------------------------------------------------------------------ LeRobot


def _lerobot_info(version: str, fps: int, keys, lengths, data_path, video_path, extra=None, image_keys=()) -> dict:
    features = {k: {"dtype": "image", "shape": [H, W, 3], "names": ["height", "width", "channel"]} for k in image_keys}
    features |= {
        k: {
            "dtype": "video",
            "shape": [H, W, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.fps": float(fps),
                "video.codec": "h264",
                "video.pix_fmt": "yuv420p",
                "video.height": H,
                "video.width": W,
                "video.channels": 3,
                "has_audio": False,
            },
        }
        for k in keys
    }
    features.update(
        {
            "observation.state": {"dtype": "float32", "shape": [2], "names": ["x", "y"]},
            "action": {"dtype": "float32", "shape": [2], "names": ["x", "y"]},
            "next.success": {"dtype": "bool", "shape": [1], "names": None},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        }
    )
    info = {
        "codebase_version": version,
        "robot_type": "so100",
        "total_episodes": len(lengths),
        "total_frames": sum(lengths),
        "total_tasks": 2,
        "chunks_size": 1000,
        "fps": fps,
        "splits": {"train": f"0:{len(lengths)}"},
        "data_path": data_path,
        "video_path": video_path,
        "features": features,
    }
    info.update(extra or {})
    return info


def _png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def _frame_table(ep: int, n: int, start_index: int, fps: int, task_index, success, image_keys=()):
    import pyarrow as pa

    # `image` features are HF datasets Image structs {bytes, path} embedded in the table (LeRobot's embed_images)
    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    images = {
        k: pa.array([{"bytes": _png(frame(ep, i)), "path": f"frame_{i:06d}.png"} for i in range(n)], image_type)
        for k in image_keys
    }
    return pa.table(
        {
            **images,
            "observation.state": pa.array([[float(i), 0.0] for i in range(n)], pa.list_(pa.float32())),
            "action": pa.array([[0.0, float(i)] for i in range(n)], pa.list_(pa.float32())),
            "next.success": pa.array(success, pa.bool_()),
            "timestamp": pa.array([i / fps for i in range(n)], pa.float32()),
            "frame_index": pa.array(range(n), pa.int64()),
            "episode_index": pa.array([ep] * n, pa.int64()),
            "index": pa.array(range(start_index, start_index + n), pa.int64()),
            "task_index": pa.array(task_index, pa.int64()),
        }
    )


TASKS = ["Pick up the cube.", "Place the cube in the box."]


def _episodes(lengths):
    """Episode 0: one task, succeeded at the end; episode 1: two tasks in a row, never succeeded."""
    out = []
    for ep, n in enumerate(lengths):
        if ep == 0:
            tasks, idx, succ = [TASKS[0]], [0] * n, [False] * (n - 1) + [True]
        else:
            half = n // 2
            tasks, idx, succ = TASKS, [0] * half + [1] * (n - half), [False] * n
        out.append((ep, n, tasks, idx, succ))
    return out


def make_lerobot_v21(
    root: Path, lengths=(9, 12), fps: int = 10, keys=("observation.images.top",), image_keys=()
) -> Path:
    """v2.1: one parquet and one MP4 per camera per episode; `image_keys` are stored as PNGs in the parquet."""
    import pyarrow.parquet as pq

    info = _lerobot_info(
        "v2.1",
        fps,
        keys,
        lengths,
        "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4" if keys else None,
        {"total_chunks": 1, "total_videos": len(lengths) * len(keys)},
        image_keys,
    )
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    (root / "meta" / "tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASKS))
    )
    ep_lines = []
    start = 0
    for ep, n, tasks, idx, succ in _episodes(lengths):
        ep_lines.append(json.dumps({"episode_index": ep, "tasks": tasks, "length": n}) + "\n")
        path = root / info["data_path"].format(episode_chunk=0, episode_index=ep)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(_frame_table(ep, n, start, fps, idx, succ, image_keys), path)
        for key in keys:
            vpath = root / info["video_path"].format(episode_chunk=0, video_key=key, episode_index=ep)
            vpath.parent.mkdir(parents=True, exist_ok=True)
            encode_mp4([frame(ep, i) for i in range(n)], fps, vpath)
        start += n
    (root / "meta" / "episodes.jsonl").write_text("".join(ep_lines))
    return root


def make_lerobot_v30(root: Path, lengths=(9, 12), fps: int = 10, keys=("observation.images.top",)) -> Path:
    """v3.0: all episodes in one data file and, per camera, one concatenated video file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = _lerobot_info(
        "v3.0",
        fps,
        keys,
        lengths,
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        {"data_files_size_in_mb": 100, "video_files_size_in_mb": 200},
    )
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    pq.write_table(
        pa.table({"task_index": pa.array([0, 1], pa.int64()), "task": TASKS}), root / "meta" / "tasks.parquet"
    )
    tables, rows, frames = [], [], []
    start = 0
    for ep, n, tasks, idx, succ in _episodes(lengths):
        tables.append(_frame_table(ep, n, start, fps, idx, succ))
        row = {
            "episode_index": ep,
            "tasks": tasks,
            "length": n,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for key in keys:
            row.update(
                {
                    f"videos/{key}/chunk_index": 0,
                    f"videos/{key}/file_index": 0,
                    f"videos/{key}/from_timestamp": start / fps,
                    f"videos/{key}/to_timestamp": (start + n) / fps,
                }
            )
        rows.append(row)
        frames += [frame(ep, i) for i in range(n)]
        start += n
    data = root / info["data_path"].format(chunk_index=0, file_index=0)
    data.parent.mkdir(parents=True)
    pq.write_table(pa.concat_tables(tables), data)
    pq.write_table(pa.Table.from_pylist(rows), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    for key in keys:
        vpath = root / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
        vpath.parent.mkdir(parents=True)
        encode_mp4(frames, fps, vpath)
    return root


# ------------------------------------------------------------------------------------------------ folder


def make_folder(root: Path, fps: float = 10.0) -> Path:
    """ep_a/front.mp4 + ep_a/side/*.png (two cameras), ep_b/... and the segments CSV."""
    for e, (eid, n) in enumerate([("ep_a", 12), ("ep_b", 10)]):
        d = root / eid
        (d / "side").mkdir(parents=True)
        encode_mp4([frame(e, i) for i in range(n)], fps, d / "front.mp4")
        for i in range(n):
            Image.fromarray(frame(e, i)).save(d / "side" / f"{i:06d}.png")
    (root / "segments.csv").write_text(
        "episode,action,pre_start,pre_end,core_start,core_end,post_start,post_end,success,precondition_met,failure\n"
        "ep_a,pick up bottle,0,3,3,6,6,9,1,1,none\n"
        "ep_a,pour juice into cup,6,9,9,10,10,12,0,1,spill\n"
        "ep_b,wipe table,0,3,3,7,7,10,1,,\n"
    )
    return root
