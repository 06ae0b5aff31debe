"""`MonitorWorld` over a PyBullet simulator (`conditionnet.sim`); imports pybullet lazily.

The suite's `simulator` key picks the simulator (`conditionnet.sim.simulators`: bartending, tabletop).
Skills come from its skill library and are stepped one control tick per call; their targets are planned
from the scene's current state when a motion starts, so a skill created again after a failure re-plans
against the world as it is (re-grasp after a miss or a drop). The oracle is the simulator's
`measure.condition`, computed from the sim state, never from the script's intent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from conditionnet.datasets.format import CONDITION_CLASSES
from conditionnet.suites import Suite, load_suite

from .world import BARTENDING, DONE, Perturbation


class SimSkill:
    """Phase state machine over a `conditionnet.sim.skills.Skill`: pre → core → post (effect) → done."""

    def __init__(self, world: SimWorld, skill):
        self.world, self.skill = world, skill
        self.action = skill.action
        self._phase = "pre"
        self._held = 0

    @property
    def phase(self) -> str:
        return self._phase

    def step(self) -> None:
        before = self.world.ticks
        if self._phase in ("pre", "core"):
            finished = self.skill.motion(self._phase).step()
            if finished:
                self._phase = "core" if self._phase == "pre" else "post"
        elif self._phase == "post":
            self.skill.hold()
            self._held += 1
            if self._held >= self.skill.effect_ticks:
                self._phase = DONE
        if self.world.ticks == before:  # an empty motion finishes without simulating: keep time moving
            self.world.idle_step()

    def cancel(self) -> None:
        self.skill.cancel()
        self._phase = DONE


@dataclass
class SimWorldConfig:
    image_size: tuple[int, int] = (224, 224)
    camera: str = "front"
    randomize: bool = True
    renderer: str = "tiny"  # the generator's default: the model must see images drawn like its training data
    scene_overrides: dict = field(default_factory=dict)  # extra SceneConfig fields


class SimWorld:
    """A suite's simulated scene, its skill library and its oracle behind the monitor's world protocol.

    `suite`: a Suite, a packaged suite's name or a suite file whose `simulator` key names one of
    `conditionnet.sim.simulators.SIMULATOR_NAMES`; None: bartending.
    """

    def __init__(
        self,
        seed: int = 0,
        config: SimWorldConfig | None = None,
        actions: Sequence[str] | None = None,
        present: Sequence[str] | None = None,
        suite: Suite | str | None = None,
    ):
        config = config if config is not None else SimWorldConfig()
        from conditionnet.sim.config import SceneConfig
        from conditionnet.sim.simulators import get_simulator

        suite = BARTENDING if suite is None else suite if isinstance(suite, Suite) else load_suite(suite)
        sim = get_simulator(suite.simulator)
        scene_cfg = SceneConfig(
            image_size=tuple(config.image_size),
            cameras=(config.camera,),
            randomize=config.randomize,
            renderer=config.renderer,
            **config.scene_overrides,
        )
        scenario = sim.scenario(stage=0, present=tuple(present) if present is not None else sim.objects)
        from conditionnet.sim.pybullet_output import suppress_c_stdout

        with suppress_c_stdout():  # the EGL plugin prints its device choice with printf
            self.scene = sim.scene_class(scene_cfg, seed=seed, scenario=scenario)
        self.library = sim.library()
        self._measure = sim.measure
        self.suite = suite
        self.actions = tuple(actions) if actions is not None else tuple(self.library.actions())
        self.camera = config.camera
        self.fps = float(self.scene.fps)
        self._tick0 = self.scene.state.tick
        self._renders = 0

    @property
    def ticks(self) -> int:
        return self.scene.state.tick - self._tick0

    def start(self, action: str) -> SimSkill:
        return SimSkill(self, self.library.create(action, self.scene))

    def idle_step(self) -> None:
        self.scene.tick()

    def render(self) -> np.ndarray:
        if self._renders < 2:  # the EGL renderer prints its vendor (printf) on its first frames
            from conditionnet.sim.pybullet_output import suppress_c_stdout

            self._renders += 1
            with suppress_c_stdout():
                return self.scene.render()[self.camera]
        return self.scene.render()[self.camera]

    def measure(self, actions: Sequence[str]) -> dict[str, int]:
        return {a: CONDITION_CLASSES.index(self._measure.condition(self.scene, a)) for a in actions}

    def apply(self, perturbation: Perturbation) -> None:
        perturbation.apply(self.scene)

    def events(self) -> list[tuple[int, str]]:
        return list(self.scene.state.events)

    def close(self) -> None:
        from conditionnet.sim.pybullet_output import suppress_c_stdout

        with suppress_c_stdout():
            self.scene.close()


def sim_world(suite: Suite, seed: int = 0, config: SimWorldConfig | None = None, actions=None) -> SimWorld:
    """The simulated world of `suite` (ValueError naming the suite when its `simulator` key names none)."""
    from conditionnet.sim.simulators import SIMULATOR_NAMES

    if suite.simulator not in SIMULATOR_NAMES:
        raise ValueError(
            f"suite {suite.name!r} ({suite.source}) has no simulator (its 'simulator' key is "
            f"{suite.simulator or 'absent'}; simulated: {', '.join(SIMULATOR_NAMES)}); run its scenarios on "
            "your robot's MonitorWorld: run_scenario(world=...)"
        )
    return SimWorld(seed=seed, config=config, actions=actions, suite=suite)
