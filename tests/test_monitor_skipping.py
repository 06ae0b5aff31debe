"""Frames no node of the tree reads are skipped, not evaluated: core motion, idle with nothing to check.

Symbolic bartending world (no pybullet, no pixels); each run takes milliseconds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conditionnet.datasets.format import UNSATISFIED
from conditionnet.monitor.condition_sources import Observation, OracleSource, ScriptedSource
from conditionnet.monitor.monitor import Monitor, MonitorConfig, Trigger
from conditionnet.monitor.runner import run_scenario
from conditionnet.monitor.scenarios import SCENARIOS
from conditionnet.monitor.summary import summary_markdown
from conditionnet.monitor.world import Perturbation, SkillTiming, SymbolicBartending


class CountingOracle(OracleSource):
    """The oracle, remembering the (phase, frame) of every frame it was asked about."""

    def __init__(self, actions):
        super().__init__(actions)
        self.asked: list[tuple[str | None, int]] = []

    def predict(self, obs: Observation) -> np.ndarray:
        self.asked.append((obs.context.get("phase"), obs.frame))
        return super().predict(obs)


def _run(world=None, source=None, triggers=(), **cfg):
    world = SymbolicBartending() if world is None else world
    source = CountingOracle(world.actions) if source is None else source
    events: list[dict] = []
    run = Monitor(
        world, source, MonitorConfig(**{"render": False, **cfg}), triggers=triggers, on_event=events.append
    ).run()
    return run, events, source


def test_core_frames_are_skipped_with_the_reason_logged_and_never_evaluated():
    run, events, src = _run()
    assert run.task_result == "finished"
    core = [e for e in events if e["phase"] == "core"]
    assert len(core) >= 6 * 10  # every action has a core motion
    assert all(e["skipped"] == "core" and e["dropped"] is False for e in core)
    assert not [e for e in events if e["phase"] in ("pre", "post") and e["skipped"] is not None]
    assert "core" not in {phase for phase, _ in src.asked}  # the source never saw a core frame
    assert not [r for r in run.results if r["phase"] == "core"]
    assert run.frames_skipped == sum(e["skipped"] is not None for e in events) >= len(core)
    assert run.frames_evaluated + run.frames_dropped + run.frames_skipped == run.frames_captured
    # evaluating everything (the comparison mode) asks the source about the core frames too
    run_all, events_all, src_all = _run(skip_unread=False)
    assert run_all.frames_skipped == 0 and all(e["skipped"] is None for e in events_all)
    assert sum(phase == "core" for phase, _ in src_all.asked) == len(core)


def test_events_jsonl_names_each_skipped_frame_and_why(tmp_path):
    res = run_scenario(None, SCENARIOS["nominal"], tmp_path, oracle=True, world=SymbolicBartending(), video=False)
    lines = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert len(lines) == res.frames
    skipped = {e["frame"]: e["skipped"] for e in lines if e["skipped"] is not None}
    assert len(skipped) == res.frames_skipped > 0
    assert set(skipped.values()) <= {"core", "idle"}
    assert all(e["phase"] == "core" for e in lines if e["skipped"] == "core")
    evaluated = {r["frame"] for e in lines for r in e["results"] if "probs" in r}
    assert not evaluated & set(skipped)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames_skipped"] == res.frames_skipped and res.row()["frames_skipped"] == res.frames_skipped


def test_idle_frames_are_skipped_only_when_no_precondition_will_be_read():
    # a one-action task whose bottle is taken away: after the halt the only action is blocked, so no
    # `Check precondition` reads a prediction until something else succeeds, which nothing can
    world = SymbolicBartending(actions=("pick up bottle",))
    remove = Trigger(Perturbation("remove_object", {"name": "bottle"}), "pick up bottle", "pre", 3)
    run, events, src = _run(world, triggers=[remove])
    assert run.halted == ["pick up bottle"] and run.task_result == "idle"
    halt_tick = run.anomalies[0].tick
    after = [e for e in events if e["tick"] >= halt_tick]
    assert after and all(e["action"] is None and e["skipped"] == "idle" for e in after)
    assert max(frame for _, frame in src.asked) < halt_tick
    assert events[0]["action"] is None and events[0]["skipped"] is None  # frame 0: the task has not started
    # with other actions still open, Idle frames are read (their preconditions are checked) and evaluated
    run, events, _ = _run(triggers=SCENARIOS["bottle_removed"].triggers)
    idle = [e for e in events if e["node"] == "Idle"]
    assert run.task_result == "idle" and idle and all(e["skipped"] is None for e in idle)
    # a finished task: its last frame, with every action closed, is read by nobody
    run, events, _ = _run()
    assert events[-1]["skipped"] == "idle" and [e["skipped"] for e in events].count("idle") == 1


def _core_flip(obs: Observation, action: str):
    """Oracle labels, but `unsatisfied` for every action on core frames (read by nobody if right)."""
    return UNSATISFIED if obs.context.get("phase") == "core" else obs.oracle[action]


@pytest.mark.parametrize("name", list(SCENARIOS))
@pytest.mark.parametrize("flip_core", [False, True])
def test_skipping_changes_no_decision_when_every_frame_is_evaluated_in_time(name, flip_core):
    spec = SCENARIOS[name]
    runs, skipped = {}, set()
    for skip in (True, False):
        world = SymbolicBartending()
        source = ScriptedSource(world.actions, _core_flip) if flip_core else OracleSource(world.actions)
        runs[skip], events, _ = _run(world, source, spec.triggers, skip_unread=skip)
        skipped |= {e["frame"] for e in events if e["skipped"] is not None}
    skip, full = runs[True], runs[False]
    assert skip.frames_skipped > 0 and skip.frames_dropped == full.frames_dropped == 0
    for field in ("ticks", "frame_labels", "tree_log", "done", "failed", "recovered", "halted", "task_result"):
        assert getattr(skip, field) == getattr(full, field), field
    assert skip.anomalies == full.anomalies
    assert len(skipped) == skip.frames_skipped

    def same(results):  # without the measured wall time of each inference
        return [{k: v for k, v in r.items() if k != "latency_ms"} for r in results if r["frame"] not in skipped]

    assert same(full.results) == same(skip.results) and len(full.results) > len(skip.results)


@pytest.mark.parametrize("latency,core", [(0.25, 11), (0.25, 16), (0.35, 15), (0.45, 11), (0.45, 16)])
def test_skipping_core_frames_drops_fewer_checked_frames(latency, core):
    # With a fake latency the evaluator is busy with a core frame when the effect phase starts, so its
    # first frames are dropped and the effect check waits longer for its evaluated frames.
    out = {}
    for skip in (True, False):
        run, events, _ = _run(SymbolicBartending(timing=SkillTiming(core=core)), latency_s=latency, skip_unread=skip)
        assert run.task_result == "finished" and not run.anomalies
        checked = [e for e in events if e["phase"] in ("pre", "post")]
        first_effect = {}
        for e in checked:
            if e["phase"] == "post":
                first_effect.setdefault(e["attempt"], e)
        out[skip] = (sum(e["dropped"] for e in checked), run.ticks, [e["dropped"] for e in first_effect.values()])
    (dropped_skip, ticks_skip, first_skip), (dropped_all, ticks_all, first_all) = out[True], out[False]
    assert dropped_skip < dropped_all
    assert ticks_skip < ticks_all  # the effect checks end sooner
    assert not any(first_skip) and any(first_all)  # each effect phase starts with an evaluation


def test_a_slow_evaluator_drops_deterministically_within_each_stretch_of_read_frames():
    # 250 ms at 10 fps: from the first frame of each stretch of frames handed to the evaluator, one is
    # accepted and the next two are dropped; a stretch starts with an evaluation because the skipped
    # core motion before it (14 frames) outlasts the inference
    run, events, _ = _run(latency_s=0.25)
    stretches: list[list[dict]] = []
    for e in events:
        if e["skipped"] is None:
            if stretches and stretches[-1][-1]["frame"] == e["frame"] - 1:
                stretches[-1].append(e)
            else:
                stretches.append([e])
    assert len(stretches) == 7  # the six core motions split the run
    for s in stretches:
        accepted = [e["frame"] for e in s if not e["dropped"]]
        assert accepted == list(range(s[0]["frame"], s[-1]["frame"] + 1, 3))
    assert [r["frame"] for r in run.results] == [
        f for s in stretches for f in (e["frame"] for e in s if not e["dropped"])
    ]


def test_a_slow_evaluator_detects_an_effect_failure_no_later_when_core_frames_are_skipped():
    grasp_miss = [Trigger(Perturbation("offset_next_grasp"), "pick up cloth", "pre", 0)]
    frames = {}
    for skip in (True, False):
        run, _, _ = _run(
            SymbolicBartending(timing=SkillTiming(core=16)), triggers=grasp_miss, latency_s=0.45, skip_unread=skip
        )
        assert [(a.action, a.phase) for a in run.anomalies] == [("pick up cloth", "post")]
        assert run.task_result == "finished_with_recovery"
        frames[skip] = run.anomalies[0].frame
    assert frames[True] < frames[False]


def test_the_source_gets_no_pixels_for_a_frame_it_does_not_evaluate():
    class Camera(SymbolicBartending):
        renders = 0

        def render(self):
            self.renders += 1
            return np.zeros((8, 8, 3), np.uint8)

    class Seeing(CountingOracle):
        needs_image = True

    for video in (False, True):
        world = Camera()
        run, _, _ = _run(world, Seeing(world.actions), render=video)
        assert world.renders == (run.frames_captured if video else run.frames_captured - run.frames_skipped)


def test_summary_says_skipped_of_all_frames_and_dropped_of_the_rest():
    res = run_scenario(
        None,
        SCENARIOS["nominal"],
        None,
        oracle=True,
        world=SymbolicBartending(),
        video=False,
        config=MonitorConfig(render=False, latency_s=0.25),
    )
    assert res.frames_skipped > 0 and res.frames_dropped > 0
    row = next(line for line in summary_markdown([res]).splitlines() if line.startswith("| nominal |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    head = next(line for line in summary_markdown([res]).splitlines() if line.startswith("| scenario |"))
    names = [c.strip() for c in head.strip("|").split("|")]
    assert cells[names.index("skipped")] == f"{res.frames_skipped}/{res.frames}"
    assert cells[names.index("dropped")] == f"{res.frames_dropped}/{res.frames - res.frames_skipped}"
    assert res.frames_evaluated + res.frames_dropped + res.frames_skipped == res.frames


def test_cli_evaluate_all_turns_skipping_off(monkeypatch, tmp_path):
    import conditionnet.monitor.runner as runner
    from conditionnet.cli import main

    seen = []

    def fake_run_scenario(run_dir, name, out, oracle=False, seed=0, **kwargs):
        seen.append(kwargs["config"].skip_unread)
        return run_scenario(None, SCENARIOS[name], None, oracle=True, world=SymbolicBartending(), video=False)

    monkeypatch.setattr(runner, "run_scenario", fake_run_scenario)
    for flag, expect in (([], True), (["--evaluate-all"], False)):
        assert main(["monitor", "--oracle", "--scenario", "nominal", "--no-video", "--out", str(tmp_path), *flag]) == 0
        assert seen[-1] is expect
