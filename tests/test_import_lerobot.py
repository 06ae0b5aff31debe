"""LeRobotDataset v2.1 and v3.0 on disk (parquet + MP4, written the way LeRobot writes them)."""

import json

import numpy as np
import pytest

from conditionnet.datasets import Dataset
from conditionnet.datasets.validate import validate_dataset
from conditionnet.importers import ImportInputError, import_dataset
from fixtures_import import level, make_lerobot_v21, make_lerobot_v30

MAKERS = {"v2.1": make_lerobot_v21, "v3.0": make_lerobot_v30}


@pytest.mark.parametrize("version", list(MAKERS))
def test_episodes_cameras_and_tasks(tmp_path, version):
    src = MAKERS[version](tmp_path / "src", keys=("observation.images.top", "observation.images.wrist"))
    import_dataset("lerobot", src, tmp_path / "out", video="png")
    assert [p for p in validate_dataset(tmp_path / "out") if p.severity == "error"] == []
    ds = Dataset(tmp_path / "out")
    assert ds.episode_ids == ["episode_000000", "episode_000001"]
    assert ds.info.cameras == ("top", "wrist") and ds.info.fps == 10
    m0, m1 = ds.meta("episode_000000"), ds.meta("episode_000001")
    assert (m0.num_frames, m1.num_frames) == (9, 12)
    assert [(s.action, s.success) for s in m0.segments] == [("pick up the cube", True)]  # next.success at the end
    assert [(s.action, s.pre[0], s.post[1], s.success) for s in m1.segments] == [
        ("pick up the cube", 0, 6, False),
        ("place the cube in the box", 6, 12, False),
    ]  # task_index runs
    # v3.0 concatenates episodes in one MP4: episode 1 must start at its own first frame
    frames = list(ds.iter_frames("episode_000001", "wrist"))
    got = [f[:, 10:, 1].mean() for f in frames]
    assert np.allclose(got, [level(1, i) for i in range(12)], atol=3)


@pytest.mark.parametrize("version", list(MAKERS))
def test_segments_csv_and_fps(tmp_path, version):
    src = MAKERS[version](tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text(
        "episode,action,pre_start,pre_end,core_start,core_end,post_start,post_end,success,failure\n"
        "0,,0,2,2,6,6,8,0,drop\n"
        "episode_000001,open the box,0,4,4,8,8,12,1,\n"
    )
    import_dataset("lerobot", src, tmp_path / "out", segments=csv, fps=5)
    ds = Dataset(tmp_path / "out")
    s0 = ds.meta("episode_000000").segments[0]
    assert s0.action == "pick up the cube" and s0.failure == "drop" and not s0.success  # task text as default
    assert ds.meta("episode_000000").num_frames == 5 and (s0.pre, s0.core, s0.post) == ((0, 1), (1, 3), (3, 4))
    assert ds.meta("episode_000001").segments[0].action == "open the box"


def test_defects(tmp_path):
    src = make_lerobot_v21(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text("episode,action\n7,push the cube\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("lerobot", src, tmp_path / "out", segments=csv)
    assert err.value.line == 2 and "episode '7'" in str(err.value)
    csv.write_text("episode,action,pre_start,pre_end,core_start,core_end,post_start,post_end\n1,push,0,2,2,4,4,13\n")
    with pytest.raises(ImportInputError, match="beyond the last frame"):
        import_dataset("lerobot", src, tmp_path / "out", segments=csv)
    video = src / "videos/chunk-000/observation.images.top/episode_000001.mp4"
    video.write_bytes(b"garbage")
    with pytest.raises(ImportInputError) as err:
        import_dataset("lerobot", src, tmp_path / "out")
    assert err.value.file == str(video) and "unreadable video" in str(err.value)
    assert Dataset(tmp_path / "out").episode_ids == ["episode_000000"]
    assert not any(p.name.startswith(".tmp-") for p in (tmp_path / "out" / "episodes").iterdir())
    video.unlink()
    with pytest.raises(ImportInputError, match="not found"):
        import_dataset("lerobot", src, tmp_path / "out2")


def test_unsupported_version(tmp_path):
    src = make_lerobot_v30(tmp_path / "src")
    info = json.loads((src / "meta/info.json").read_text())
    info["codebase_version"] = "v1.6"
    (src / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(ImportInputError, match="v1.6"):
        import_dataset("lerobot", src, tmp_path / "out")


def test_truncated_video_leaves_no_episode(tmp_path):
    src = make_lerobot_v21(tmp_path / "src")
    lines = (src / "meta/episodes.jsonl").read_text().splitlines()
    ep = json.loads(lines[1])
    ep["length"] = 20  # the MP4 has 12 frames
    lines[1] = json.dumps(ep)
    (src / "meta/episodes.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ImportInputError, match="ends after 12 frames"):
        import_dataset("lerobot", src, tmp_path / "out")
    assert Dataset(tmp_path / "out").episode_ids == ["episode_000000"]


def test_task_index_outside_the_tasks(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    src = make_lerobot_v30(tmp_path / "src")
    data = src / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    idx = table["task_index"].to_pylist()
    idx[3] = 7
    pq.write_table(
        table.set_column(table.column_names.index("task_index"), "task_index", pa.array(idx, pa.int64())), data
    )
    with pytest.raises(ImportInputError) as err:
        import_dataset("lerobot", src, tmp_path / "out")
    assert err.value.file == str(data) and "task_index 7 (frame 3) is outside" in str(err.value)


def test_image_features_stored_in_parquet(tmp_path):
    src = make_lerobot_v21(tmp_path / "src", keys=(), image_keys=("observation.images.cam",))
    import_dataset("lerobot", src, tmp_path / "out", video="png")
    ds = Dataset(tmp_path / "out")
    assert ds.info.cameras == ("cam",)
    frames = list(ds.iter_frames("episode_000001", "cam"))
    assert [int(round(f[:, 10:, 1].mean())) for f in frames] == [level(1, i) for i in range(12)]  # PNG: exact
    assert [p for p in validate_dataset(tmp_path / "out") if p.severity == "error"] == []
