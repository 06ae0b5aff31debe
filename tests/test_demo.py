"""`conditionnet demo`: its report, and what it says when OUT holds data from another simulator version."""

import json

import pytest

from conditionnet.cli import main


def test_demo_on_data_planned_by_another_version_says_how_to_start_afresh(tmp_path, capsys, caplog):
    out = tmp_path / "demo_out"
    assert (
        main(
            [
                "sim",
                "generate",
                "--episodes",
                "2",
                "--seed",
                "1",  # the demo's validation seed
                "--workers",
                "1",
                "--out",
                str(out / "data"),
                "--no-preview",
                "--no-progress",
            ]
        )
        == 0
    )
    ep = out / "data" / "episodes" / "bartending-act-s1-00001" / "episode.json"
    meta = json.loads(ep.read_text())
    meta["extra"]["spec"]["params"]["approach_ticks"] += 1  # as if an older simulator had planned it
    ep.write_text(json.dumps(meta))
    before = ep.read_text()

    rc = main(["demo", "--out", str(out), "--episodes", "2", "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    logged = caplog.text + err
    assert str(ep) in logged and "extra.spec differs" in logged  # the generator names the file
    assert f"delete {out}" in err and "--out NEW_DIR" in err  # the demo says what to do
    assert ep.read_text() == before  # nothing on disk was touched
    assert not (out / "shipped").exists() and not (out / "report.md").exists()


def test_demo_refuses_training_overrides_without_train(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "optim.epochs=1"]) == 2
    assert "need --train" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


@pytest.mark.slow  # ≈ 4 min idle: 4 fresh episodes, a one-epoch model trained beside the shipped one
def test_tiny_demo_scores_the_shipped_and_a_trained_model_side_by_side(tmp_path):
    out = tmp_path / "demo_out"
    argv = ["demo", "--out", str(out), "--episodes", "4", "--workers", "1", "--scenarios", "nominal", "--scenes", "100"]
    assert main([*argv, "--train", "--train-episodes", "6", "optim.epochs=1", "progress=false"]) == 0
    report = (out / "report.md").read_text()
    for stage in ("simulate", "shipped: features", "shipped: evaluate", "shipped: monitor", "trained: train"):
        assert f"| {stage} |" in report
    assert "| task | metric | pretrained:bartending | quick preset, trained here |" in report
    assert (out / "shipped" / "eval" / "metrics.json").exists() and (out / "trained" / "eval" / "metrics.json").exists()
    assert json.loads((out / "shipped" / "eval" / "metrics.json").read_text())["split"] == "all"
    assert "shipped/video/camera_overlay.mp4" in report
    assert "| nominal |" in report
    assert "nan" not in report
