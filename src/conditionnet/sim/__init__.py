"""Simulated robot tasks (PyBullet, headless): scene, skills, failures, measured labels, generator.

The bartending task is this package's own modules; the tabletop suite's is `conditionnet.sim.tabletop`, and
`conditionnet.sim.simulators.get_simulator(name)` gives either by the name a suite's `simulator` key holds.

Importing this package needs neither torch nor pybullet; pybullet is imported when a scene is created.

    from conditionnet.sim import BartendingScene, SkillLibrary, measure
    with BartendingScene(seed=0) as scene:
        skill = SkillLibrary().create("pick up bottle", scene)
        while not skill.pre.step():
            frames = scene.render()
        ...
        measure.effect(scene, "pick up bottle")

See docs/sim_api.md for the interface and docs/simulation.md for the data generator.
"""

from __future__ import annotations

from . import failures, measure
from .config import NUM_STAGES, SCENE_OBJECTS, SIMULATOR_VERSION, Randomization, Scenario, SceneConfig
from .episode import TASK, EpisodeResult, EpisodeSpec, SegmentRecord, run_episode
from .failures import FailurePlan, ScheduledPerturbation
from .perturbations import PERTURBATIONS, Perturbation
from .scene import BartendingScene, TableScene
from .simulators import SIMULATOR_NAMES, Simulator, get_simulator
from .skills import Motion, Skill, SkillLibrary, SkillParams, parse_action

__all__ = [
    "NUM_STAGES",
    "PERTURBATIONS",
    "SIMULATOR_NAMES",
    "SCENE_OBJECTS",
    "SIMULATOR_VERSION",
    "TASK",
    "BartendingScene",
    "EpisodeResult",
    "EpisodeSpec",
    "FailurePlan",
    "Motion",
    "Perturbation",
    "Randomization",
    "Scenario",
    "SceneConfig",
    "ScheduledPerturbation",
    "SegmentRecord",
    "Simulator",
    "Skill",
    "SkillLibrary",
    "SkillParams",
    "TableScene",
    "failures",
    "get_simulator",
    "measure",
    "parse_action",
    "run_episode",
]
