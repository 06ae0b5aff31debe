"""INVERSE_TAS_lib layout ((Im)PerfectPour): label runs, segments CSV refinement, defects."""

import pytest

from conditionnet.datasets import Dataset
from conditionnet.datasets.validate import validate_dataset
from conditionnet.importers import ImportInputError, import_dataset
from fixtures_import import level, make_tas


def test_label_runs_become_segments_for_every_camera(tmp_path):
    src = make_tas(tmp_path / "src")
    report = import_dataset("tas", src, tmp_path / "out", fps=15, video="png")
    assert [p for p in validate_dataset(tmp_path / "out") if p.severity == "error"] == []
    ds = Dataset(tmp_path / "out")
    assert ds.info.cameras == ("front", "wrist_cam")  # "<recording>_<camera>" split at the recording name
    m = ds.meta("pour_01")
    assert [(s.action, s.pre, s.core, s.post) for s in m.segments] == [
        ("pick up bottle", (2, 4), (4, 6), (6, 8)),
        ("pour juice into cup", (8, 10), (10, 12), (12, 14)),
    ]
    assert any("imported as successful" in w for w in report.warnings)
    frames = ds.read_frames("pour_02", "wrist_cam", [0, 8])
    assert [int(round(f[:, 10:, 1].mean())) for f in frames] == [level(1, 0), level(1, 8)]


def test_segments_csv_refines_runs(tmp_path):
    src = make_tas(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text(
        "episode,label,pre_start,pre_end,core_start,core_end,post_start,post_end,success,failure\n"
        "pour_01,pour_juice_into_cup,7,9,9,13,13,16,0,spill\n"
        "pour_02,pick_up_bottle,,,,,,,1,\n"
    )
    import_dataset("tas", src, tmp_path / "out", segments=csv)
    m = Dataset(tmp_path / "out").meta("pour_01")
    pour = m.segments[1]
    assert (pour.pre, pour.core, pour.post, pour.success, pour.failure) == ((7, 9), (9, 13), (13, 16), False, "spill")
    assert m.segments[0].success  # no row: default


def test_label_outside_mapping(tmp_path):
    src = make_tas(tmp_path / "src")
    ann = src / "annotations" / "pour_02.txt"
    ann.write_text(ann.read_text().replace("no_action", "wipe_table", 1))
    with pytest.raises(ImportInputError) as err:
        import_dataset("tas", src, tmp_path / "out")
    assert err.value.file == str(ann) and err.value.line == 7 and "outside mapping.txt" in str(err.value)


def test_csv_row_for_a_run_that_does_not_exist(tmp_path):
    src = make_tas(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text("episode,label,success\npour_02,pick_up_bottle,1\npour_02,pick_up_bottle,0\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("tas", src, tmp_path / "out", segments=csv)
    assert err.value.line == 3 and "1 run(s)" in str(err.value)
    csv.write_text("episode,label,success\npour_09,pick_up_bottle,1\n")
    with pytest.raises(ImportInputError, match="episode 'pour_09' is not in"):
        import_dataset("tas", src, tmp_path / "out", segments=csv)


def test_fewer_frames_than_labels(tmp_path):
    src = make_tas(tmp_path / "src")
    (src / "frames" / "pour_02_front" / "00008.png").unlink()
    with pytest.raises(ImportInputError, match="has 8 frames but .* labels 9"):
        import_dataset("tas", src, tmp_path / "out")


def test_missing_mapping(tmp_path):
    src = make_tas(tmp_path / "src")
    (src / "mapping.txt").unlink()
    with pytest.raises(ImportInputError, match="mapping.txt: not found"):
        import_dataset("tas", src, tmp_path / "out")


def test_videos_stand_in_for_missing_frame_folders(tmp_path):
    import shutil

    from fixtures_import import encode_mp4, frame

    src = make_tas(tmp_path / "src")
    shutil.rmtree(src / "frames")
    (src / "videos").mkdir()
    encode_mp4([frame(0, i) for i in range(16)], 15, src / "videos" / "pour_01_front.mp4")
    encode_mp4([frame(1, i) for i in range(9)], 15, src / "videos" / "pour_02_front.mp4")
    import_dataset("tas", src, tmp_path / "out", fps=15)
    ds = Dataset(tmp_path / "out")
    assert ds.info.cameras == ("front",) and ds.meta("pour_01").num_frames == 16
    assert [p for p in validate_dataset(tmp_path / "out") if p.severity == "error"] == []
