"""REASSEMBLE HDF5: videos stored as encoded bytes, nested low-level segments, camera alignment."""

import h5py
import numpy as np
import pytest

from conditionnet.datasets import Dataset
from conditionnet.datasets.validate import validate_dataset
from conditionnet.importers import ImportInputError, import_dataset
from fixtures_import import level, make_reassemble


def test_low_level_skills_become_action_segments(tmp_path):
    h5 = make_reassemble(tmp_path / "src" / "2025-01-09-13-59-54.h5")
    report = import_dataset("reassemble", h5.parent, tmp_path / "out", video="png")
    assert [p for p in validate_dataset(tmp_path / "out") if p.severity == "error"] == []
    ds = Dataset(tmp_path / "out")
    assert ds.episode_ids == ["2025-01-09-13-59-54"] and ds.info.cameras == ("hama1", "hand")
    assert ds.info.fps == 10
    segs = ds.meta("2025-01-09-13-59-54").segments
    assert [(s.action, s.success) for s in segs] == [
        ("approach round peg 1", True),
        ("grasp round peg 1", True),
        ("insert round peg 1", False),
    ]
    assert segs[0].pre[0] == 3 and segs[2].post[1] == 24  # start <= t <= end on the reference camera
    assert any("No action" in s["reason"] for s in report.skipped)
    # the 20 fps wrist camera is aligned by time: output frame i shows wrist frame 2i (level of i)
    hand = ds.read_frames("2025-01-09-13-59-54", "hand", [0, 5, 23])
    got = [f[:, 10:, 1].mean() for f in hand]
    assert np.allclose(got, [level(1, 0), level(1, 5), level(1, 23)], atol=3)  # H.264 source: +-1 grey level


def test_high_level_and_csv_phases(tmp_path):
    h5 = make_reassemble(tmp_path / "src" / "rec.h5")
    csv = tmp_path / "seg.csv"
    csv.write_text("episode,label,pre_start,pre_end,core_start,core_end,post_start,post_end\nrec,1,2,5,5,14,14,16\n")
    import_dataset("reassemble", h5, tmp_path / "out", segments=csv, level="high", cameras=["hama1"])
    segs = Dataset(tmp_path / "out").meta("rec").segments
    assert [s.action for s in segs] == ["pick round peg 1", "insert round peg 1"]
    assert (segs[0].pre, segs[0].core, segs[0].post) == ((2, 5), (5, 14), (14, 16))
    csv.write_text("episode,label,success\nrec,7/1,1\n")
    with pytest.raises(ImportInputError, match="names no segment"):
        import_dataset("reassemble", h5, tmp_path / "out2", segments=csv)


def test_unreadable_video_bytes(tmp_path):
    h5 = make_reassemble(tmp_path / "src" / "rec.h5")
    with h5py.File(h5, "a") as f:
        del f["hama1"]
        f["hama1"] = np.void(b"\x00" * 300)
    with pytest.raises(ImportInputError) as err:
        import_dataset("reassemble", h5, tmp_path / "out")
    assert "rec.h5:/hama1" in err.value.file and "video" in str(err.value)
    assert not (tmp_path / "out").exists()


def test_segment_beyond_the_video(tmp_path):
    h5 = make_reassemble(tmp_path / "src" / "rec.h5")
    with h5py.File(h5, "a") as f:
        f["segments_info/2/start"][()] = f["segments_info/2/end"][()] + 100.0
    with pytest.raises(ImportInputError, match="beyond the last frame"):
        import_dataset("reassemble", h5, tmp_path / "out")
