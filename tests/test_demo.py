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
    ep = out / "data" / "episodes" / "bartending-act-s0-00001" / "episode.json"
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
    assert not (out / "run").exists() and not (out / "report.md").exists()


@pytest.mark.slow  # ≈ 2 min idle (5 under load): a one-epoch model keeps the nominal scenario retrying
def test_tiny_demo_runs_every_stage_and_writes_the_report(tmp_path):
    out = tmp_path / "demo_out"
    assert (
        main(
            [
                "demo",
                "--out",
                str(out),
                "--episodes",
                "6",
                "--workers",
                "1",
                "--scenarios",
                "nominal",
                "optim.epochs=1",
                "progress=false",
            ]
        )
        == 0
    )
    report = (out / "report.md").read_text()
    for stage in ("simulate", "features", "train", "evaluate", "monitor"):
        assert f"| {stage} |" in report
    assert (out / "run" / "model.safetensors").exists() and (out / "run" / "eval" / "metrics.json").exists()
    assert (out / "monitor" / "events.jsonl").exists()  # one scenario: no per-scenario folder
    assert "monitor/timeline.png" in report and "monitor/camera_overlay.mp4" in report
    assert "nan" not in report  # 6 episodes leave the validation split empty: n/a, not nan
