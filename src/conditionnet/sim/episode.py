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
from .config import Scenario, SceneConfig
from .failures import FailurePlan
from .scene import BartendingScene
from .skills import SkillLibrary, SkillParams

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
            action=self.action, pre=self.pre, core=self.core, post=self.post, success=self.success,
            precondition_met=self.precondition_met, failure=self.failure,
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
) -> EpisodeResult:
    """Execute `spec` in `scene` (a new one if None), calling `on_frame` with every rendered frame."""
    own = scene is None
    config = config or SceneConfig()
    plan = spec.plan
    scenario = Scenario(
        stage=spec.stage,
        present=tuple(o for o in ("bottle", "cup", "cloth") if o not in plan.missing),
    )
    if own:
        scene = BartendingScene(config, seed=spec.seed, scenario=scenario)
    else:
        scene.reset(spec.seed, scenario)
    try:
        return _execute(scene, spec, on_frame if render else None)
    finally:
        if own:
            scene.close()


def _execute(scene: BartendingScene, spec: EpisodeSpec, on_frame) -> EpisodeResult:
    lib = SkillLibrary()
    actions = spec.actions
    frame = 0
    phases: list[str] = []
    segments: list[SegmentRecord] = []
    # precondition of each action, AND-ed over every frame of its pre segment
    pre_ok = [True] * len(actions)
    conditions: dict[str, list[str]] = {a: [] for a in TASK}

    def emit(label: str, check: tuple[int, ...]) -> None:
        nonlocal frame
        if on_frame is not None:
            on_frame(scene.render())
        phases.append(label)
        for a in TASK:
            conditions[a].append(measure.condition(scene, a))
        for j in check:
            pre_ok[j] = pre_ok[j] and measure.precondition(scene, actions[j])
        frame += 1

    pre_start = 0
    for k, action in enumerate(actions):
        is_failing = spec.failure_index == k
        plan = spec.plan if is_failing else failures.NOMINAL
        skill = lib.create(action, scene, SkillParams(**{**spec.params, **plan.params}))
        scheduled = {(p.phase, p.tick): p for p in plan.perturbations}
        start_tick = scene.state.tick
        ranges: dict[str, tuple[int, int]] = {}
        for phase in ("pre", "core", "post"):
            begin = frame
            check = (k,) if phase == "pre" else (k + 1,) if phase == "post" and k + 1 < len(actions) else ()
            n = 0
            while True:
                if phase == "post" and n >= skill.effect_ticks:
                    break
                pert = scheduled.get((phase, n))
                if pert is not None:
                    pert.apply(scene)
                if phase == "post":
                    skill.hold()
                    done = False
                else:
                    done = skill.motion(phase).step()
                emit(f"{action}:{phase}", check)
                n += 1
                if done:
                    break
            ranges[phase] = (begin, frame)
        met = bool(pre_ok[k])
        success = met and measure.effect(scene, action)
        failure = "none" if success else measure.diagnose(scene, action, met, since_tick=start_tick)
        segments.append(
            SegmentRecord(
                action=action, pre=(pre_start, ranges["pre"][1]), core=ranges["core"], post=ranges["post"],
                success=success, precondition_met=met, failure=failure,
                intended_failure=plan.kind if is_failing else "none",
            )
        )
        pre_start = ranges["post"][0]  # the next action's pre segment starts with this effect

    js = measure.juice_stats(scene)
    info = {
        "juice": asdict(js),
        "dirt_left": measure.dirt_left(scene),
        "renderer": scene.renderer_name,
        "layout": {k: [round(float(v), 4) for v in val] for k, val in scene.layout.items()},
        "colours": {k: [round(float(v), 3) for v in val] for k, val in scene.colours.items()},
    }
    return EpisodeResult(spec, frame, segments, phases, list(scene.state.events), info, conditions)
