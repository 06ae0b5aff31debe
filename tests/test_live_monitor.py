"""LiveMonitor: the streak rule on frames from outside the simulator, skill callbacks, feasible actions."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conditionnet.anomaly import segment_anomaly
from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.monitor import LiveMonitor
from conditionnet.monitor.condition_sources import OracleSource, one_hot
from conditionnet.monitor.monitor import Monitor, MonitorConfig, Trigger
from conditionnet.monitor.world import Perturbation, SymbolicBartending

TASK = ("pick up bottle", "pour juice into cup", "place bottle on table")


def probs(**labels) -> np.ndarray:
    """(A, 3) one-hot rows; actions not named are `unsatisfied`."""
    names = {a.replace(" ", "_"): a for a in TASK}
    row = {a: UNSATISFIED for a in TASK}
    row.update({names[k]: v for k, v in labels.items()})
    return one_hot([row[a] for a in TASK], confidence=0.9)


def test_eight_mismatching_pre_frames_fire_once_with_the_frame_and_confidence():
    live = LiveMonitor(TASK)
    fired = []
    for f in range(12):
        ev = live.observe(probs(pick_up_bottle=UNSATISFIED), "pick up bottle", "pre", frame=f)
        fired += list(ev.anomalies)
        assert ev.expected == "precondition" and ev.mismatches == f + 1
    assert len(fired) == 1
    a = fired[0]
    assert (a.action, a.phase, a.kind, a.frame, a.rule, a.streak) == (
        "pick up bottle",
        "pre",
        "precondition violated",
        7,
        "consecutive",
        8,
    )
    assert a.confidence == pytest.approx(0.95, abs=1e-3)  # P(not precondition) = 0.9 + 0.05
    assert "pick up bottle" in live.blocked


def test_a_matching_frame_breaks_the_streak_and_core_is_not_checked():
    live = LiveMonitor(TASK)
    stream = [UNSATISFIED] * 7 + [PRECONDITION] + [UNSATISFIED] * 7
    for f, label in enumerate(stream):
        assert not live.observe(probs(pick_up_bottle=label), "pick up bottle", "pre", frame=f).anomalies
    for f in range(20):  # core: suspended whatever the model says
        ev = live.observe(probs(pick_up_bottle=UNSATISFIED), "pick up bottle", "core", frame=15 + f)
        assert not ev.anomalies and ev.expected is None and ev.mismatches == 0


def test_callbacks_effect_failure_then_a_retry_counts_only_effect_frames_in_pre():
    live = LiveMonitor(TASK)
    first = live.skill_started("pick up bottle")
    live.phase_changed("pre")
    live.observe(probs(pick_up_bottle=PRECONDITION))
    live.phase_changed("post")
    events = [live.observe(probs(pick_up_bottle=UNSATISFIED)) for _ in range(8)]
    assert [a.kind for a in events[-1].anomalies] == ["effect failed"]
    live.skill_finished()
    assert "pick up bottle" not in live.done and "pick up bottle" in live.effect_failed
    retry = live.skill_started("pick up bottle")
    assert retry != first
    # the labels call the aftermath of a failed attempt `unsatisfied`: no reason to stop the retry
    assert not any(live.observe(probs(pick_up_bottle=UNSATISFIED)).anomalies for _ in range(10))
    ev = live.observe(probs(pick_up_bottle=EFFECT))
    assert ev.expected == "not effect" and ev.mismatches == 1


def test_a_phase_shorter_than_the_window_is_anomalous_when_every_frame_mismatched():
    live = LiveMonitor(TASK)
    live.skill_started("pick up bottle")
    live.phase_changed("post")
    for _ in range(3):
        assert not live.observe(probs(pick_up_bottle=UNSATISFIED)).anomalies
    ended = live.skill_finished()
    assert ended is not None and ended.rule == "short-phase" and ended.kind == "effect failed" and ended.streak == 3
    # the same with a known phase length (a recording) fires on the frame itself, as evaluation does
    live = LiveMonitor(TASK)
    evs = [
        live.observe(probs(pick_up_bottle=UNSATISFIED), "pick up bottle", "post", f, phase_length=3) for f in range(3)
    ]
    assert [len(e.anomalies) for e in evs] == [0, 0, 1] and evs[2].anomalies[0].rule == "short-phase"


def test_feasible_actions_by_priority_blocking_and_a_lost_effect():
    live = LiveMonitor(TASK)
    ev = live.observe(probs(pick_up_bottle=PRECONDITION, place_bottle_on_table=PRECONDITION))
    assert ev.feasible == ("pick up bottle", "place bottle on table") and ev.action is None
    live.skill_started("pick up bottle")
    live.phase_changed("post")
    for _ in range(8):
        live.observe(probs(pick_up_bottle=EFFECT, pour_juice_into_cup=PRECONDITION))
    live.skill_finished()
    assert live.done == {"pick up bottle"}
    # the bottle is dropped on the way to the cup: pour's precondition is lost, the pick-up's pre-state is back
    anomalies = []
    for _ in range(8):
        anomalies += live.observe(probs(pick_up_bottle=PRECONDITION), "pour juice into cup", "pre").anomalies
    assert [(a.kind, a.redo) for a in anomalies] == [("precondition violated", ("pick up bottle",))]
    live.skill_finished(success=False)
    ev = live.observe(probs(pick_up_bottle=PRECONDITION, pour_juice_into_cup=PRECONDITION))
    assert ev.feasible == ("pick up bottle",)  # pour is blocked until something succeeds
    live.observe(probs(pick_up_bottle=EFFECT), "pick up bottle", "post")
    live.skill_finished(success=True)
    assert live.observe(probs(pour_juice_into_cup=PRECONDITION)).feasible == ("pour juice into cup",)


def test_known_phase_lengths_give_the_evaluations_segment_verdict():
    rng = np.random.default_rng(0)
    for trial in range(200):
        n_pre, n_core, n_post = (int(x) for x in rng.integers(1, 14, 3))
        labels = rng.choice([PRECONDITION, EFFECT, UNSATISFIED], n_pre + n_core + n_post, p=[0.3, 0.3, 0.4])
        labels[: n_pre if trial % 3 == 0 else 0] = UNSATISFIED  # some clear pre-phase anomalies
        pre, core, post = (0, n_pre), (n_pre, n_pre + n_core), (n_pre + n_core, n_pre + n_core + n_post)
        want = segment_anomaly(list(labels), pre, post, core)
        live = LiveMonitor(TASK)
        got = []
        for phase, (s, e) in (("pre", pre), ("core", core), ("post", post)):
            for f in range(s, e):
                ev = live.observe(probs(pick_up_bottle=int(labels[f])), "pick up bottle", phase, f, phase_length=e - s)
                got += list(ev.anomalies)
        first = got[0] if got else None
        assert (first is not None) == want.anomalous
        if first is not None:
            assert (first.phase, first.frame) == (want.phase, want.frame)


class FakePredictor:
    def __init__(self):
        self.calls = []

    def predict(self, images, actions):
        self.calls.append(([np.asarray(i).shape for i in images], list(actions)))
        out = np.zeros((len(images), len(actions), 3), np.float32)
        out[..., PRECONDITION] = 1.0
        return out


def test_step_runs_the_model_on_any_size_and_rejects_wrong_frames():
    fake = FakePredictor()
    seen = []
    live = LiveMonitor(TASK, fake, on_event=seen.append)
    ev = live.step(np.zeros((48, 80, 3), np.uint8), "pick up bottle", "pre")
    assert fake.calls == [([(48, 80, 3)], list(TASK))] and ev.latency_ms is not None and seen == [ev]
    assert ev.predicted["pour juice into cup"] == "precondition" and ev.to_dict()["probs"]["pick up bottle"][0] == 1.0
    with pytest.raises(ValueError, match="uint8"):
        live.step(np.zeros((8, 8, 3), np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        live.step(np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="pre, core, post"):
        live.step(np.zeros((8, 8, 3), np.uint8), "pick up bottle", "approach")
    with pytest.raises(ValueError, match="not a task action"):
        live.step(np.zeros((8, 8, 3), np.uint8), "fly", "pre")
    with pytest.raises(ValueError, match="no model"):
        LiveMonitor(TASK).step(np.zeros((8, 8, 3), np.uint8))


def test_live_monitor_imports_neither_torch_nor_pybullet():
    code = (
        "import sys, conditionnet.monitor.live, conditionnet.monitor;"
        "bad = [m for m in ('torch', 'pybullet') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_sim_monitor_judges_frames_with_a_live_monitor():
    world = SymbolicBartending()
    trig = Trigger(Perturbation("remove_object", {"name": "bottle"}), "pick up bottle", "pre", offset=2)
    mon = Monitor(world, OracleSource(world.actions), MonitorConfig(render=False), triggers=[trig])
    run = mon.run()
    assert isinstance(mon.live, LiveMonitor)
    assert [(a.action, a.phase, a.frame) for a in run.anomalies] == [
        (a.action, a.phase, a.frame) for a in mon.live.anomalies
    ]
    assert run.anomalies and run.anomalies[0].phase == "pre"


# -- the control-loop example of docs/monitoring.md, on a stand-in robot ---------------------------------


def _doc_example() -> dict:
    from pathlib import Path

    text = (Path(__file__).parent.parent / "docs" / "monitoring.md").read_text()
    block = text.split("Wiring it into a control loop", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert len(block.splitlines()) <= 40
    code = block.replace("from conditionnet.prediction import Predictor\n", "")
    code = code.split("\nlive = LiveMonitor(", 1)[0]  # the last lines load a real run
    namespace: dict = {}
    exec(compile(code, "docs/monitoring.md", "exec"), namespace)
    return namespace


class StandInWorld:
    """The task's progress as a number; the 'model' reads it instead of pixels."""

    def __init__(self, actions, cup_goes_missing=False, first_grasp_fails=False):
        self.actions, self.stage = tuple(actions), 0
        self.cup_goes_missing, self.first_grasp_fails = cup_goes_missing, first_grasp_fails
        self.cup_missing, self.recovered = False, []

    def label(self, i: int) -> int:
        if i < self.stage:
            return EFFECT
        if i == self.stage and not (self.cup_missing and self.actions[i].startswith("pour")):
            return PRECONDITION
        return UNSATISFIED

    def predict(self, images, actions):
        return np.stack([one_hot([self.label(self.actions.index(a)) for a in actions], 0.9) for _ in images])

    def read(self):
        return np.zeros((24, 32, 3), np.uint8)

    def start(self, action):
        if action.startswith("pour") and self.cup_goes_missing:
            self.cup_missing = True
        fails = self.first_grasp_fails and action.startswith("pick")
        self.first_grasp_fails = self.first_grasp_fails and not fails
        return StandInSkill(self, self.actions.index(action), fails)

    def recover(self, action):
        self.recovered.append(action)
        self.stage = self.actions.index(action) + 1
        return True


class StandInSkill:
    PLAN = ["pre"] * 10 + ["core"] * 3 + ["post"] * 10

    def __init__(self, world, index, fails):
        self.world, self.index, self.fails, self.t = world, index, fails, 0

    @property
    def phase(self):
        return self.PLAN[self.t] if self.t < len(self.PLAN) else "done"

    def step(self):
        self.t += 1
        if self.phase == "post" and not self.fails:
            self.world.stage = max(self.world.stage, self.index + 1)

    def cancel(self):
        self.t = len(self.PLAN)


@pytest.mark.parametrize(
    "case, expected",
    [
        ({}, "finished"),
        ({"first_grasp_fails": True}, "finished"),
        ({"cup_goes_missing": True}, "idle"),
    ],
)
def test_the_documented_control_loop_runs_a_task(case, expected):
    ns = _doc_example()
    world = StandInWorld(ns["TASK"], **case)
    live = ns["LiveMonitor"](ns["TASK"], world)
    result = ns["control_loop"](world, world, live)
    assert result.startswith(expected)
    kinds = [(a.action, a.kind) for a in live.anomalies]
    if case.get("first_grasp_fails"):
        assert kinds == [("pick up bottle", "effect failed")] and world.recovered == ["pick up bottle"]
    elif case.get("cup_goes_missing"):
        assert kinds == [("pour juice into cup", "precondition violated")] and live.done == {"pick up bottle"}
    else:
        assert kinds == [] and live.done == set(ns["TASK"])


def test_calibrated_windows_per_action_and_phase_replace_the_uniform_window():
    live = LiveMonitor(TASK, windows={"pick up bottle": {"pre": 3, "post": 12}})
    assert live.window_for("pick up bottle", "pre") == 3 and live.window_for("pour juice into cup", "pre") == 8
    fired = []
    for f in range(5):
        fired += live.observe(probs(pick_up_bottle=UNSATISFIED), "pick up bottle", "pre", frame=f).anomalies
    assert [(a.phase, a.frame, a.streak) for a in fired] == [("pre", 2, 3)]
    fired = []
    for f in range(10):  # 10 mismatching post frames: under this action's post window of 12
        fired += live.observe(probs(pick_up_bottle=UNSATISFIED), "pick up bottle", "post", frame=10 + f).anomalies
    assert fired == []
    with pytest.raises(ValueError, match="windows"):
        LiveMonitor(TASK, windows={"pick up bottle": {"pre": 0}})
