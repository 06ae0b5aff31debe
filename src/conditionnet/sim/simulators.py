"""The simulators a suite can name (its `simulator:` key): each one's scene, skills, labels and failures.

The generator, the episode runner and the monitor's `SimWorld` look a simulator up here by name, so a new
task's simulator is one entry of `get_simulator`, and none of them names a task's actions. Importing this
module imports no simulator (nor pybullet); `get_simulator` imports the one asked for.

    sim = get_simulator("tabletop")
    with sim.scene_class(SceneConfig(), seed=0) as scene:
        skill = sim.library().create(sim.task[0], scene)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

#: The simulator names `get_simulator` knows (and packaged suites of the same names run on).
SIMULATOR_NAMES: tuple[str, ...] = ("bartending", "tabletop")


@dataclass(frozen=True)
class Simulator:
    """One task's simulation: what the generator, the episode runner and the monitor need of it.

    `failures` is a module with `CATALOGUE`, `FAILURE_SHARE`, `TASK_FAILURES`, `NOMINAL`, `plan(action,
    kind, rng)`, `failure_rate(action, overall, actions)` and `draw_kind(action, rng)`; `measure` one with
    `precondition`, `effect`, `condition` and `diagnose(scene, action, precondition_met, since_tick)`.
    """

    name: str
    task: tuple[str, ...]  # the task's actions in the suite's order; stage k = the world after the first k
    task_orders: tuple[tuple[str, ...], ...]  # the orders whole-task episodes run the task in
    objects: tuple[str, ...]  # bodies a failure plan may leave out of the world (`FailurePlan.missing`)
    failures: ModuleType
    measure: ModuleType
    scene_class: type  # (config, seed, scenario) -> a scene
    library: Callable[[], Any]  # a skill library: `create(action, scene, params)`, `actions()`
    params: type  # the skills' parameters (frozen dataclass; `EpisodeSpec.params` and plan params fill it)
    scenario: Callable[..., Any]  # (stage=, present=) -> the scene's scenario
    episode_info: Callable[[Any], dict[str, Any]]  # what an episode's `extra` records of the final world

    def stage(self, actions: Sequence[str]) -> int:
        """How many task actions the world is set up as done: a whole task, in any order, starts at 0."""
        if len(actions) == len(self.task) and set(actions) == set(self.task):
            return 0
        return self.task.index(actions[0])

    def start_scenario(self, actions: Sequence[str], missing: Sequence[str] = ()):
        """The world an episode of `actions` starts in, without the objects `missing`."""
        present = tuple(o for o in self.objects if o not in missing)
        return self.scenario(stage=self.stage(actions), present=present)


def _bartending() -> Simulator:
    from . import failures, measure
    from .config import SCENE_OBJECTS, Scenario
    from .episode import TASK, TASK_ORDERS, bartending_info
    from .scene import BartendingScene
    from .skills import SkillLibrary, SkillParams

    return Simulator(
        "bartending",
        TASK,
        TASK_ORDERS,
        SCENE_OBJECTS,
        failures,
        measure,
        BartendingScene,
        SkillLibrary,
        SkillParams,
        Scenario,
        bartending_info,
    )


def _tabletop() -> Simulator:
    from .tabletop import simulator

    return simulator()


_FACTORIES: dict[str, Callable[[], Simulator]] = {"bartending": _bartending, "tabletop": _tabletop}
_LOADED: dict[str, Simulator] = {}


def get_simulator(name: str) -> Simulator:
    """The simulator called `name` (one of `SIMULATOR_NAMES`); ValueError for any other name."""
    if name not in _FACTORIES:
        raise ValueError(f"no simulator {name!r}; the simulators are {', '.join(SIMULATOR_NAMES)}")
    if name not in _LOADED:
        _LOADED[name] = _FACTORIES[name]()
    return _LOADED[name]


def simulator_version(name: str) -> str:
    """The version of the simulator called `name`, read from its config module (no pybullet imported).

    Each simulator bumps its own on a deliberate change to what it renders or measures; a dataset records
    the version that wrote it, so a resumed generation and a shipped model can tell (ValueError for an
    unknown name).
    """
    if name == "bartending":
        from . import config
    elif name == "tabletop":
        from .tabletop import config  # type: ignore[no-redef]
    else:
        raise ValueError(f"no simulator {name!r}; the simulators are {', '.join(SIMULATOR_NAMES)}")
    return str(config.SIMULATOR_VERSION)


def simulator_for(actions: Sequence[str]) -> Simulator:
    """The simulator whose task has every one of `actions` (ValueError when none has)."""
    for name in SIMULATOR_NAMES:
        sim = get_simulator(name)
        if set(actions) <= set(sim.task):
            return sim
    raise ValueError(f"no simulator runs all of {list(actions)}; the simulators are {', '.join(SIMULATOR_NAMES)}")


__all__ = ["SIMULATOR_NAMES", "Simulator", "get_simulator", "simulator_for", "simulator_version"]
