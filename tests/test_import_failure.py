"""FINO-Net FAILURE layout: import, validate, segments CSV and every listed defect."""

import json

import pytest

from conditionnet.datasets import Dataset
from conditionnet.datasets.validate import validate_dataset
from conditionnet.importers import ImportInputError, import_dataset
from fixtures_import import level, make_failure


def _errors(out):
    return [p for p in validate_dataset(out) if p.severity == "error"]


def _no_partial_episode(out):
    folder = out / "episodes"
    return not folder.exists() or not any(p.name.startswith(".tmp-") for p in folder.iterdir())


def test_import_without_segments_uses_thirds_and_labels(tmp_path):
    src = make_failure(tmp_path / "src")
    report = import_dataset("failure", src, tmp_path / "out", video="png")
    assert _errors(tmp_path / "out") == []
    assert any("first third" in w for w in report.warnings)
    ds = Dataset(tmp_path / "out")
    assert ds.episode_ids == ["place_3", "place_7", "pour_2"]
    assert ds.info.image_size == (224, 224) and ds.info.fps == 30
    seg = ds.meta("place_7").segments[0]
    assert seg.action == "place object on surface" and not seg.success and seg.failure == "failure"
    assert (seg.pre, seg.core, seg.post) == ((0, 3), (3, 6), (6, 9))
    assert ds.meta("place_3").segments[0].success
    frames = list(ds.iter_frames("pour_2", "rgb"))
    assert [int(round(f[..., 1].mean())) for f in frames] == [level(2, i) for i in range(6)]
    # the red stripe (left 4 of 32 columns) is exactly what the centre crop cuts; bilinear blends only the edge
    assert frames[0][:, 10:, 0].max() == level(2, 0)
    assert (tmp_path / "out" / "import_report.json").exists() and (tmp_path / "out" / "split.json").exists()


def test_segments_csv_fills_templates_and_boundaries(tmp_path):
    src = make_failure(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text(
        "episode,object1,object2,pre_start,pre_end,core_start,core_end,post_start,post_end\n"
        "place/3,red cube,blue plate,0,2,2,7,7,9\n"
        "place_7,cup,table,,,,,,\n"
        "pour_2,bowl,,0,2,2,4,4,6\n"
    )
    import_dataset("failure", src, tmp_path / "out", segments=csv, fps=15)
    ds = Dataset(tmp_path / "out")
    assert ds.info.fps == 15  # 30 fps source subsampled by timestamps
    s = ds.meta("place_3").segments[0]
    assert s.action == "place red cube on blue plate" and s.success
    assert ds.meta("place_3").num_frames == 5 and (s.pre, s.core, s.post) == ((0, 1), (1, 4), (4, 5))
    assert ds.meta("pour_2").segments[0].action == "pour balls into bowl"
    assert ds.meta("place_7").segments[0].action == "place cup on table"
    assert _errors(tmp_path / "out") == []


def test_missing_folder(tmp_path):
    (tmp_path / "src").mkdir()
    with pytest.raises(ImportInputError, match="imgs_awb: folder not found -> fix"):
        import_dataset("failure", tmp_path / "src", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_label_outside_its_range(tmp_path):
    src = make_failure(tmp_path / "src")
    (src / "annotation" / "place.csv").write_text("name,label\n3,0\n7,2\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("failure", src, tmp_path / "out")
    assert err.value.line == 3 and err.value.file.endswith("place.csv") and "outside its range" in str(err.value)
    assert not (tmp_path / "out").exists()


def test_unknown_episode_in_csv(tmp_path):
    src = make_failure(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text("episode,object1,object2\nplace_3,a,b\npush_9,a,\n")
    with pytest.raises(ImportInputError) as err:
        import_dataset("failure", src, tmp_path / "out", segments=csv)
    assert err.value.line == 3 and "push_9" in str(err.value) and "place_3" in err.value.fix


def test_segment_beyond_last_frame(tmp_path):
    src = make_failure(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text(
        "episode,object1,pre_start,pre_end,core_start,core_end,post_start,post_end\npour_2,bowl,0,2,2,4,4,12\n"
    )
    with pytest.raises(ImportInputError) as err:
        import_dataset("failure", src, tmp_path / "out", segments=csv)
    assert err.value.line == 2 and "beyond the last frame" in str(err.value)
    assert not (tmp_path / "out" / "episodes").exists()  # checked before anything was written


def test_contradicting_success_and_template_objects(tmp_path):
    src = make_failure(tmp_path / "src")
    csv = tmp_path / "seg.csv"
    csv.write_text("episode,object1,object2,success\nplace_7,cup,table,1\n")
    with pytest.raises(ImportInputError, match="contradicts"):
        import_dataset("failure", src, tmp_path / "out", segments=csv)
    csv.write_text("episode,object1\nplace_7,cup\n")
    with pytest.raises(ImportInputError, match="needs object1 and object2"):
        import_dataset("failure", src, tmp_path / "out2", segments=csv)


def test_unreadable_image_leaves_no_half_written_episode(tmp_path):
    src = make_failure(tmp_path / "src")
    (src / "imgs_awb" / "place" / "7" / "0004.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    with pytest.raises(ImportInputError) as err:
        import_dataset("failure", src, out)
    assert err.value.file.endswith("0004.png") and "unreadable image" in str(err.value)
    assert Dataset(out).episode_ids == ["place_3"]  # the complete one before it stays
    assert _no_partial_episode(out) and not (out / "episodes" / "place_7").exists()
    stopped = json.loads((out / "import_report.json").read_text())
    assert "0004.png" in stopped["stopped"] and [e["episode"] for e in stopped["imported"]] == ["place_3"]
    # --keep-going skips the bad one, reports it, and resumes the rest
    report = import_dataset("failure", src, out, keep_going=True)
    assert Dataset(out).episode_ids == ["place_3", "pour_2"]
    assert any(s["item"] == "place_7" and "0004.png" in s["reason"] for s in report.skipped)
    assert any(s["item"] == "place_3" and "already" in s["reason"] for s in report.skipped)
    assert _errors(out) == []


def test_timestamp_file_count_must_match(tmp_path):
    src = make_failure(tmp_path / "src")
    (src / "imgs_awb" / "pour" / "2" / "0005.txt").unlink()
    with pytest.raises(ImportInputError, match="6 frames but 5 timestamp files"):
        import_dataset("failure", src, tmp_path / "out")


def test_bag_without_annotation_is_skipped_and_reported(tmp_path):
    src = make_failure(tmp_path / "src")
    (src / "annotation" / "place.csv").write_text("name,label\n3_0001,0\n")  # FINO-Net style "bag_suffix"
    report = import_dataset("failure", src, tmp_path / "out")
    assert Dataset(tmp_path / "out").episode_ids == ["place_3", "pour_2"]
    assert any("imgs_awb/place/7" in s["item"] for s in report.skipped)


def test_fino_net_start_column_is_kept(tmp_path):
    src = make_failure(tmp_path / "src")
    (src / "annotation" / "place.csv").write_text("name,label,start\n3,0,0\n7,1,1600000000.2\n")
    import_dataset("failure", src, tmp_path / "out")
    assert Dataset(tmp_path / "out").meta("place_7").extra["failure_start_time"] == 1600000000.2
