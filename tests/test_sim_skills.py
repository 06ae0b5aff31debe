"""Skills: nominal success over seeds (measured), steppable/cancellable motions, re-execution."""

import numpy as np
import pytest

from conditionnet.sim import (
    TASK,
    BartendingScene,
    EpisodeSpec,
    Scenario,
    SceneConfig,
    SkillLibrary,
    measure,
    run_episode,
)

FAST = SceneConfig(image_size=(48, 48))


@pytest.mark.parametrize("action", TASK)
def test_each_skill_succeeds_nominally(action):
    # plus seed 4 in test_sim_generate's full-task test and seeds 3-8 in the slow test below
    for seed in (0, 1):
        seg = run_episode(EpisodeSpec("t", seed, (action,)), FAST, render=False).segments[0]
        assert seg.precondition_met, (action, seed)
        assert seg.success, (action, seed, seg.failure)
        assert seg.failure == "none"
        # learnable phase lengths (the monitor's 8-frame filter needs >= 8)
        assert seg.pre[1] - seg.pre[0] >= 8 and seg.post[1] - seg.post[0] >= 8
        assert seg.pre[1] == seg.core[0] and seg.core[1] == seg.post[0]


@pytest.mark.slow
@pytest.mark.parametrize("action", TASK)
def test_each_skill_succeeds_over_more_seeds(action):
    for seed in range(3, 9):
        seg = run_episode(EpisodeSpec("t", seed, (action,)), FAST, render=False).segments[0]
        assert seg.success and seg.precondition_met, (action, seed, seg.failure)


def test_motion_steps_one_tick_and_cancels():
    with BartendingScene(FAST, seed=3) as scene:
        skill = SkillLibrary().create("pick up bottle", scene)
        assert skill.phases == ("pre", "core", "post")
        t0 = scene.state.tick
        assert skill.pre.step() is False
        assert scene.state.tick == t0 + 1
        total = skill.pre.total_ticks()
        while not skill.pre.step():
            pass
        assert skill.pre.ticks == total == scene.state.tick - t0
        core = skill.core
        core.step()
        core.cancel()
        assert core.done and core.cancelled and core.step() is True
        assert scene.held is None  # cancelled before the fingers closed
        # the hand holds where it was when cancelled
        before = scene.ee_pose()[0]
        scene.tick()
        assert np.linalg.norm(scene.ee_pose()[0] - before) < 0.01


def _execute(skill, scene):
    for phase in ("pre", "core"):
        while not skill.motion(phase).step():
            pass
    for _ in range(skill.effect_ticks):
        skill.hold()


def test_reexecution_after_grasp_miss_and_drop():
    lib = SkillLibrary()
    with BartendingScene(FAST, seed=5) as scene:
        scene.offset_next_grasp((-0.06, 0.0, 0.0))
        _execute(lib.create("pick up bottle", scene), scene)
        assert not measure.effect(scene, "pick up bottle")
        assert measure.precondition(scene, "pick up bottle")  # still standing there: retry is possible
        _execute(lib.create("pick up bottle", scene), scene)  # plans from the current world
        assert measure.effect(scene, "pick up bottle")
        scene.drop_held()
        for _ in range(15):
            scene.tick()
        assert scene.held is None and not measure.effect(scene, "pick up bottle")


def test_stage_scenarios_start_in_the_precondition():
    for stage, action in enumerate(TASK):
        with BartendingScene(FAST, seed=stage, scenario=Scenario(stage=stage)) as scene:
            assert measure.precondition(scene, action), action
            assert not measure.effect(scene, action), action
        if stage > 0:  # ... which is the effect of the previous action
            with BartendingScene(FAST, seed=stage, scenario=Scenario(stage=stage)) as scene:
                assert measure.effect(scene, TASK[stage - 1]), TASK[stage - 1]


def test_render_shapes_and_unknown_action():
    with BartendingScene(SceneConfig(image_size=(40, 56)), seed=0) as scene:
        frames = scene.render()
        assert set(frames) == {"front", "side"}
        assert frames["front"].shape == (40, 56, 3) and frames["front"].dtype == np.uint8
        assert frames["front"].std() > 5  # not a blank image
        with pytest.raises(ValueError, match="unknown action"):
            SkillLibrary().create("juggle bottle", scene)


def test_clear_of_bottle_only_when_the_hand_is_over_it():
    from conditionnet.sim import poses

    with BartendingScene(FAST, seed=2) as scene:
        assert poses.clear_of_bottle(scene, scene.ee_pose()) == []  # the start pose: a nominal approach
        grasp, quat = poses.bottle_side_grasp(scene)
        top = scene.bottle_mouth()[0][2]
        over = (grasp + np.array([0.03, 0.0, 0.15]), quat)  # where a slipped bottle leaves the hand
        up, back = poses.clear_of_bottle(scene, over)
        assert up[0][2] > top and back[0][2] > top  # never lower than the bottle's top ...
        assert back[0][0] < grasp[0] - 0.05  # ... until behind it, over the pre-grasp pose
        assert poses.clear_of_bottle(scene, (grasp + np.array([0.0, 0.0, 0.3]), quat)) == []  # well above
