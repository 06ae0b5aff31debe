import json
import subprocess
import sys

import numpy as np
import pytest

from conditionnet.datasets import (
    CONDITION_CLASSES,
    Dataset,
    DatasetFormatError,
    DatasetWriter,
    Segment,
    make_split,
)
from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.datasets.validate import validate_dataset


def _frame(i, size=32):
    img = np.zeros((size, size, 3), np.uint8)
    img[:, : (i % size) + 1] = (200, 30, 30)
    img[size // 2 :, :, 2] = (7 * i) % 256
    return img


def _write(root, n_frames=12, video="mp4", cameras=("front", "side")):
    w = DatasetWriter(root, suite="t", cameras=cameras, image_size=(32, 32), video=video)
    with w.episode("ep0", extra={"k": 1}) as ep:
        for i in range(n_frames):
            ep.add_frame({c: _frame(i) for c in cameras})
        ep.add_segment(Segment("pick up bottle", (0, 4), (4, 8), (8, 12), failure="none"))
    return w


@pytest.mark.parametrize("video", ["mp4", "png"])
def test_round_trip_frames_and_metadata(tmp_path, video):
    _write(tmp_path / "d", video=video)
    ds = Dataset(tmp_path / "d")
    assert ds.episode_ids == ["ep0"]
    meta = ds.meta("ep0")
    assert meta.num_frames == 12 and set(meta.cameras) == {"front", "side"}
    assert meta.segments[0] == Segment("pick up bottle", (0, 4), (4, 8), (8, 12))
    assert meta.extra == {"k": 1}
    frames = list(ds.iter_frames("ep0", "front"))
    assert len(frames) == 12
    tol = 0 if video == "png" else 12
    for i, f in enumerate(frames):
        assert f.shape == (32, 32, 3) and f.dtype == np.uint8
        assert np.abs(f.astype(int) - _frame(i)).mean() <= tol
    picked = ds.read_frames("ep0", "side", [9, 2, 9])
    assert np.array_equal(picked[0], picked[2])
    assert np.abs(picked[1].astype(int) - _frame(2)).mean() <= tol


def test_frame_labels_follow_the_rules():
    seg = Segment("pour juice into cup", (0, 3), (3, 5), (5, 8), success=False, precondition_met=True, failure="spill")
    labels = seg.frame_labels()
    assert [CONDITION_CLASSES[labels[f]] for f in range(3)] == ["precondition"] * 3
    assert 3 not in labels and 4 not in labels  # core frames have no label
    assert [CONDITION_CLASSES[labels[f]] for f in range(5, 8)] == ["unsatisfied"] * 3
    missing = Segment(
        "pick up bottle", (0, 2), (2, 3), (3, 5), success=False, precondition_met=False, failure="missing_object"
    )
    assert set(missing.frame_labels().values()) == {2}
    assert missing.anomalous and not Segment("a", (0, 1), (1, 2), (2, 3)).anomalous


def test_failed_episode_write_leaves_nothing(tmp_path):
    w = _write(tmp_path / "d")
    with pytest.raises(RuntimeError):
        with w.episode("ep1") as ep:
            ep.add_frame({"front": _frame(0), "side": _frame(0)})
            raise RuntimeError("simulated crash")
    assert Dataset(tmp_path / "d").episode_ids == ["ep0"]
    assert [p.name for p in (tmp_path / "d" / "episodes").iterdir()] == ["ep0"]
    assert w.has_episode("ep0") and not w.has_episode("ep1")
    with pytest.raises(FileExistsError):
        with w.episode("ep0"):
            pass


def test_writer_rejects_wrong_frames_and_mismatched_reopen(tmp_path):
    w = _write(tmp_path / "d")
    with pytest.raises(ValueError, match="expected \\(32, 32, 3\\)"):
        with w.episode("bad") as ep:
            ep.add_frame({"front": np.zeros((16, 16, 3), np.uint8), "side": _frame(0)})
    with pytest.raises(ValueError, match="cameras"):
        with w.episode("bad2") as ep:
            ep.add_frame({"front": _frame(0)})
    with pytest.raises(DatasetFormatError, match="image_size"):
        DatasetWriter(tmp_path / "d", suite="t", image_size=(64, 64))
    # Same settings reopen for resuming.
    again = DatasetWriter(tmp_path / "d", suite="t", cameras=("front", "side"), image_size=(32, 32))
    assert again.has_episode("ep0")


def test_split_is_seeded_stratified_and_disjoint(tmp_path):
    root = make_synthetic_dataset(tmp_path / "s", episodes=40, failure_rate=0.3, seed=3)
    ds = Dataset(root)
    a, b = make_split(ds, seed=1), make_split(ds, seed=1)
    assert a == b and make_split(ds, seed=2) != a
    assert not set(a["train"]) & set(a["val"])
    assert sorted(a["train"] + a["val"]) == ds.episode_ids
    assert 0.2 <= len(a["val"]) / len(ds) <= 0.4
    val_actions = {ds.meta(e).segments[0].action for e in a["val"]}
    assert val_actions == {s.action for _, _, s in ds.segments()}
    fails_val = sum(ds.meta(e).segments[0].anomalous for e in a["val"])
    assert fails_val >= 1


def _break(root):
    """Apply each defect the validator must catch to its own episode."""
    eps = root / "episodes"

    def edit(eid, fn):
        path = eps / eid / "episode.json"
        data = json.loads(path.read_text())
        fn(data)
        path.write_text(json.dumps(data))

    edit("ep0000", lambda d: d["segments"][0].update(core=[3, 8]))  # overlaps pre [0,6)
    edit("ep0001", lambda d: d["segments"][0].update(pre=[4, 4]))  # empty
    edit("ep0002", lambda d: d.update(num_frames=d["num_frames"] + 5))  # missing frames
    (eps / "ep0003" / "front.mp4").write_bytes(b"not a video at all")  # unreadable
    edit("ep0004", lambda d: d["cameras"].update(wrist=dict(d["cameras"]["front"])))  # unknown camera
    edit("ep0005", lambda d: d["cameras"]["side"].update(width=64, height=64))  # wrong size
    edit("ep0006", lambda d: d["segments"][0].update(post=[10, 99]))  # beyond the end


def test_validator_reports_each_defect(tmp_path):
    root = make_synthetic_dataset(tmp_path / "b", episodes=8)
    assert [p for p in validate_dataset(root) if p.severity == "error"] == []
    _break(root)
    problems = [p for p in validate_dataset(root) if p.severity == "error"]
    by_ep = {}
    for p in problems:
        by_ep.setdefault(p.episode, []).append(p)
    assert "overlaps" in " ".join(p.message for p in by_ep["ep0000"])
    assert any(p.field.endswith(".pre") and "empty" in p.message for p in by_ep["ep0001"])
    assert any("missing frames" in p.message for p in by_ep["ep0002"])
    assert any("unreadable" in p.message for p in by_ep["ep0003"])
    assert any("unknown camera 'wrist'" in p.message for p in by_ep["ep0004"])
    assert any("image size 64x64" in p.message for p in by_ep["ep0005"])
    assert any("outside" in p.message and p.field.endswith(".post") for p in by_ep["ep0006"])
    assert "ep0007" not in by_ep
    assert all(p.fix for p in problems)


def test_module_cli_prints_user_errors_without_a_traceback(tmp_path):
    # `python -m conditionnet.cli` (how torchrun and accelerate launch it) must catch the scripts' CLIError too
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "conditionnet.cli",
            "data",
            "holdout-phrasings",
            "--suite",
            "nosuch",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and run.stderr.startswith("error: ") and "Traceback" not in run.stderr


def test_validate_cli_prints_defects_and_exits_nonzero(tmp_path):
    root = make_synthetic_dataset(tmp_path / "b", episodes=8)
    _break(root)
    run = subprocess.run(
        [sys.executable, "-m", "conditionnet.cli", "data", "validate", str(root)], capture_output=True, text=True
    )
    assert run.returncode == 1
    for eid in ("ep0000", "ep0001", "ep0002", "ep0003", "ep0004", "ep0005", "ep0006"):
        assert f"episode {eid}:" in run.stdout
    assert "7 error" in run.stdout or "error(s)" in run.stdout


def test_reader_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        Dataset(tmp_path / "nope")
    (tmp_path / "x").mkdir()
    with pytest.raises(DatasetFormatError, match="dataset.json"):
        Dataset(tmp_path / "x")
    (tmp_path / "x" / "dataset.json").write_text(json.dumps({"format": "conditionnet-dataset", "version": 99}))
    with pytest.raises(DatasetFormatError, match="version"):
        Dataset(tmp_path / "x")


def test_info_cli_counts(tmp_path, capsys):
    from conditionnet.cli import main

    root = make_synthetic_dataset(tmp_path / "s", episodes=6, failure_rate=0.0)
    assert main(["data", "info", str(root)]) == 0
    out = capsys.readouterr().out
    assert "episodes: 6" in out and "| lift block | 2 | 0 |" in out and "success: 6" in out


def test_measured_conditions_round_trip_and_bad_ones_name_the_field(tmp_path):
    w = DatasetWriter(tmp_path / "d", suite="t", cameras=("front",), image_size=(32, 32), video="png")
    with w.episode("ep0") as ep:
        for i in range(4):
            ep.add_frame({"front": _frame(i)})
        ep.add_segment(Segment("pick up bottle", (0, 1), (1, 3), (3, 4)))
        ep.conditions = {"pick up bottle": [0, -1, -1, 1], "pour juice into cup": [2, 2, 2, 0]}
    meta = Dataset(tmp_path / "d").meta("ep0")
    assert meta.conditions == {"pick up bottle": (0, -1, -1, 1), "pour juice into cup": (2, 2, 2, 0)}
    assert [p for p in validate_dataset(tmp_path / "d") if p.severity == "error"] == []
    path = tmp_path / "d" / "episodes" / "ep0" / "episode.json"
    data = json.loads(path.read_text())
    data["conditions"]["pour juice into cup"] = [2, 2, 7, 0]
    path.write_text(json.dumps(data))
    with pytest.raises(DatasetFormatError, match=r"conditions\.pour juice into cup.*7"):
        Dataset(tmp_path / "d").meta("ep0")
    with pytest.raises(ValueError, match="one class per frame"):
        with w.episode("ep1") as ep:
            ep.add_frame({"front": _frame(0)})
            ep.conditions = {"pick up bottle": [0, 0]}
    assert not (tmp_path / "d" / "episodes" / "ep1").exists()  # nothing half-written is left


def test_episodes_without_conditions_keep_their_bytes(tmp_path):
    _write(tmp_path / "d")
    data = json.loads((tmp_path / "d" / "episodes" / "ep0" / "episode.json").read_text())
    assert "conditions" not in data  # older datasets and their feature-cache fingerprints stay valid
    assert Dataset(tmp_path / "d").meta("ep0").conditions == {}
