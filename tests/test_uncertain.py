"""`uncertain` answers (top class below the confidence threshold) and calibrated alarms in `review`.

An uncertain frame is logged and counted, never a match (it satisfies no precondition and confirms no effect)
and never a mismatch (it neither extends nor breaks a streak).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conditionnet.cli import main
from conditionnet.datasets import Dataset
from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.evaluation.metrics import classification_metrics
from conditionnet.monitor.condition_sources import OracleSource, ScriptedSource, one_hot
from conditionnet.monitor.live import (
    DEFAULT_MIN_CONFIDENCE,
    UNCERTAIN,
    UNCERTAIN_CLASS,
    LiveMonitor,
    answer,
)
from conditionnet.monitor.monitor import Monitor, MonitorConfig
from conditionnet.monitor.review import NOMINAL, review_dataset, write_review
from conditionnet.monitor.runner import run_scenario
from conditionnet.monitor.scenarios import SCENARIOS
from conditionnet.monitor.summary import summary_markdown
from conditionnet.monitor.world import BARTENDING_ACTIONS, SkillTiming, SymbolicBartending
from conditionnet.testing import write_toy_dataset
from fixtures_models import BlockModel, vague

TASK = ("pick up bottle", "pour juice into cup", "place bottle on table")


def probs(pick: int | np.ndarray, others: int = UNSATISFIED) -> np.ndarray:
    """(A, 3): `pick up bottle`'s row (a class, confident at 0.9, or a probability row), the others `others`."""
    rows = one_hot([others] * len(TASK), confidence=0.9)
    rows[0] = pick if isinstance(pick, np.ndarray) else one_hot([pick], 0.9)[0]
    return rows


# -- the answer --------------------------------------------------------------------------------------------


def test_answer_is_uncertain_below_the_threshold_and_zero_turns_it_off():
    assert DEFAULT_MIN_CONFIDENCE == 0.5
    assert answer(vague(EFFECT)) == UNCERTAIN_CLASS and answer(vague(EFFECT), 0.0) == EFFECT
    assert answer(np.array([0.5, 0.3, 0.2])) == PRECONDITION  # at the threshold: a class
    assert answer(np.array([0.9, 0.05, 0.05]), 0.95) == UNCERTAIN_CLASS
    with pytest.raises(ValueError, match="min_confidence"):
        LiveMonitor(TASK, min_confidence=1.5)
    with pytest.raises(ValueError, match="min_confidence"):
        MonitorConfig(min_confidence=-0.1)


def test_the_calibration_leaves_out_the_frames_the_monitor_calls_uncertain():
    from conditionnet.evaluation import alarms

    assert alarms.DEFAULT_MIN_CONFIDENCE == DEFAULT_MIN_CONFIDENCE  # one rule for calibrating and monitoring
    table = {(0, 0): vague(EFFECT), (1, 0): np.array([0.1, 0.8, 0.1]), (2, 0): np.array([0.5, 0.25, 0.25])}
    assert alarms.confident_classes(table, [0, 1, 2], 0, 0.5) == {1: EFFECT, 2: PRECONDITION}
    assert alarms.confident_classes(table, [0, 1, 2], 0, 0.0) == {0: EFFECT, 1: EFFECT, 2: PRECONDITION}


# -- LiveMonitor -------------------------------------------------------------------------------------------


def test_an_uncertain_precondition_makes_no_action_feasible_and_is_reported():
    live = LiveMonitor(TASK)
    ev = live.observe(probs(vague(PRECONDITION)))
    assert ev.feasible == () and ev.predicted["pick up bottle"] == UNCERTAIN
    assert ev.predicted["pour juice into cup"] == "unsatisfied"
    # the same frame, the rule off: its most probable class counts
    assert LiveMonitor(TASK, min_confidence=0).observe(probs(vague(PRECONDITION))).feasible == ("pick up bottle",)


def test_uncertain_frames_neither_extend_nor_break_a_mismatch_streak():
    stream = [UNSATISFIED] * 4 + [None] * 3 + [UNSATISFIED] * 4  # None: an uncertain frame that leans to a match
    live = LiveMonitor(TASK)
    fired = []
    for f, label in enumerate(stream):
        row = vague(PRECONDITION) if label is None else one_hot([label], 0.9)[0]
        ev = live.observe(probs(row), "pick up bottle", "pre", frame=f)
        fired += list(ev.anomalies)
        if label is None:
            assert ev.mismatches == 4 and ev.predicted["pick up bottle"] == UNCERTAIN
    # a match would have reset the streak (no alarm), a mismatch would have fired at frame 7
    assert [(a.frame, a.streak) for a in fired] == [(10, 8)]
    assert live.frames_uncertain == 3 and live.uncertain(fired[0].attempt, "pre") == 3


def test_uncertain_frames_alone_raise_nothing_and_leave_the_phase_unverified():
    live = LiveMonitor(TASK)
    attempt = live.skill_started("pick up bottle")
    live.phase_changed("post")
    for _ in range(20):  # leaning to `unsatisfied` throughout: as mismatches they would fire at the 8th
        assert not live.observe(probs(vague(UNSATISFIED))).anomalies
    assert live.skill_finished() is None and live.judged(attempt, "post") == 0
    (u,) = live.unverified
    assert (u.action, u.phase, u.attempt, u.frames, u.uncertain) == ("pick up bottle", "post", attempt, 20, 20)
    assert live.observe(probs(UNSATISFIED)).unverified == (u,)  # the next frame's event carries it once
    assert live.observe(probs(UNSATISFIED)).unverified == ()


def test_a_short_phase_with_an_uncertain_frame_is_not_every_frame_mismatching():
    live = LiveMonitor(TASK)
    live.skill_started("pick up bottle")
    live.phase_changed("post")
    for row in (one_hot([UNSATISFIED], 0.9)[0], vague(UNSATISFIED), one_hot([UNSATISFIED], 0.9)[0]):
        live.observe(probs(row))
    assert live.skill_finished() is None and live.anomalies == []
    assert [u.phase for u in live.unverified] == ["post"]  # two confident mismatches confirm nothing either


# -- the sim monitor ---------------------------------------------------------------------------------------


def _vague_where(predicate):
    """Oracle labels; the running action's answer leans to its label at 0.4 where `predicate(obs, action)`."""

    def fn(obs, action):
        label = obs.oracle[action]
        return vague(label) if predicate(obs, action) else label

    return fn


def _post(action: str, first: int | None = None):
    seen: dict[int, int] = {}

    def pred(obs, a):
        ctx = obs.context
        if a != action or ctx.get("action") != action or ctx.get("phase") != "post":
            return False
        seen[obs.frame] = len(seen)
        return first is None or seen[obs.frame] < first

    return pred


def _done_tick(run, action: str) -> int:
    return next(e["tick"] for e in run.tree_log if e["event"] == "done" and e["action"] == action)


def test_the_effect_check_waits_for_confident_frames():
    timing = SkillTiming(post=6)  # shorter than the window: the check waits for the frames after the motion
    world = SymbolicBartending(timing=timing)
    base = Monitor(world, OracleSource(world.actions), MonitorConfig(render=False)).run()
    world = SymbolicBartending(timing=timing)
    source = ScriptedSource(world.actions, _vague_where(_post("pick up bottle", first=5)))
    run = Monitor(world, source, MonitorConfig(render=False)).run()
    assert run.task_result == "finished" and not run.anomalies and not run.unverified
    # five effect frames that look like the effect but not enough to say so: five more frames to wait
    assert _done_tick(run, "pick up bottle") == _done_tick(base, "pick up bottle") + 5
    assert run.frames_uncertain == 5
    rows = [r for r in run.results if r.get("predicted") == UNCERTAIN]
    assert len(rows) == 5 and all(r["uncertain"] == ["pick up bottle"] and r["mismatches"] == 0 for r in rows)


def test_an_effect_no_confident_frame_showed_is_accepted_unverified_and_counted(tmp_path):
    source = ScriptedSource(BARTENDING_ACTIONS, _vague_where(_post("pick up bottle")))
    res = run_scenario(None, SCENARIOS["nominal"], tmp_path, source=source, world=SymbolicBartending(), video=False)
    assert res.anomalies == [] and res.task_result == "finished"  # not a mismatch: no recovery
    assert res.unverified == 1 and res.frames_uncertain > 0 and res.frames_checked > res.frames_uncertain
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames_uncertain"] == res.frames_uncertain and summary["unverified"] == 1
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    tree = [t for e in events for t in e["tree"] if t["event"] == "unverified"]
    assert [(t["action"], t["phase"], t["uncertain"]) for t in tree] == [
        ("pick up bottle", "post", res.frames_uncertain)
    ]
    md = summary_markdown([res])
    head = next(line for line in md.splitlines() if line.startswith("| scenario |"))
    row = next(line for line in md.splitlines() if line.startswith("| nominal |"))
    cells = dict(zip([c.strip() for c in head.strip("|").split("|")], [c.strip() for c in row.strip("|").split("|")]))
    assert cells["uncertain"] == f"{res.frames_uncertain}/{res.frames_checked} (1 unverified)"


def test_uncertain_preconditions_start_nothing_and_the_oracle_is_never_uncertain():
    world = SymbolicBartending()
    source = ScriptedSource(world.actions, _vague_where(lambda obs, a: True))
    run = Monitor(world, source, MonitorConfig(render=False)).run()
    assert run.task_result == "idle" and not any(e["event"] == "start" for e in run.tree_log)
    world = SymbolicBartending()
    off = Monitor(world, source, MonitorConfig(render=False, min_confidence=0)).run()
    assert off.task_result == "finished"  # the same answers, their most probable class taken
    world = SymbolicBartending()
    oracle = Monitor(world, OracleSource(world.actions, confidence=0.4), MonitorConfig(render=False)).run()
    assert oracle.task_result == "finished" and oracle.frames_uncertain == 0


# -- review ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("uncertain") / "toy", episodes=4, cameras=("front",), seed=1)


def test_review_calls_an_unconfirmed_segment_uncertain_and_scores_it_apart(toy, tmp_path):
    ds = Dataset(toy)
    sure = review_dataset(ds, BlockModel(), progress=False)
    review = review_dataset(ds, BlockModel(vague_lifted=True), progress=False)
    for a, b in zip(sure.segments, review.segments):
        lifted = (a.action == "lift block" and a.verdict == NOMINAL) or a.action == "lower block"
        # a lift's post and a lowering's pre show the block lifted: nothing confirms them
        assert b.verdict == (UNCERTAIN if lifted else a.verdict)
        if lifted:
            assert b.unverified == (("post",) if a.action == "lift block" else ("pre",)) and b.uncertain
    write_review(review, tmp_path, score=classification_metrics, timelines=False)
    data = json.loads((tmp_path / "review.json").read_text())
    n_uncertain = sum(s.verdict == UNCERTAIN for s in review.segments)
    assert data["counts"][UNCERTAIN] == n_uncertain > 0 and data["min_confidence"] == DEFAULT_MIN_CONFIDENCE
    frames = sum(len(s.uncertain) for s in review.segments)
    assert data["counts"]["frames_uncertain"] == frames == data["agreement"]["uncertain_frames"]
    assert data["agreement"]["segments"] == len(review.segments) - n_uncertain  # left out of the verdict scores
    assert data["agreement"]["uncertain_segments"] == n_uncertain and data["agreement"]["verdict"]["accuracy"] == 1.0
    assert all(s["agrees"] is None for s in data["uncertain"])
    md = (tmp_path / "review.md").read_text()
    assert f"## Uncertain segments ({n_uncertain})" in md and f"{frames} of {data['counts']['frames_checked']}" in md
    # the rule off: every answer is its most probable class, as the confident model's
    off = review_dataset(ds, BlockModel(vague_lifted=True), min_confidence=0, progress=False)
    assert [s.verdict for s in off.segments] == [s.verdict for s in sure.segments]


def _calibration(path, windows: dict, min_confidence: float | None = DEFAULT_MIN_CONFIDENCE):
    data = {} if min_confidence is None else {"calibration_data": {"min_confidence": min_confidence}}
    entry = {"windows": windows, "pooled": {"pre": 8, "post": 8}}
    path.write_text(json.dumps({"alphas": {"0.05": entry}, **data}))
    return path


@pytest.fixture
def always_effect(monkeypatch, tmp_path):
    """`--run` loads a model that says `effect` everywhere: every approach mismatches from its first frame."""
    from conditionnet.prediction import Predictor

    monkeypatch.setattr(Predictor, "from_run", classmethod(lambda cls, *a, **k: BlockModel(always=EFFECT)))
    run = tmp_path / "run"
    run.mkdir()
    return run


def test_cli_review_with_calibrated_alarms_fires_at_the_calibrated_window(toy, always_effect, tmp_path, capsys):
    base = ["review", "--run", str(always_effect), "--data", str(toy), "--no-timelines"]
    assert main([*base, "--out", str(tmp_path / "uniform")]) == 0
    cal = _calibration(tmp_path / "cal.json", {"lift block": {"pre": 3, "post": 3}})
    args = [
        *base,
        "--out",
        str(tmp_path / "cal"),
        "--alarm",
        "calibrated",
        "--alpha",
        "0.05",
        "--calibration",
        str(cal),
    ]
    assert main(args) == 0
    assert "calibrated alarms (alpha 0.05" in capsys.readouterr().out
    uniform = json.loads((tmp_path / "uniform" / "review.json").read_text())
    calibrated = json.loads((tmp_path / "cal" / "review.json").read_text())
    assert uniform["alarm"] == "window" and calibrated["alarm"].startswith("alpha 0.05")
    # lift block: its calibrated window of 3; lower block, which the file lacks: the pooled 8
    assert calibrated["windows"] == {"lift block": {"pre": 3, "post": 3}, "lower block": {"pre": 8, "post": 8}}
    segs = [
        (u, c)
        for eu, ec in zip(uniform["episodes"], calibrated["episodes"])
        for u, c in zip(eu["segments"], ec["segments"])
    ]
    for u, c in segs:
        length = c["pre"][1] - c["pre"][0]
        assert u["verdict"] == c["verdict"] == "precondition violated"
        assert u["alarm_frame"] == c["pre"][0] + min(8, length) - 1
        want = 3 if c["action"] == "lift block" else 8
        assert c["alarm_frame"] == c["pre"][0] + min(want, length) - 1
    assert any(c["alarm_frame"] < u["alarm_frame"] for u, c in segs)  # the 6-frame approach: frame 2, not 5
    assert "calibrated windows (alpha 0.05" in (tmp_path / "cal" / "review.md").read_text()


def test_cli_review_calibration_errors_and_the_confidence_mismatch_warning(toy, always_effect, tmp_path, capsys):
    base = ["review", "--run", str(always_effect), "--data", str(toy), "--no-timelines", "--out", str(tmp_path / "o")]
    assert main([*base, "--alarm", "calibrated"]) == 2  # no RUN/calibration.json
    assert "no calibration" in capsys.readouterr().err
    cal = _calibration(tmp_path / "cal.json", {"lift block": {"pre": 3, "post": 3}}, min_confidence=None)
    assert main([*base, "--alarm", "calibrated", "--alpha", "0.01", "--calibration", str(cal)]) == 2
    assert "no windows for alpha 0.01 (it has 0.05)" in capsys.readouterr().err
    assert main([*base, "--alarm", "calibrated", "--alpha", "0.05", "--calibration", str(cal)]) == 0
    assert "calibrated with min confidence 0 " in capsys.readouterr().err  # a file made judging every frame
    assert (
        main([*base, "--alarm", "calibrated", "--alpha", "0.05", "--calibration", str(cal), "--min-confidence", "0"])
        == 0
    )
    assert "warning" not in capsys.readouterr().err
    assert main([*base, "--min-confidence", "2"]) == 2
    assert "--min-confidence" in capsys.readouterr().err


def test_monitor_and_review_share_the_alarm_options(capsys):
    for command in ("monitor", "review"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--alarm {window,calibrated}" in text and "--calibration" in text
        assert f"(default {DEFAULT_MIN_CONFIDENCE:g}; 0: never)" in text


# -- the service -------------------------------------------------------------------------------------------


def test_a_stream_takes_its_threshold_and_counts_uncertain_frames():
    import base64

    from fastapi.testclient import TestClient

    from conditionnet.serve.app import create_app

    class Vague:
        def predict(self, images, actions):
            return np.stack([np.stack([vague(PRECONDITION)] * len(actions))] * len(images))

    raw = {"encoding": "rgb8", "width": 4, "height": 4, "data": base64.b64encode(bytes(48)).decode()}
    with TestClient(create_app(Vague())) as client:
        strict = client.post("/v1/streams", json={"actions": list(TASK)}).json()
        lenient = client.post("/v1/streams", json={"actions": list(TASK), "min_confidence": 0.3}).json()
        assert strict["min_confidence"] == DEFAULT_MIN_CONFIDENCE and lenient["min_confidence"] == 0.3
        frame = {"image": raw, "action": TASK[0], "phase": "pre"}
        ev = client.post(f"/v1/streams/{strict['stream']}/frames", json=frame).json()["event"]
        assert ev["predicted"][TASK[0]] == UNCERTAIN and ev["mismatches"] == 0
        ev = client.post(f"/v1/streams/{lenient['stream']}/frames", json=frame).json()["event"]
        assert ev["predicted"][TASK[0]] == "precondition"
        assert client.get(f"/v1/streams/{strict['stream']}").json()["frames_uncertain"] == 1
        assert client.post("/v1/streams", json={"actions": list(TASK), "min_confidence": 1.5}).status_code == 422
