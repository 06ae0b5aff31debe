"""Every failure kind produces its (measured) failure label; perturbations act on the sim state."""

import numpy as np
import pytest

from conditionnet.sim import (
    BartendingScene,
    EpisodeSpec,
    Scenario,
    SceneConfig,
    SkillLibrary,
    failures,
    measure,
    run_episode,
)

FAST = SceneConfig(image_size=(48, 48))
CASES = [(action, kind) for action, kinds in failures.CATALOGUE.items() for kind, _ in kinds]


@pytest.mark.parametrize("action,kind", CASES)
def test_failure_kind_is_measured(action, kind):
    plan = failures.plan(action, kind, np.random.default_rng(7))
    seg = run_episode(EpisodeSpec("f", 11, (action,), 0, plan), FAST, render=False).segments[0]
    assert not (seg.success and seg.precondition_met), f"{action}/{kind} did not fail"
    assert seg.failure == kind
    assert seg.intended_failure == kind
    if kind in ("missing_object", "cup_missing"):
        assert not seg.precondition_met
    else:
        assert seg.precondition_met and not seg.success


def test_unplanned_outcome_is_labelled_by_what_happened():
    # a "failure" that does not physically fail: an offset too small to miss the bottle
    plan = failures.FailurePlan("grasp_miss", params={"grasp_offset": (-0.004, 0.0, 0.0)})
    seg = run_episode(EpisodeSpec("f", 2, ("pick up bottle",), 0, plan), FAST, render=False).segments[0]
    assert seg.success and seg.failure == "none" and seg.intended_failure == "grasp_miss"


def _run(skill, scene, per_tick=None):
    for phase in ("pre", "core"):
        while not skill.motion(phase).step():
            if per_tick:
                per_tick(phase, skill.motion(phase).ticks)
    for _ in range(skill.effect_ticks):
        skill.hold()


def test_push_during_pour_spills():
    with BartendingScene(FAST, seed=4, scenario=Scenario(stage=1)) as scene:
        skill = SkillLibrary().create("pour juice into cup", scene)

        def push(phase, tick):
            if phase == "core" and tick == 8:
                scene.push_arm((0.0, 0.0, 0.0), 1)  # a zero push is harmless
                scene.push_arm((40.0, 0.0, 0.0), 10)

        _run(skill, scene, push)
        js = measure.juice_stats(scene)
        assert js.on_table > 0.1 * js.total
        assert not measure.effect(scene, "pour juice into cup")
        assert measure.diagnose(scene, "pour juice into cup", True) == "pushed"


def test_pour_push_comes_at_varied_times_and_a_late_push_still_spills():
    plans = [failures.plan("pour juice into cup", "pushed", np.random.default_rng(s)) for s in range(40)]
    ticks = {p.perturbations[0].tick for p in plans}
    assert all(p.perturbations[0].phase == "core" for p in plans)
    assert min(ticks) <= 4 and max(ticks) >= 11 and len(ticks) >= 6  # early (cup near empty) to late
    # the latest push the plan can draw: most juice is already in the cup, yet >10% lands on the table
    with BartendingScene(FAST, seed=4, scenario=Scenario(stage=1)) as scene:
        skill = SkillLibrary().create("pour juice into cup", scene)

        def push(phase, tick):
            if phase == "core" and tick == 11:
                scene.push_arm((0.0, 40.0, 0.0), 10)

        _run(skill, scene, push)
        js = measure.juice_stats(scene)
        assert js.in_cup > js.total / 2 and js.on_table > 0.1 * js.total
        assert measure.diagnose(scene, "pour juice into cup", True) == "pushed"


def test_remove_cup_mid_episode_breaks_precondition():
    with BartendingScene(FAST, seed=1, scenario=Scenario(stage=1)) as scene:
        assert measure.precondition(scene, "pour juice into cup")
        assert scene.remove_cup() and not scene.has("cup")
        assert not measure.precondition(scene, "pour juice into cup")
        assert scene.remove_cup() is False


def test_knocked_over_full_bottle_spills_juice():
    with BartendingScene(FAST, seed=0) as scene:
        assert scene.knock_over("bottle", direction=(0.0, -1.0, 0.0))
        for _ in range(20):
            scene.tick()
        assert measure.toppled(scene, "bottle")
        assert not measure.precondition(scene, "pick up bottle")
        assert measure.juice_stats(scene).on_table > 0


def test_wiping_removes_dirt_and_missed_strokes_leave_it():
    lib = SkillLibrary()
    with BartendingScene(FAST, seed=3, scenario=Scenario(stage=4, num_dirt=3)) as scene:
        assert measure.dirt_left(scene) == 3
        _run(lib.create("wipe table", scene, wipe_offset=(0.09, 0.0)), scene)
        assert measure.dirt_left(scene) > 0
        _run(lib.create("wipe table", scene), scene)  # wipe again, on target
        assert measure.dirt_left(scene) == 0 and measure.effect(scene, "wipe table")
