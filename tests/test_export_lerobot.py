"""`data export --format lerobot`: a LeRobotDataset v3.0 with subtasks and condition labels, and its round trip.

lerobot itself does not install beside our torch (it pins an older one), so the layout is checked against
LeRobot's v3.0 schema as its dataset code reads it (docs/import.md, "Export to LeRobot"): info.json keys and path templates, the default frame
features, meta/tasks.parquet and meta/subtasks.parquet indexed by their text (pandas metadata), the episodes'
data and video locations, and video timestamps that select each episode's frames.
"""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from conditionnet.cli import main
from conditionnet.datasets import Dataset, DatasetWriter, Segment
from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.importers import ImportInputError, import_dataset
from conditionnet.importers.export_lerobot import NO_SUBTASK, export_lerobot

SIZE = 32


def _frame(e: int, i: int, cam: int) -> np.ndarray:
    img = np.zeros((SIZE, SIZE, 3), np.uint8)
    img[:] = (40 + 50 * e + 5 * i) % 256
    img[:, :, 2] = 60 + 100 * cam
    return img


def make_source(root):
    """Two episodes: a two-action task whose post of action 0 overlaps the pre of action 1, with one last frame
    outside every segment; and one failed action whose precondition was not met."""
    w = DatasetWriter(root, suite="bartending", fps=10, cameras=("front", "side"), image_size=(SIZE, SIZE), video="png")
    with w.episode("task-a") as ep:
        for i in range(13):
            ep.add_frame({"front": _frame(0, i, 0), "side": _frame(0, i, 1)})
        ep.add_segment(Segment("pick up bottle", (0, 3), (3, 5), (5, 7)))
        ep.add_segment(Segment("pour juice into cup", (5, 7), (7, 9), (9, 12), success=False, failure="spill"))
    with w.episode("act-b") as ep:
        for i in range(9):
            ep.add_frame({"front": _frame(1, i, 0), "side": _frame(1, i, 1)})
        ep.add_segment(
            Segment("pick up cloth", (0, 3), (3, 6), (6, 9), False, precondition_met=False, failure="missing_object")
        )
    w.write_split(seed=0)
    return root


def test_frame_table_carries_subtasks_phases_and_labels(tmp_path):
    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    export_lerobot(src, out, progress=False)
    subtasks = pq.read_table(out / "meta/subtasks.parquet").to_pydict()
    assert subtasks["subtask"] == ["pick up bottle", "pick up cloth", "pour juice into cup", NO_SUBTASK]
    assert subtasks["subtask_index"] == [0, 1, 2, 3]
    rows = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    # episodes are written in id order: act-b (index 0), then task-a (index 1)
    a = [i for i, e in enumerate(rows["episode_index"]) if e == 1]
    assert len(a) == 13 and rows["index"][a[0]] == 9 and rows["frame_index"][a[0]] == 0
    col = lambda k: [rows[k][i] for i in a]  # noqa: E731
    # the overlap frames 5, 6 belong to the later action (its pre); frame 12 lies outside every segment
    assert col("subtask_index") == [0] * 5 + [2] * 7 + [3]
    assert col("condition.phase") == ["pre"] * 3 + ["core"] * 2 + ["pre"] * 2 + ["core"] * 2 + ["post"] * 3 + ["none"]
    labels = ["precondition"] * 3 + ["none"] * 2 + ["precondition"] * 2 + ["none"] * 2 + ["unsatisfied"] * 3
    assert col("condition.label") == labels + ["none"]
    assert col("condition.label_index") == [0] * 3 + [-1] * 2 + [0] * 2 + [-1] * 2 + [2] * 3 + [-1]
    assert col("subtask.failure") == ["none"] * 5 + ["spill"] * 7 + ["none"]
    assert col("subtask.success") == [True] * 5 + [False] * 8
    b = [i for i, e in enumerate(rows["episode_index"]) if e == 0]
    assert {rows["condition.label"][i] for i in b} == {"unsatisfied", "none"}
    assert {rows["subtask.precondition_met"][i] for i in b} == {False}
    assert rows["timestamp"][a[3]] == pytest.approx(0.3)


def test_layout_matches_lerobot_v30(tmp_path):
    import av

    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    export_lerobot(src, out, progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and isinstance(info["fps"], int)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 22, 2)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    feats = info["features"]
    for key, dtype in {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64"}.items():
        assert feats[key] == {"dtype": dtype, "shape": [1], "names": None}
    assert feats["observation.images.front"]["dtype"] == "video"
    assert feats["observation.images.front"]["shape"] == [SIZE, SIZE, 3]
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    assert set(data.column_names) == {k for k, f in feats.items() if f["dtype"] != "video"}
    # tasks/subtasks: LeRobot reads them with pandas.read_parquet, indexed by the text
    for name in ("tasks", "subtasks"):
        meta = json.loads(pq.read_schema(out / f"meta/{name}.parquet").metadata[b"pandas"])
        assert meta["index_columns"] == [name[:-1]]
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    assert tasks["task"] == ["pick up bottle, then pour juice into cup", "pick up cloth"]
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [(e["episode_index"], e["length"], e["dataset_from_index"], e["dataset_to_index"]) for e in eps] == [
        (0, 9, 0, 9),
        (1, 13, 9, 22),
    ]
    assert eps[1]["tasks"] == ["pick up bottle, then pour juice into cup"]
    key = "videos/observation.images.side"
    assert (eps[1][f"{key}/from_timestamp"], eps[1][f"{key}/to_timestamp"]) == pytest.approx((0.9, 2.2))
    video = out / "videos/observation.images.side/chunk-000/file-000.mp4"
    with av.open(str(video)) as c:
        times = [float(f.time) for f in c.decode(c.streams.video[0])]
    assert len(times) == 22 and times == pytest.approx([i / 10 for i in range(22)])


def test_round_trip_gives_the_same_episodes_segments_and_labels(tmp_path):
    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    assert main(["data", "export", "--format", "lerobot", str(src), "--out", str(out), "--no-progress"]) == 0
    back = tmp_path / "back"
    import_dataset("lerobot", out, back, size=SIZE, video="png", suite="bartending")
    a, b = Dataset(src), Dataset(back)
    assert b.episode_ids == a.episode_ids and b.info.cameras == a.info.cameras and b.info.fps == a.info.fps
    for eid in a.episode_ids:
        ma, mb = a.meta(eid), b.meta(eid)
        assert mb.num_frames == ma.num_frames
        assert mb.segments == ma.segments
        assert [s.frame_labels() for s in mb.segments] == [s.frame_labels() for s in ma.segments]
        for cam in a.info.cameras:
            fa = np.stack(list(a.iter_frames(eid, cam))).astype(int)
            fb = np.stack(list(b.iter_frames(eid, cam))).astype(int)
            assert np.abs(fa - fb).mean() < 2.0  # H.264 at CRF 12


def test_round_trip_of_a_drawn_dataset_through_the_cli(tmp_path, capsys):
    src = make_synthetic_dataset(tmp_path / "src", episodes=4, image_size=32)
    out, back = tmp_path / "lerobot", tmp_path / "back"
    assert main(["data", "export", "--format", "lerobot", str(src), "--out", str(out), "--no-progress"]) == 0
    assert "exported 4 episode(s), 4 segment(s)" in capsys.readouterr().out
    args = ["data", "import", "--format", "lerobot", str(out), "--out", str(back), "--size", "32"]
    assert main(args) == 0
    a, b = Dataset(src), Dataset(back)
    assert [(e, a.meta(e).segments) for e in a.episode_ids] == [(e, b.meta(e).segments) for e in b.episode_ids]


def test_refuses_a_non_empty_out_and_leaves_nothing_on_failure(tmp_path):
    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(ImportInputError, match="not empty"):
        export_lerobot(src, out, progress=False)
    # a camera video that ends early: the error names it and no partial export is left
    frames = sorted((src / "episodes/task-a/side").glob("*.png"))
    frames[-1].unlink()
    with pytest.raises(ImportInputError, match="ends after 12 of 13 frames") as err:
        export_lerobot(src, tmp_path / "fresh", progress=False)
    assert "task-a/side" in err.value.file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lerobot", "src"]


def test_importer_reads_lerobot_subtask_annotations(tmp_path):
    """A LeRobot dataset annotated with subtasks (no conditionnet columns): one segment per subtask run."""
    import pyarrow as pa

    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    export_lerobot(src, out, progress=False)
    eps_file = out / "meta/episodes/chunk-000/file-000.parquet"
    eps = pq.read_table(eps_file)
    pq.write_table(eps.drop_columns(["conditionnet/segments", "conditionnet/episode_id"]), eps_file)
    data_file = out / "data/chunk-000/file-000.parquet"
    data = pq.read_table(data_file)
    keep = ["timestamp", "frame_index", "episode_index", "index", "task_index", "subtask_index"]
    pq.write_table(pa.table({k: data[k] for k in keep}), data_file)
    back = tmp_path / "back"
    import_dataset("lerobot", out, back, size=SIZE, video="png")
    segs = Dataset(back).meta("episode_000001").segments
    # subtask runs: frames 0-4 pick up bottle, 5-11 pour, 12 the reserved subtask; each split in thirds
    assert [(s.action, s.pre[0], s.post[1]) for s in segs] == [
        ("pick up bottle", 0, 5),
        ("pour juice into cup", 5, 12),
    ]


def test_a_full_video_file_rolls_over_to_the_next(tmp_path):
    src = make_source(tmp_path / "src")
    out = tmp_path / "lerobot"
    report = export_lerobot(src, out, video_file_mb=1e-6, progress=False)  # every episode fills a file
    assert report.video_files == 4  # 2 episodes x 2 cameras
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    key = "videos/observation.images.front"
    assert [(e[f"{key}/file_index"], e[f"{key}/from_timestamp"]) for e in eps] == [(0, 0.0), (1, 0.0)]
    assert (out / "videos/observation.images.front/chunk-000/file-001.mp4").is_file()
    back = tmp_path / "back"
    import_dataset("lerobot", out, back, size=SIZE, video="png")
    assert Dataset(back).meta("task-a").num_frames == 13
    frames = list(Dataset(back).iter_frames("task-a", "front"))
    assert abs(float(frames[0][..., 0].mean()) - 40) < 3  # task-a's own first frame, not act-b's
