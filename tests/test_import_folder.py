"""A team's own folder of videos / frame folders + segments CSV, and the `conditionnet data import` CLI."""

import json

import numpy as np
import pytest

from conditionnet.cli import main
from conditionnet.datasets import Dataset
from conditionnet.importers import ImportInputError, import_dataset
from fixtures_import import encode_mp4, frame, level, make_folder


def test_folder_import_through_the_cli(tmp_path, capsys):
    src = make_folder(tmp_path / "src")
    out = tmp_path / "out"
    assert main(["data", "import", "--format", "folder", str(src), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "imported 2 episode(s), 3 segment(s)" in printed
    assert main(["data", "validate", str(out)]) == 0
    ds = Dataset(out)
    assert ds.info.cameras == ("front", "side") and ds.info.fps == 10  # fps from the MP4
    a = ds.meta("ep_a")
    assert [(s.action, s.success, s.failure) for s in a.segments] == [
        ("pick up bottle", True, "none"),
        ("pour juice into cup", False, "spill"),
    ]
    front = list(ds.iter_frames("ep_b", "front"))
    side = list(ds.iter_frames("ep_b", "side"))
    assert len(front) == len(side) == 10
    assert np.allclose([f[:, 10:, 1].mean() for f in side], [level(1, i) for i in range(10)], atol=3)
    report = json.loads((out / "import_report.json").read_text())
    assert report["format"] == "folder" and len(report["imported"]) == 2 and "centre crop" in report["resize_rule"]


def test_cli_error_names_file_line_and_fix(tmp_path, capsys):
    src = make_folder(tmp_path / "src")
    csv = src / "segments.csv"
    csv.write_text(csv.read_text() + "ep_c,wipe table,0,1,1,2,2,3,1,1,none\n")
    assert main(["data", "import", "--format", "folder", str(src), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{csv}:5: episode 'ep_c' is not in" in err and "fix:" in err
    assert not (tmp_path / "out").exists()


def test_single_camera_videos_and_unreadable_video(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    encode_mp4([frame(0, i) for i in range(6)], 5, src / "run1.mp4")
    (src / "run2.mp4").write_bytes(b"\x00\x01 not a video")
    (src / "segments.csv").write_text("episode,action,success\nrun1,push block,1\nrun2,push block,0\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("folder", src, tmp_path / "out")
    assert err.value.file == str(src / "run2.mp4") and "re-encode" in err.value.fix
    (src / "run2.mp4").unlink()
    (src / "segments.csv").write_text("episode,action,success\nrun1,push block,1\n")
    import_dataset("folder", src, tmp_path / "out")
    m = Dataset(tmp_path / "out").meta("run1")
    assert list(m.cameras) == ["main"] and (m.segments[0].pre, m.segments[0].post) == ((0, 2), (4, 6))


def test_missing_segments_csv_and_skipped_episode(tmp_path):
    src = make_folder(tmp_path / "src")
    (src / "segments.csv").unlink()
    with pytest.raises(ImportInputError, match="segments CSV not found"):
        import_dataset("folder", src, tmp_path / "out")
    csv = tmp_path / "mine.csv"
    csv.write_text("episode,action\nep_a,pick up bottle\n")
    report = import_dataset("folder", src, tmp_path / "out", segments=csv)
    assert Dataset(tmp_path / "out").episode_ids == ["ep_a"]
    assert {"item": "ep_b", "reason": f"no row in {csv}"} in report.skipped
    assert any("empty 'success'" in w for w in report.warnings)


def test_invalid_episode_name_names_the_recording(tmp_path):
    src = tmp_path / "src"
    (src / "my run").mkdir(parents=True)
    encode_mp4([frame(0, i) for i in range(6)], 5, src / "my run" / "front.mp4")
    (src / "segments.csv").write_text("episode,action\nmy run,push block\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("folder", src, tmp_path / "out")
    assert err.value.file == str(src / "my run") and "rename" in err.value.fix
