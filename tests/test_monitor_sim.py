"""Execution monitoring on the PyBullet simulator with the oracle: every scenario reaches its outcome.

The oracle runs render nothing (no pixels needed), so each scenario costs a few seconds of physics.
One test renders small frames to check the artefacts (events.jsonl, timeline PNG, overlay MP4).
"""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pybullet")

from conditionnet.monitor.monitor import MonitorConfig  # noqa: E402
from conditionnet.monitor.runner import run_scenario, run_scenarios  # noqa: E402
from conditionnet.monitor.scenarios import SCENARIOS  # noqa: E402


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_sim_scenario_with_oracle_reaches_expected_outcome(name):
    res = run_scenario(None, name, None, oracle=True, seed=0, video=False)
    assert res.passed, res.problems
    assert res.false_alarms == 0 and res.frames_dropped == 0
    if SCENARIOS[name].expected.anomalies:
        assert res.anomaly_frame is not None and res.anomaly_frame >= res.perturbation_frame


def test_sim_drop_carrying_recovers_with_a_detection_as_late_as_a_models():
    # A model first sees the slipped bottle 2 frames after the sim does (it is still falling), so it detects
    # the drop at 9 frames. On scene 0 the redo's approach then started with the open hand over the
    # standing bottle and knocked it over; the pick-up's approach now clears the bottle first.
    res = run_scenario(None, "drop_carrying", None, oracle=True, seed=0, video=False, config=MonitorConfig(window=10))
    assert res.anomaly_frame - res.perturbation_frame == 9
    assert res.passed, res.problems


def test_sim_scenario_writes_events_timeline_and_video(tmp_path):
    # 40 ticks are enough to see the removal, the anomaly and the halt (rendering is the cost here)
    res = run_scenario(
        None,
        "bottle_removed",
        tmp_path,
        oracle=True,
        seed=0,
        image_size=(64, 64),
        config=MonitorConfig(latency_s=0.0, max_ticks=40),
    )
    assert res.task_result == "timeout" and res.anomaly_frame is not None and res.decision.startswith("halt")
    lines = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert len(lines) == res.frames
    for key in ("tick", "frame", "action", "phase", "results", "dropped", "decisions", "node"):
        assert key in lines[0]
    with_result = [r for e in lines for r in e["results"] if "probs" in r]
    assert with_result and len(with_result[0]["probs"]) == 6
    decided = [d for e in lines for d in e["decisions"]]
    assert decided and decided[0].startswith("halt pick up bottle")
    png = (tmp_path / "timeline.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    import av

    with av.open(str(tmp_path / "camera_overlay.mp4")) as c:
        n = sum(1 for _ in c.decode(video=0))
    assert n == res.frames
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"] == "bottle_removed" and summary["anomaly_frame"] == res.anomaly_frame
    assert (tmp_path / "behavior_tree.txt").exists()


def test_sim_slow_inference_drops_frames_but_still_detects():
    # 250 ms per frame at 10 fps: two of three frames the tree reads are dropped (core frames are
    # skipped, not evaluated); the spill is still found in the effect phase
    cfg = MonitorConfig(latency_s=0.25)
    res = run_scenario(None, "push_spill", None, oracle=True, seed=0, video=False, config=cfg)
    assert res.frames_skipped > 0 and res.frames_dropped > (res.frames - res.frames_skipped) // 2
    assert res.passed, res.problems


def test_sim_scenarios_over_several_seeds_write_a_pass_rate(tmp_path):
    from conditionnet.monitor.runner import run_seeds

    results = run_seeds(None, ["nominal", "cup_missing"], tmp_path, [0, 3], oracle=True, video=False)
    assert [(r.scenario, r.seed) for r in results] == [
        ("nominal", 0),
        ("cup_missing", 0),
        ("nominal", 3),
        ("cup_missing", 3),
    ]
    assert all(r.passed for r in results), {(r.scenario, r.seed): r.problems for r in results if not r.passed}
    assert (tmp_path / "seed-3" / "cup_missing" / "events.jsonl").exists()
    table = (tmp_path / "pass_rate.md").read_text()
    assert "| cup_missing | 2 | 2/2 | - | 2/2 |" in table and "4/4 scenario runs" in table
    assert len(json.loads((tmp_path / "summary.json").read_text())) == 4


def test_run_seeds_resumes_from_the_scenario_runs_a_cut_short_job_finished(tmp_path):
    from conditionnet.monitor.runner import run_seeds

    run_seeds(None, ["nominal"], tmp_path, [0, 3], oracle=True, video=False)
    kept = tmp_path / "seed-3" / "nominal" / "summary.json"
    marked = json.loads(kept.read_text()) | {"false_alarms": 7}  # a value only the file can supply
    kept.write_text(json.dumps(marked))
    (tmp_path / "seed-0" / "nominal" / "summary.json").write_text('{"scenario": "nomi')  # cut short mid-write

    results = run_seeds(None, ["nominal"], tmp_path, [0, 3], oracle=True, video=False, resume=True)
    assert [(r.seed, r.false_alarms) for r in results] == [(0, 0), (3, 7)]  # 0 run again, 3 read back
    assert json.loads((tmp_path / "seed-0" / "nominal" / "summary.json").read_text())["seed"] == 0
    assert [r["false_alarms"] for r in json.loads((tmp_path / "summary.json").read_text())] == [0, 7]
    again = run_seeds(None, ["nominal"], tmp_path, [3], oracle=True, video=False)  # without resume: run
    assert again[0].false_alarms == 0


def test_resuming_runs_that_all_finished_loads_no_model(tmp_path, monkeypatch):
    from conditionnet.monitor import condition_sources
    from conditionnet.monitor.runner import run_scenarios, run_seeds

    run_seeds(None, ["nominal"], tmp_path, [0, 3], oracle=True, video=False)
    for seed in (0, 3):  # as if a model had made them
        kept = tmp_path / f"seed-{seed}" / "nominal" / "summary.json"
        kept.write_text(json.dumps(json.loads(kept.read_text()) | {"source": "model"}))

    def no_model(*args, **kwargs):
        raise AssertionError("a model was loaded for runs that were all read back")

    monkeypatch.setattr(condition_sources.ModelSource, "from_run", no_model)
    results = run_seeds("no-such-run", ["nominal"], tmp_path, [0, 3], video=False, resume=True)
    assert [(r.seed, r.source) for r in results] == [(0, "model"), (3, "model")]
    assert run_scenarios("no-such-run", ["nominal"], tmp_path / "seed-3", seed=3, video=False, resume=True)[0].seed == 3
    with pytest.raises(AssertionError, match="was loaded"):  # a run left to do still needs the model
        run_seeds("no-such-run", ["nominal"], tmp_path, [0, 5], video=False, resume=True)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_sim_all_scenarios_other_seeds(tmp_path, seed):
    results = run_scenarios(None, list(SCENARIOS), tmp_path, oracle=True, seed=seed, video=False)
    assert all(r.passed for r in results), {r.scenario: r.problems for r in results if not r.passed}
    rows = [line for line in (tmp_path / "summary.md").read_text().splitlines() if line.startswith("|")]
    assert len(rows) == len(SCENARIOS) + 2  # header, rule, one row per scenario (a footnote follows)
