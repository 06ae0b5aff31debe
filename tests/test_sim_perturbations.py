"""One perturbation type for the simulator and the monitor: kinds, parameters, scheduling, both worlds."""

import subprocess
import sys

import numpy as np
import pytest

from conditionnet.datasets.format import UNSATISFIED
from conditionnet.monitor import world as monitor_world
from conditionnet.monitor.world import SymbolicBartending
from conditionnet.sim import BartendingScene, Scenario, SceneConfig, failures
from conditionnet.sim.perturbations import PERTURBATIONS, Perturbation


def test_kinds_are_the_scenes_methods_and_the_monitor_uses_the_same_type():
    assert monitor_world.Perturbation is Perturbation
    assert all(callable(getattr(BartendingScene, kind)) for kind in PERTURBATIONS)


@pytest.mark.parametrize(
    "kind,params,message",
    [
        ("grasp_miss", {}, "unknown perturbation"),
        ("remove_object", {}, "missing ['name']"),
        ("push_arm", {"strength": 3}, "unknown ['strength']"),
    ],
)
def test_bad_perturbations_are_refused_when_made(kind, params, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Perturbation(kind, params)


def test_arguments_fill_in_the_defaults():
    assert Perturbation("push_arm", {"ticks": 4}).arguments() == {"force": (0.0, 40.0, 0.0), "ticks": 4}
    assert Perturbation("knock_over", {"name": "cup"}).arguments() == {"name": "cup", "direction": None}
    with pytest.raises(ValueError, match="missing \\['name'\\]"):
        Perturbation("knock_over")  # every task has other objects: the one to topple is always named


def test_scheduled_perturbations_keep_the_stored_episode_keys():
    # episode.json stores plans under these keys; resuming a dataset compares them to the new plan
    plan = failures.plan("pour juice into cup", "pushed", np.random.default_rng(0))
    (entry,) = plan.to_json()["perturbations"]
    assert set(entry) == {"phase", "tick", "method", "kwargs"}
    assert entry["method"] == "push_arm" and set(entry["kwargs"]) == {"force", "ticks"}
    assert plan.perturbations[0].perturbation.kind == "push_arm"


def test_perturbations_apply_to_the_scene_through_its_methods():
    with BartendingScene(SceneConfig(image_size=(32, 32)), seed=1, scenario=Scenario(stage=1)) as scene:
        Perturbation("remove_object", {"name": "cup"}).apply(scene)
        Perturbation("push_arm").apply(scene)
        Perturbation("offset_next_grasp").apply(scene)
        assert not scene.has("cup")
        assert np.allclose(scene.push_displacement(), np.array([0.0, 40.0, 0.0]) / 500.0)
        assert np.allclose(scene.take_grasp_offset(), (0.0, 0.0, 0.05))
        Perturbation("drop_held").apply(scene)
        assert scene.held is None
        texts = [text for _, text in scene.state.events]
        assert texts[0] == "removed cup" and texts[-1] == "dropped bottle"


SYMBOLIC = [
    (Perturbation("remove_object", {"name": "bottle"}), "bottle", "missing"),
    (Perturbation("remove_object", {"name": "cup"}), "cup", False),
    (Perturbation("remove_object", {"name": "cloth"}), "cloth", "missing"),
    (Perturbation("push_arm"), "push_armed", True),
    (Perturbation("offset_next_grasp"), "grasp_miss_armed", True),
    (Perturbation("knock_over", {"name": "bottle"}), "bottle", "fallen"),
]


@pytest.mark.parametrize("perturbation,fact,value", SYMBOLIC)
def test_symbolic_world_understands_every_kind(perturbation, fact, value):
    world = SymbolicBartending()
    world.apply(perturbation)
    assert getattr(world.state, fact) == value
    assert {p.kind for p, _, _ in SYMBOLIC} | {"drop_held"} == set(PERTURBATIONS)


def test_symbolic_drop_and_knocked_over_bottle():
    world = SymbolicBartending()
    world.state.bottle = "held"
    world.apply(Perturbation("drop_held"))
    assert world.state.bottle == "table"
    world.apply(Perturbation("knock_over", {"name": "bottle"}))
    assert world.state.spill and world.state.juice == "spilled"
    assert world.measure(["pick up bottle"]) == {"pick up bottle": UNSATISFIED}


def test_perturbations_module_imports_without_pybullet_torch_or_the_monitor():
    code = (
        "import sys, conditionnet.sim.perturbations\n"
        "bad = [m for m in ('torch', 'pybullet', 'conditionnet.monitor') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
