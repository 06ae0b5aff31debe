"""The tabletop suite's simulator: the five manipulation skills of the FAILURE dataset on the bartending
table (place, pour, push, put in, put on), with their pick-ups, measured labels and failure injection.

Like `conditionnet.sim`, importing it needs neither torch nor pybullet. The generator, the episode runner
and the monitor reach it through `conditionnet.sim.simulators.get_simulator("tabletop")`.

    from conditionnet.sim.tabletop import TabletopScene, TabletopSkillLibrary, measure
    with TabletopScene(seed=0) as scene:
        skill = TabletopSkillLibrary().create("push block to mark", scene)
        ...
        measure.effect(scene, "push block to mark")
"""

from __future__ import annotations

from typing import Any

from . import failures, measure
from .config import CHAINS, SCENE_OBJECTS, TASK, TASK_ORDERS, TabletopScenario
from .scene import TabletopScene
from .skills import TabletopParams, TabletopSkillLibrary


def episode_info(scene) -> dict[str, Any]:
    """What a tabletop episode's `extra` records of its final world."""
    b = measure.ball_stats(scene)
    return {
        "balls": {"in_cup": b.in_cup, "in_bowl": b.in_bowl, "outside": b.outside, "total": b.total},
        "objects": {name: [round(float(v), 4) for v in scene.pose(name)[0]] for name in sorted(scene.bodies)},
        "renderer": scene.renderer_name,
        "layout": {k: [round(float(v), 4) for v in val] for k, val in scene.layout.items()},
        "colours": {k: [round(float(v), 3) for v in val] for k, val in scene.colours.items()},
    }


def simulator():
    """The tabletop entry of `conditionnet.sim.simulators`."""
    from ..simulators import Simulator

    return Simulator(
        "tabletop",
        TASK,
        TASK_ORDERS,
        SCENE_OBJECTS,
        failures,
        measure,
        TabletopScene,
        TabletopSkillLibrary,
        TabletopParams,
        TabletopScenario,
        episode_info,
    )


__all__ = [
    "CHAINS",
    "SCENE_OBJECTS",
    "TASK",
    "TASK_ORDERS",
    "TabletopParams",
    "TabletopScenario",
    "TabletopScene",
    "TabletopSkillLibrary",
    "episode_info",
    "failures",
    "measure",
    "simulator",
]
