"""The tabletop suite's simulator: its suite file, every skill's nominal success and measured failures,
generated datasets, and the oracle monitor's scenarios (one per skill family at least)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from conditionnet.datasets import Dataset  # noqa: E402
from conditionnet.datasets.validate import validate_dataset  # noqa: E402
from conditionnet.sim import EpisodeSpec, SceneConfig, run_episode  # noqa: E402
from conditionnet.sim.generate import GenerateConfig, config_from_preset, generate, plan_episode  # noqa: E402
from conditionnet.sim.simulators import get_simulator  # noqa: E402
from conditionnet.sim.tabletop import TASK, TabletopScenario, TabletopScene, failures, measure  # noqa: E402
from conditionnet.suites import load_suite  # noqa: E402

SMALL = SceneConfig(image_size=(32, 32))


def _run(action: str, kind: str = "none", seed: int = 1):
    plan = failures.plan(action, kind, np.random.default_rng(seed))
    spec = EpisodeSpec("t", seed, (action,), None if kind == "none" else 0, plan)
    return run_episode(spec, SMALL, render=False, simulator="tabletop")


def test_suite_file_matches_the_simulator_and_its_bank_covers_every_action():
    import yaml

    from conditionnet.sim.tabletop.skills import parse_action
    from conditionnet.text.paraphrases import bundled_bank_path, load_paraphrase_bank
    from conditionnet.text.starter import check_covers

    suite = load_suite("tabletop")
    assert suite.simulator == "tabletop" and suite.task == TASK == get_simulator("tabletop").task
    assert not set(suite.action_texts) & set(load_suite("bartending").action_texts)
    for action in suite.actions:
        assert parse_action(action.text) == (action.verb, action.objects)
    bank = load_paraphrase_bank("tabletop")
    assert bank is not None and bank.name == "tabletop"
    check_covers(yaml.safe_load(bundled_bank_path("tabletop").read_text()), suite.actions)
    assert set(suite.objects) <= set(bank.objects)


@pytest.mark.parametrize("action", TASK)
def test_each_skill_succeeds_nominally(action):
    seg = _run(action).segments[0]
    assert seg.precondition_met and seg.success and seg.failure == "none"


@pytest.mark.parametrize(("action", "kind"), failures.TASK_FAILURES)
def test_each_failure_kind_is_measured_as_that_failure(action, kind):
    result = _run(action, kind)
    seg = result.segments[0]
    assert not (seg.success and seg.precondition_met), f"{action} {kind}: planned failure did not fail"
    assert seg.failure == kind, f"{action} {kind}: measured {seg.failure}"
    assert seg.intended_failure == kind
    # every frame records every task action's measured condition
    assert set(result.conditions) == set(TASK)
    assert all(len(v) == result.num_frames for v in result.conditions.values())


def test_failures_are_measured_from_the_world_not_the_plan():
    # a cup laid on its side after a nominal place is no longer placed: the labels follow the world
    from conditionnet.sim.geometry import quat_from_axis_angle

    with TabletopScene(SMALL, seed=2, scenario=TabletopScenario(stage=3)) as scene:
        assert measure.condition(scene, "place cup on table") == "effect"
        pos, _ = scene.pose("cup")
        scene.place("cup", pos + np.array([0.0, 0.0, 0.04]), quat_from_axis_angle([1, 0, 0], np.pi / 2))
        for _ in range(15):
            scene.tick()
        assert measure.condition(scene, "place cup on table") == "unsatisfied"
        assert measure.diagnose(scene, "place cup on table", True) == "topple"
        # a block moved off its push line is not pushable any more, nor on the mark
        pos, quat = scene.pose("block")
        scene.place("block", pos + np.array([0.0, 0.08, 0.0]), quat)
        assert measure.condition(scene, "push block to mark") == "unsatisfied"


def test_every_stage_starts_in_its_nominal_world():
    for stage, action in enumerate(TASK):
        with TabletopScene(SMALL, seed=4, scenario=TabletopScenario(stage=stage)) as scene:
            assert measure.condition(scene, action) == "precondition", action
            if stage:
                assert measure.condition(scene, TASK[stage - 1]) == "effect", TASK[stage - 1]


def test_plans_are_balanced_over_the_tabletop_actions(tmp_path):
    cfg = GenerateConfig(out=tmp_path, episodes=80, seed=0, suite="tabletop")
    plans = [plan_episode(cfg, i) for i in range(cfg.episodes)]
    assert [p.actions[0] for p in plans[: len(TASK)]] == list(TASK)
    assert plans[0].episode_id.startswith("tabletop-act-s0-")
    assert {p.plan.kind for p in plans} > {"none", "stopped_short"}
    whole = plan_episode(cfg, 0, whole_task=True)
    assert sorted(whole.actions) == sorted(TASK)
    assert config_from_preset("quick", out=tmp_path, suite="tabletop").episodes == 40
    assert config_from_preset("quick", out=tmp_path).episodes == 36  # bartending's own


def test_generate_writes_a_valid_tabletop_dataset(tmp_path):
    out = tmp_path / "ds"
    cfg = GenerateConfig(
        out=out, episodes=2, seed=3, workers=1, suite="tabletop", progress=False, preview=False, scene=SMALL
    )
    report = generate(cfg)
    assert report.written == 2 and not report.errors
    assert validate_dataset(out) == []
    assert json.loads((out / "dataset.json").read_text())["suite"] == "tabletop"
    ds = Dataset(out)
    meta = ds.meta(ds.episode_ids[0])
    assert meta.segments[0].action == TASK[0] and set(meta.conditions) == set(TASK)
    assert {"balls", "objects", "layout"} <= set(meta.extra)
    assert ds.read_frames(ds.episode_ids[0], "side", [0])[0].shape == (32, 32, 3)


def _scenario(name: str, seed: int = 0):
    from conditionnet.monitor.runner import run_scenario
    from conditionnet.monitor.simworld import SimWorld

    suite = load_suite("tabletop")
    world = SimWorld(seed=seed, suite=suite)
    try:
        return run_scenario(None, name, None, oracle=True, seed=seed, video=False, world=world, suite=suite)
    finally:
        world.close()


# one scenario per skill family: pour, place, push, put in, put on (and a pick-up, and a pre-phase halt)
FAMILIES = {
    "pour_push_spill": "pour",
    "cup_drop_carrying": "place",
    "push_held_back": "push",
    "cube_beside_box": "put in",
    "stack_topples": "put on",
    "cube_grasp_fail": "pick up",
    "block_removed": "push (halt)",
}
FAST = ("push_held_back", "stack_topples")


@pytest.mark.parametrize("name", FAST)
def test_oracle_monitor_recovers_a_push_and_a_stack(name):
    res = _scenario(name)
    assert res.passed, res.problems
    assert res.false_alarms == 0 and res.anomaly_frame >= res.perturbation_frame


@pytest.mark.slow
@pytest.mark.parametrize("name", ["nominal", *[n for n in FAMILIES if n not in FAST]])
def test_oracle_monitor_passes_every_tabletop_scenario(name):
    res = _scenario(name)
    assert res.passed, res.problems
    assert res.false_alarms == 0


def test_the_suite_names_a_scenario_for_every_skill_family():
    from conditionnet.monitor.scenarios import suite_scenarios

    scenarios = suite_scenarios(load_suite("tabletop"))
    assert set(FAMILIES) | {"nominal"} == set(scenarios)
    for name in FAMILIES:
        assert scenarios[name].expected.anomalies, name


def test_monitor_cli_runs_a_tabletop_scenario_with_the_oracle(tmp_path):
    import json

    from conditionnet.cli import main

    out = tmp_path / "mon"
    args = ["monitor", "--oracle", "--suite", "tabletop", "--scenario", "block_removed", "--seed", "0"]
    assert main([*args, "--no-video", "--out", str(out)]) == 0
    summary = json.loads(next(out.rglob("summary.json")).read_text())
    runs = summary if isinstance(summary, list) else summary.get("runs", [summary])
    assert [r["passed"] for r in runs] == [True]
