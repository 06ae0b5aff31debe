"""Execution monitor: tree shape, the 8-frame rule on synthetic streams, decisions, dropped frames.

These run on the symbolic bartending world (no pybullet, no pixels): each run takes milliseconds.
The same scenarios on the PyBullet simulator are in test_monitor_sim.py.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.monitor.bt import ExecutionState, TreeContext, build_tree, render_tree
from conditionnet.monitor.condition_sources import Observation, OracleSource, ScriptedSource
from conditionnet.monitor.monitor import Monitor, MonitorConfig, ThreadedEvaluator, Trigger, VirtualLatencyEvaluator
from conditionnet.monitor.outcome import check_outcome
from conditionnet.monitor.runner import run_scenario
from conditionnet.monitor.scenarios import SCENARIOS
from conditionnet.monitor.summary import summary_markdown
from conditionnet.monitor.world import BARTENDING_ACTIONS, Perturbation, SkillTiming, SymbolicBartending


def _run(source_fn=None, triggers=(), world=None, **cfg):
    world = SymbolicBartending() if world is None else world
    source = OracleSource(world.actions) if source_fn is None else ScriptedSource(world.actions, source_fn)
    mon = Monitor(world, source, MonitorConfig(render=False, **cfg), triggers=triggers)
    return mon, mon.run()


def _corrupt(predicate, wrong=UNSATISFIED):
    """Oracle labels, except the current action's label where `predicate(obs, action)` holds."""

    def fn(obs: Observation, action: str):
        label = obs.oracle[action]
        if obs.context.get("action") == action and predicate(obs, action):
            return wrong
        return label

    return fn


# -- the tree ------------------------------------------------------------------------------------------


def test_tree_shape_matches_the_paper_figure():
    ctx = TreeContext(SymbolicBartending(), ExecutionState(BARTENDING_ACTIONS), lambda a: None, lambda a: None)
    root = build_tree(ctx)
    assert root.name == "Root" and type(root).__name__ == "Selector"
    assert [c.name for c in root.children] == list(BARTENDING_ACTIONS) + ["Idle"]
    pour = root.children[1]
    assert [c.name for c in pour.children] == ["Pre-Motion Execution", "Transition-Motion Execution", "Effect check"]
    assert [c.name for c in pour.children[0].children] == ["Check precondition", "Approach Cup", "Pre-Motion finished"]
    assert [c.name for c in pour.children[1].children] == [
        "Has Pre-Motion finished?",
        "Tilt",
        "Transition-Motion finished",
    ]
    effect = pour.children[2]
    assert effect.children[0].name == "Has Transition-Motion finished?"
    assert [c.name for c in effect.children[1].children][:2] == ["Check effect and set flag", "Recovery: wipe spill"]
    text = render_tree(root)["text"]
    assert "Root" in text and "Idle" in text and "Recovery: re-grasp cloth" in text


def test_render_tree_writes_text_and_dot(tmp_path):
    ctx = TreeContext(SymbolicBartending(), ExecutionState(BARTENDING_ACTIONS), lambda a: None, lambda a: None)
    out = render_tree(build_tree(ctx), tmp_path)
    assert (tmp_path / "behavior_tree.txt").read_text().startswith("[o] Root")
    if "dot" in out:
        assert "digraph" in (tmp_path / "behavior_tree.dot").read_text()


# -- nominal execution -------------------------------------------------------------------------------


def test_nominal_oracle_finishes_in_task_order_without_anomalies():
    mon, run = _run()
    assert run.task_result == "finished" and not run.anomalies and run.frames_dropped == 0
    starts = [e["action"] for e in run.tree_log if e["event"] == "start"]
    assert starts == list(BARTENDING_ACTIONS)
    # every frame is labelled with the phase the tree was in; phases run pre -> core -> post per action
    phases = [(fl["action"], fl["phase"]) for fl in run.frame_labels if fl["action"]]
    order = []
    for p in phases:
        if not order or order[-1] != p:
            order.append(p)
    assert order == [(a, ph) for a in BARTENDING_ACTIONS for ph in ("pre", "core", "post")]


def test_one_world_tick_per_tree_tick():
    mon, run = _run()
    assert mon.world.ticks == run.ticks == run.frames_captured


# -- the 8-frame rule on synthetic streams -----------------------------------------------------------


def _pre_frames(action, first, n):
    """Predicate: the n frames of `action`'s pre phase starting at its `first`-th pre frame."""
    seen = {}

    def pred(obs, a):
        if obs.context.get("phase") != "pre" or a != action:
            return False
        k = seen.setdefault(obs.frame, len(seen))
        return first <= k < first + n

    return pred


@pytest.mark.parametrize("n,expect_anomaly", [(7, False), (8, True)])
def test_exactly_window_consecutive_mismatches_fire(n, expect_anomaly):
    _, run = _run(_corrupt(_pre_frames("pour juice into cup", 2, n)))
    fired = [(a.action, a.phase) for a in run.anomalies]
    assert fired == ([("pour juice into cup", "pre")] if expect_anomaly else [])
    if expect_anomaly:
        assert run.task_result == "idle" and "pour juice into cup" not in run.done
        # fires on the 8th mismatching frame, not before
        corrupted = [
            r["frame"]
            for r in run.results
            if r["attempt"] is not None and r["mismatches"] > 0 and r["action"] == "pour juice into cup"
        ]
        assert run.anomalies[0].frame == corrupted[7]
    else:
        assert run.task_result == "finished"


def test_window_is_configurable():
    _, run = _run(_corrupt(_pre_frames("pour juice into cup", 2, 5)), window=5)
    assert [(a.action, a.phase) for a in run.anomalies] == [("pour juice into cup", "pre")]


def test_flicker_never_accumulates():
    # every other frame of every pre and post phase mismatches: long streams, never 2 in a row
    def flicker(obs, a):
        return obs.context.get("phase") in ("pre", "post") and obs.frame % 2 == 0

    _, run = _run(_corrupt(flicker))
    assert run.anomalies == [] and run.task_result == "finished"
    assert max(r["mismatches"] for r in run.results) == 1


def test_flicker_with_wrong_class_of_either_kind():
    # alternating between the two wrong classes is still a run of mismatches
    def fn(obs, a):
        label = obs.oracle[a]
        if obs.context.get("action") == a == "pick up bottle" and obs.context.get("phase") == "pre":
            return EFFECT if obs.frame % 2 else UNSATISFIED
        return label

    _, run = _run(fn)
    # (a halted action is retried after other progress; this script corrupts every try)
    assert run.anomalies and {(x.action, x.phase) for x in run.anomalies} == {("pick up bottle", "pre")}
    assert "pick up bottle" not in run.done


def test_no_anomaly_in_core_phases():
    # the model says "unsatisfied" for the current action through every core phase; core frames are
    # evaluated here (skip_unread=False) to show the rule itself ignores them (by default they are skipped)
    _, run = _run(_corrupt(lambda obs, a: obs.context.get("phase") == "core"), skip_unread=False)
    assert run.anomalies == [] and run.task_result == "finished"
    core = [r for r in run.results if r["phase"] == "core"]
    assert core and all(r["predicted"] == "unsatisfied" and r["mismatches"] == 0 for r in core)


def test_effect_phase_mismatch_triggers_recovery_then_succeeds():
    # the first bottle grasp misses: the effect frames show the precondition; the re-grasp succeeds
    _, run = _run(triggers=[Trigger(Perturbation("offset_next_grasp"), "pick up bottle", "pre", 0)])
    assert [(x.action, x.phase) for x in run.anomalies] == [("pick up bottle", "post")]
    assert "re-grasp bottle" in run.anomalies[0].decision
    assert run.task_result == "finished_with_recovery" and run.done == list(BARTENDING_ACTIONS)
    roles = [e["role"] for e in run.tree_log if e["event"] == "start" and e["action"] == "pick up bottle"]
    assert roles == ["nominal", "re-grasp bottle"]


def test_a_persistent_effect_failure_exhausts_the_recovery_and_closes_the_action():
    # every cloth grasp misses: nominal + 2 re-grasp tries fail, the action is closed as failed
    misses = [Trigger(Perturbation("offset_next_grasp"), "pick up cloth", "pre", 0, nth=k) for k in (1, 2, 3)]
    _, run = _run(triggers=misses)
    assert [(x.action, x.phase) for x in run.anomalies] == [("pick up cloth", "post")] * 3
    assert run.failed == ["pick up cloth"] and "wipe table" not in run.done and run.task_result == "idle"


# -- scenarios and decisions -----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_symbolic_scenarios_reach_their_expected_outcome(name):
    spec = SCENARIOS[name]
    world = SymbolicBartending()
    res = run_scenario(None, spec, None, oracle=True, world=world, video=False)
    assert res.passed, res.problems


def test_pre_phase_anomaly_moves_to_next_feasible_action_by_priority():
    _, run = _run(triggers=[Trigger(Perturbation("remove_object", {"name": "bottle"}), "pick up bottle", "pre", 3)])
    assert run.halted == ["pick up bottle"]
    starts = [e["action"] for e in run.tree_log if e["event"] == "start"]
    assert starts == ["pick up bottle", "pick up cloth", "wipe table", "place cloth on table"]
    assert run.task_result == "idle"


def test_bottle_removed_after_the_cloth_chain_goes_idle():
    """When the tree took the cloth chain first (the bottle's pick-up judged infeasible on frame 0), the
    removal leaves nothing feasible: Idle is the expected next step, not the cloth pick-up already done."""
    from conditionnet.monitor.outcome import next_action_after

    spec = SCENARIOS["bottle_removed"]

    def fn(obs: Observation, action: str):
        return UNSATISFIED if action == "pick up bottle" and obs.frame == 0 else obs.oracle[action]

    _, run = _run(fn, triggers=spec.triggers)
    starts = [e["action"] for e in run.tree_log if e["event"] == "start"]
    assert starts == ["pick up cloth", "wipe table", "place cloth on table", "pick up bottle"]
    assert run.halted == ["pick up bottle"] and next_action_after(run, run.anomalies[0].tick) == "Idle"
    ok, problems, _ = check_outcome(spec, run)
    assert ok, problems
    # bottle first, the same Idle would be wrong: the cloth chain is still to do
    _, run = _run(triggers=spec.triggers)
    assert check_outcome(spec, run)[0]
    broken = dataclasses.replace(run, tree_log=[e for e in run.tree_log if e["action"] != "pick up cloth"])
    ok, problems, _ = check_outcome(spec, broken)
    assert not ok and any("expected 'pick up cloth'" in p for p in problems)


def test_drop_while_carrying_regrasps_before_anything_else():
    mon, run = _run(triggers=[Trigger(Perturbation("drop_held"), "pour juice into cup", "pre", 2)])
    starts = [e["action"] for e in run.tree_log if e["event"] == "start"]
    assert starts[:4] == ["pick up bottle", "pour juice into cup", "pick up bottle", "pour juice into cup"]
    assert run.done == list(BARTENDING_ACTIONS)
    # the redo's precondition is checked as usual: the dropped bottle may have toppled
    assert [a.repeat for a in mon.state.attempts if a.action == "pick up bottle"] == [False, False]


def test_outcome_checker_reports_false_alarms_and_wrong_results():
    _, run = _run(_corrupt(_pre_frames("place bottle on table", 0, 8)))
    ok, problems, false_alarms = check_outcome(SCENARIOS["nominal"], run)
    assert not ok and len(false_alarms) == 1 and any("unexpected" in p for p in problems)


def test_summary_markdown_has_one_line_per_scenario():
    results = [
        run_scenario(None, SCENARIOS[n], None, oracle=True, world=SymbolicBartending(), video=False)
        for n in ("nominal", "cup_missing")
    ]
    rows = [line for line in summary_markdown(results).splitlines() if line.startswith("|")]
    assert len(rows) == 2 + 2 and rows[2].startswith("| nominal |") and rows[3].startswith("| cup_missing |")


def test_events_record_the_sim_state_so_false_alarms_are_told_from_real_failures():
    # a source wrong on 8 pre frames of `place bottle on table` raises a false alarm the sim contradicts
    fake = ScriptedSource(BARTENDING_ACTIONS, _corrupt(_pre_frames("place bottle on table", 0, 8)))
    res = run_scenario(None, SCENARIOS["nominal"], None, source=fake, world=SymbolicBartending(), video=False)
    assert res.false_alarms == 1 and res.false_alarms_real == 0
    assert res.anomalies[0]["measured"] == "precondition" and res.anomalies[0]["sim_mismatch"] is False
    assert res.truth_agreement is not None and 0.5 < res.truth_agreement < 1.0
    # the oracle agrees with the sim on every checked frame, and the failure it flags is real
    res = run_scenario(None, SCENARIOS["cloth_grasp_fail"], None, oracle=True, world=SymbolicBartending(), video=False)
    assert res.passed and res.truth_agreement == 1.0
    assert res.anomalies and all(a["sim_mismatch"] for a in res.anomalies)

    # a source that never reads the sim (as the model) still gets it measured, unless that is turned off
    class Blind(ScriptedSource):
        needs_oracle = False

    for record, measured in ((True, True), (False, False)):
        world = SymbolicBartending()
        mon = Monitor(
            world,
            Blind(world.actions, lambda obs, a: PRECONDITION),
            MonitorConfig(render=False, record_truth=record, max_ticks=40),
        )
        run = mon.run()
        assert run.results and all(("measured" in r) is measured for r in run.results)

    class Unmeasurable(SymbolicBartending):  # a real robot: no oracle to compare with
        def measure(self, actions):
            return None

    res = run_scenario(
        None,
        SCENARIOS["nominal"],
        None,
        source=Blind(BARTENDING_ACTIONS, lambda obs, a: PRECONDITION),
        world=Unmeasurable(),
        video=False,
        config=MonitorConfig(render=False, max_ticks=40),
    )
    assert res.truth_agreement is None and res.false_alarms_real == 0


# -- real-time rule: newest frame, dropped frames, never blocking ------------------------------------


def test_slow_inference_drops_frames_deterministically():
    # 10 fps camera, 250 ms inference: a frame is accepted, the next two are dropped, and so on (every
    # frame submitted; with unread frames skipped the same holds per stretch of submitted frames:
    # test_monitor_skipping.py)
    mon, run = _run(latency_s=0.25, skip_unread=False)
    evaluated = [r["frame"] for r in run.results]
    assert evaluated == list(range(0, 3 * len(evaluated), 3))
    assert run.frames_dropped + len(evaluated) == run.frames_captured
    assert run.task_result == "finished" and not run.anomalies


def test_slow_inference_still_detects_and_waits_for_enough_effect_frames():
    # with every third frame evaluated, 8 evaluated effect frames need 24 ticks: the effect check waits
    mon, run = _run(latency_s=0.25, triggers=[Trigger(Perturbation("offset_next_grasp"), "pick up cloth", "pre", 0)])
    assert [(a.action, a.phase) for a in run.anomalies] == [("pick up cloth", "post")]
    assert run.task_result == "finished_with_recovery"


def test_open_pre_streak_holds_the_approach_until_the_rule_decides():
    # inference slower than the rest of the approach: 16-tick approach, every 2nd frame evaluated, the
    # cup removed at its first tick, so only ~7 mismatches fit in the approach. The robot holds at the
    # end of the approach while the streak is open, and the 8th mismatch halts it before the core motion.
    mon, run = _run(
        latency_s=0.15,
        world=SymbolicBartending(timing=SkillTiming(pre=16)),
        triggers=[Trigger(Perturbation("remove_object", {"name": "cup"}), "pour juice into cup", "pre", 0)],
    )
    assert [(a.action, a.phase) for a in run.anomalies] == [("pour juice into cup", "pre")]
    att = run.anomalies[0].attempt
    phases = [fl["phase"] for fl in run.frame_labels if fl["attempt"] == att]
    assert "core" not in phases and phases.count("pre") > 16  # held beyond the 16 approach ticks
    assert "pour juice into cup" not in run.done and run.task_result == "idle"


def test_an_effect_streak_at_the_end_of_the_approach_does_not_hold_the_robot():
    # the grasp pose can look like the action's result: the model says `effect` from the last approach
    # frame on. That is not a lost precondition, so the robot must not stand there until it fires.
    seen = {"n": 0}

    def fn(obs: Observation, action: str):
        label = obs.oracle[action]
        if action == "pick up cloth" and obs.context.get("action") == action and obs.context.get("phase") == "pre":
            seen["n"] += 1
            if seen["n"] >= 9:
                return EFFECT
        return label

    mon, run = _run(fn, world=SymbolicBartending(timing=SkillTiming(pre=12)))
    assert run.anomalies == [] and run.task_result == "finished"
    # an `unsatisfied` streak at the same place still holds and halts (the test above, the other class)
    seen["n"] = 0
    _, lost = _run(
        _corrupt(lambda obs, a: a == "pick up cloth" and obs.context.get("phase") == "pre"),
        world=SymbolicBartending(timing=SkillTiming(pre=12)),
    )
    assert [(a.action, a.phase) for a in lost.anomalies] == [("pick up cloth", "pre")]


def test_virtual_evaluator_busy_and_poll():
    src = OracleSource(["a"])
    ev = VirtualLatencyEvaluator(src, latency_s=0.25)

    def obs(f):
        return Observation(f, f, f / 10, None, {"a": 0})

    assert ev.submit(obs(0), 0.0)
    assert ev.poll(0.1) == [] and not ev.submit(obs(1), 0.1)
    assert ev.poll(0.2) == [] and not ev.submit(obs(2), 0.2)
    got = ev.poll(0.3)
    assert [r.obs.frame for r in got] == [0] and ev.submit(obs(3), 0.3)


def test_threaded_evaluator_drops_while_worker_busy():
    gate = threading.Event()

    class Blocking:
        name, actions, needs_image, needs_oracle = "blocking", ("a",), False, True

        def predict(self, obs):
            gate.wait(5)
            return np.array([[1.0, 0.0, 0.0]], dtype=np.float32)

    ticks = iter(range(1000))
    ev = ThreadedEvaluator(Blocking(), clock=lambda: float(next(ticks)))  # injected clock
    try:

        def obs(f):
            return Observation(f, f, 0.0, None, {"a": 0})

        assert ev.submit(obs(0), 0.0)
        assert ev.poll(0.0) == []  # never waits for the worker
        assert not ev.submit(obs(1), 0.0) and not ev.submit(obs(2), 0.0)  # dropped
        gate.set()
        ev._future.result(5)
        got = ev.poll(0.0)
        assert [r.obs.frame for r in got] == [0] and got[0].latency_s == 1.0  # measured on the injected clock
        assert ev.submit(obs(3), 0.0)
        ev.drain()
    finally:
        gate.set()
        ev.close()


def test_threaded_monitor_run_completes_with_a_slow_source():
    import time as _time

    class Slow(OracleSource):
        def predict(self, obs):
            _time.sleep(0.004)
            return super().predict(obs)

    world = SymbolicBartending(fps=100.0)  # paced at 10 ms per tick: a ~3 s test
    mon = Monitor(world, Slow(world.actions), MonitorConfig(render=False, threaded=True, pace=True))
    run = mon.run()
    assert run.task_result == "finished"
    assert run.frames_evaluated + run.frames_dropped + run.frames_skipped == run.frames_captured


def test_config_rejects_bad_window():
    with pytest.raises(ValueError):
        MonitorConfig(window=0)


def test_source_and_world_must_agree_on_actions():
    with pytest.raises(ValueError, match="differ"):
        Monitor(SymbolicBartending(), OracleSource(["pick up bottle"]), MonitorConfig(render=False))


# -- command line ----------------------------------------------------------------------------------


def test_cli_lists_scenarios_prints_tree_and_rejects_bad_input(tmp_path, capsys):
    from conditionnet.cli import main

    assert main(["monitor", "--list"]) == 0
    assert "push_spill" in capsys.readouterr().out
    assert main(["monitor", "--tree", "--out", str(tmp_path)]) == 0
    assert "Check effect and set flag" in capsys.readouterr().out and (tmp_path / "behavior_tree.txt").exists()
    assert main(["monitor", "--oracle", "--scenario", "nope"]) == 2
    assert "unknown" in capsys.readouterr().err
    assert main(["monitor", "--scenario", "nominal"]) == 2  # neither --run nor --oracle
    assert main(["monitor", "--run", str(tmp_path / "missing")]) == 2
    for bad in ("x", "3-", "4-2", "1,1", "-2"):
        assert main(["monitor", "--oracle", "--seed", bad]) == 2
        assert "--seed" in capsys.readouterr().err
    # the calibrated rule's options are refused, not ignored, under the window rule
    for extra in (["--alpha", "0.05"], ["--calibration", "c.json"]):
        assert main(["monitor", "--oracle", "--scenario", "nominal", *extra]) == 2
        assert f"{extra[0]} only apply with --alarm calibrated" in capsys.readouterr().err


def test_cli_seed_spec_lists_and_ranges():
    from conditionnet.scripts.monitor import _seed_list

    assert _seed_list("0") == [0]
    assert _seed_list("0-3") == [0, 1, 2, 3]
    assert _seed_list("5, 0-1,9") == [5, 0, 1, 9]


def test_monitor_core_imports_neither_torch_nor_pybullet():
    import subprocess
    import sys

    code = (
        "import sys; import conditionnet.monitor.monitor, conditionnet.monitor.bt, conditionnet.monitor.condition_sources, "
        "conditionnet.monitor.scenarios, conditionnet.monitor.simworld, conditionnet.scripts.monitor; "
        "print('torch' in sys.modules, 'pybullet' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_retry_runs_although_the_model_calls_the_failed_pre_state_unsatisfied():
    # A trained model labels the frames after a failed grasp `unsatisfied` (the dataset's post rule),
    # though the cloth lies ready to be grasped again: the re-grasp must still be tried.
    from conditionnet.datasets.format import PRECONDITION

    def model_like(obs, action):
        label = obs.oracle[action]
        in_own_pre = obs.context.get("action") == action and obs.context.get("phase") == "pre"
        if (
            action == "pick up cloth"
            and label == PRECONDITION
            and not in_own_pre
            and obs.frame > 0
            and obs.context.get("action") == "pick up cloth"
        ):
            return UNSATISFIED
        return label

    mon, run = _run(model_like, triggers=[Trigger(Perturbation("offset_next_grasp"), "pick up cloth", "pre", 0)])
    assert [(a.action, a.phase) for a in run.anomalies] == [("pick up cloth", "post")]
    attempts = [a for a in mon.state.attempts if a.action == "pick up cloth"]
    assert len(attempts) == 2 and attempts[1].role.startswith("re-grasp") and attempts[1].outcome == "success"
    assert run.task_result == "finished_with_recovery"


def test_a_retry_approach_the_model_calls_unsatisfied_throughout_is_not_halted():
    # The re-grasp's own approach frames look like the failed attempt's aftermath, which the labels call
    # `unsatisfied`: a model says so for 8+ frames (seen on the simulator). Without the repeat rule the
    # retry's pre phase raised a second anomaly and halted the action.
    from conditionnet.datasets.format import PRECONDITION

    state = {"failed": False}

    def model_like(obs, action):
        label = obs.oracle[action]
        ctx = obs.context
        if ctx.get("action") == "pick up cloth" and ctx.get("phase") == "post":
            state["failed"] = True  # from the first effect phase on
        if action == "pick up cloth" and state["failed"] and label == PRECONDITION:
            return UNSATISFIED
        return label

    mon, run = _run(model_like, triggers=[Trigger(Perturbation("offset_next_grasp"), "pick up cloth", "pre", 0)])
    assert [(a.action, a.phase) for a in run.anomalies] == [("pick up cloth", "post")]
    retry = [a for a in mon.state.attempts if a.action == "pick up cloth"][1]
    assert retry.repeat and retry.outcome == "success"
    pre = [r for r in run.results if r["attempt"] == retry.id and r["phase"] == "pre"]
    assert len(pre) >= 8 and all(r["predicted"] == "unsatisfied" and r["mismatches"] == 0 for r in pre)
    assert {r["expected"] for r in pre} == {"not effect"}
    assert run.task_result == "finished_with_recovery"


def test_repeat_filter_counts_only_effect_in_pre_and_is_unchanged_in_post():
    from conditionnet.anomaly import ConsecutiveMismatchFilter
    from conditionnet.datasets.format import PRECONDITION

    filt = ConsecutiveMismatchFilter(3, repeat=True)
    assert not any(filt.update("pre", UNSATISFIED) for _ in range(5)) and filt.count == 0
    assert [filt.update("pre", EFFECT) for _ in range(3)] == [False, False, True]
    plain = ConsecutiveMismatchFilter(3)
    assert [plain.update("pre", UNSATISFIED) for _ in range(3)] == [False, False, True]
    for f in (ConsecutiveMismatchFilter(2, repeat=True), ConsecutiveMismatchFilter(2)):
        assert [f.update("post", PRECONDITION), f.update("post", UNSATISFIED)] == [False, True]
