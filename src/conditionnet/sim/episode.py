"""Run one scripted episode (a single action or the whole task) and label it from the sim state.

Frame i is the camera image after control tick i. Phases of a segment are half-open frame ranges;
in a multi-action episode the post (effect) segment of action k is also the start of the pre segment of
action k+1 (the robot stands still, showing k's effect which is k+1's precondition).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from . import failures, measure
from .config import SceneConfig
from .failures import FailurePlan
from .scene import BartendingScene
from .skills import SkillLibrary

TASK: tuple[str, ...] = SkillLibrary.ACTIONS
# The task is two chains of three actions (bottle, then cloth), each holding one object from pick-up to
# place; one gripper, so a chain is never interleaved with the other. Both chain orders are valid runs of
# the task, and a monitor's tree takes the cloth chain first whenever it judges the bottle's pick-up
# infeasible, so whole-task episodes come in both.
TASK_ORDERS: tuple[tuple[str, ...], ...] = (TASK, TASK[3:] + TASK[:3])


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that determines an episode (with the scene config): reproducible from this alone."""

    episode_id: str
    seed: int
    actions: tuple[str, ...]
    failure_index: int | None = None  # which action gets the failure plan
    plan: FailurePlan = failures.NOMINAL
    params: dict[str, Any] = field(default_factory=dict)  # SkillParams for every action (e.g. timing)

    @property
    def stage(self) -> int:
        """How many task actions the world is set up as done: a whole task, in either order, starts at 0."""
        if len(self.actions) == len(TASK) and set(self.actions) == set(TASK):
            return 0
        return TASK.index(self.actions[0])

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "seed": self.seed,
            "actions": list(self.actions),
            "failure_index": self.failure_index,
            "plan": self.plan.to_json(),
            "params": dict(self.params),
        }


@dataclass
class SegmentRecord:
    action: str
    pre: tuple[int, int]
    core: tuple[int, int]
    post: tuple[int, int]
    success: bool
    precondition_met: bool
    failure: str
    intended_failure: str = "none"

    def to_segment(self):
        from ..datasets import Segment  # the dataset package is torch-free too

        return Segment(
            action=self.action,
            pre=self.pre,
            core=self.core,
            post=self.post,
            success=self.success,
            precondition_met=self.precondition_met,
            failure=self.failure,
        )


@dataclass
class EpisodeResult:
    spec: EpisodeSpec
    num_frames: int
    segments: list[SegmentRecord]
    frame_phases: list[str]
    events: list[tuple[int, str]]
    info: dict[str, Any] = field(default_factory=dict)
    # measured 3-class state of every task action at every frame ("precondition"/"effect"/"unsatisfied")
    conditions: dict[str, list[str]] = field(default_factory=dict)

    def extra(self) -> dict[str, Any]:
        return {
            "generator": "conditionnet.sim",
            "spec": self.spec.to_json(),
            "intended_failures": [s.intended_failure for s in self.segments],
            "frame_phases": self.frame_phases,
            "events": [[t, e] for t, e in self.events],
            **self.info,
        }


def run_episode(
    spec: EpisodeSpec,
    config: SceneConfig | None = None,
    on_frame: Callable[[dict[str, np.ndarray]], None] | None = None,
    scene: BartendingScene | None = None,
    render: bool = True,
    simulator: str | None = None,
) -> EpisodeResult:
    """Execute `spec` in `scene` (a new one if None), calling `on_frame` with every rendered frame.

    `simulator`: whose task `spec` belongs to (`sim.simulators`); None: the scene's, else the one whose
    task has the spec's actions.
    """
    from .simulators import get_simulator, simulator_for

    name = simulator or getattr(scene, "SIMULATOR", None)
    sim = get_simulator(name) if name else simulator_for(spec.actions)
    own = scene is None
    config = config or SceneConfig()
    scenario = sim.start_scenario(spec.actions, spec.plan.missing)
    if own:
        scene = sim.scene_class(config, seed=spec.seed, scenario=scenario)
    else:
        scene.reset(spec.seed, scenario)
    try:
        return _execute(scene, spec, on_frame if render else None, sim)
    finally:
        if own:
            scene.close()


def _execute(scene, spec: EpisodeSpec, on_frame, sim) -> EpisodeResult:
    run = _EpisodeRun(scene, spec, on_frame, sim)
    segments: list[SegmentRecord] = []
    pre_start = 0
    for k in range(len(spec.actions)):
        segments.append(run.action(k, pre_start))
        pre_start = segments[-1].post[0]  # the next action's pre segment starts with this effect
    return EpisodeResult(
        spec, run.frame, segments, run.phases, list(scene.state.events), sim.episode_info(scene), run.conditions
    )


class _EpisodeRun:
    """One execution of a spec, frame by frame: phase labels, measured conditions, preconditions."""

    def __init__(self, scene, spec: EpisodeSpec, on_frame, sim):
        self.scene, self.spec, self.on_frame = scene, spec, on_frame
        self.sim, self.measure = sim, sim.measure
        self.lib = sim.library()
        self.frame = 0
        self.phases: list[str] = []
        # precondition of each action, AND-ed over every frame of its pre segment
        self.pre_ok = [True] * len(spec.actions)
        self.conditions: dict[str, list[str]] = {a: [] for a in sim.task}

    def action(self, k: int, pre_start: int) -> SegmentRecord:
        """Run action `k` through its phases and label the segment from what was measured."""
        scene, spec = self.scene, self.spec
        action = spec.actions[k]
        is_failing = spec.failure_index == k
        plan = spec.plan if is_failing else failures.NOMINAL
        skill = self.lib.create(action, scene, self.sim.params(**{**spec.params, **plan.params}))
        scheduled = {(s.phase, s.tick): s.perturbation for s in plan.perturbations}
        start_tick = scene.state.tick
        ranges: dict[str, tuple[int, int]] = {}
        for phase in ("pre", "core", "post"):
            begin = self.frame
            # pre frames check this action's precondition, post frames the next one's
            check = (k,) if phase == "pre" else (k + 1,) if phase == "post" and k + 1 < len(spec.actions) else ()
            self._phase(skill, phase, scheduled, f"{action}:{phase}", check)
            ranges[phase] = (begin, self.frame)
        met = bool(self.pre_ok[k])
        success = met and self.measure.effect(scene, action)
        failure = "none" if success else self.measure.diagnose(scene, action, met, since_tick=start_tick)
        return SegmentRecord(
            action=action,
            pre=(pre_start, ranges["pre"][1]),
            core=ranges["core"],
            post=ranges["post"],
            success=success,
            precondition_met=met,
            failure=failure,
            intended_failure=plan.kind if is_failing else "none",
        )

    def _phase(self, skill, phase: str, scheduled, label: str, check: tuple[int, ...]) -> None:
        """Step `skill` through `phase`, one frame a tick, applying the perturbations due at each tick."""
        n, done = 0, False
        while not done and not (phase == "post" and n >= skill.effect_ticks):
            perturbation = scheduled.get((phase, n))
            if perturbation is not None:
                perturbation.apply(self.scene)
            if phase == "post":
                skill.hold()
            else:
                done = skill.motion(phase).step()
            self._emit(label, check)
            n += 1

    def _emit(self, label: str, check: tuple[int, ...]) -> None:
        if self.on_frame is not None:
            self.on_frame(self.scene.render())
        self.phases.append(label)
        for a in self.sim.task:
            self.conditions[a].append(self.measure.condition(self.scene, a))
        for j in check:
            self.pre_ok[j] = self.pre_ok[j] and self.measure.precondition(self.scene, self.spec.actions[j])
        self.frame += 1


def bartending_info(scene: BartendingScene) -> dict[str, Any]:
    """What a bartending episode's `extra` records of its final world."""
    js = measure.juice_stats(scene)
    return {
        "juice": asdict(js),
        "dirt_left": measure.dirt_left(scene),
        "renderer": scene.renderer_name,
        "layout": {k: [round(float(v), 4) for v in val] for k, val in scene.layout.items()},
        "colours": {k: [round(float(v), 3) for v in val] for k, val in scene.colours.items()},
    }
