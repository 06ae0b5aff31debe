"""The catalogue of monitoring scenarios on the simulated robot, each with its expected outcome as data.

A scenario is the nominal bartending task plus perturbations fired at a phase tick of an action
(`Trigger`): a person pushes the arm during the pour, takes the bottle away, the cloth grasp misses, the
cup disappears, the bottle slips out of the hand. The expected outcome names which anomaly must be
detected (action, phase), what the decision must be, and how the task ends (finished, finished after a
recovery, or Idle with some actions never done).

`outcome` checks a run against its expectation, `runner` runs scenarios (`run_scenario`, `run_scenarios`,
`run_seeds`) and `summary` renders their tables; those names are importable from here too.
"""

from __future__ import annotations

from dataclasses import dataclass

from .monitor import Trigger
from .world import Perturbation


@dataclass(frozen=True)
class ExpectedOutcome:
    anomalies: tuple[tuple[str, str], ...] = ()  # (action, phase) that must be detected, in order
    decision: str | None = None  # substring of the first anomaly's decision
    next_action: str | None = None  # what the tree runs after the first anomaly ("Idle" for none)
    # what it runs instead when next_action had already been done before the anomaly (the tree took
    # the other chain first), e.g. "Idle": nothing feasible is left
    next_action_if_done: str | None = None
    task_result: str = "finished"
    not_done: tuple[str, ...] = ()  # actions that must stay undone (e.g. pour without a cup)


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    description: str
    triggers: tuple[Trigger, ...] = ()
    expected: ExpectedOutcome = ExpectedOutcome()


POUR, PICK_BOTTLE, PICK_CLOTH = "pour juice into cup", "pick up bottle", "pick up cloth"

SCENARIOS: dict[str, ScenarioSpec] = {
    s.name: s
    for s in (
        ScenarioSpec(
            "nominal",
            "the bartending task without disturbance",
            expected=ExpectedOutcome(task_result="finished"),
        ),
        ScenarioSpec(
            "push_spill",
            "a person pushes the arm sideways in the middle of the pour: juice lands on the table",
            (Trigger(Perturbation("push_arm", {"force": (0.0, 45.0, 0.0), "ticks": 10}), POUR, "core", 7),),
            ExpectedOutcome(
                ((POUR, "post"),),
                decision="wipe spill",
                next_action="place bottle on table",
                task_result="finished_with_recovery",
            ),
        ),
        ScenarioSpec(
            "bottle_removed",
            "a person takes the bottle away while the arm approaches it",
            (Trigger(Perturbation("remove_object", {"name": "bottle"}), PICK_BOTTLE, "pre", 4),),
            ExpectedOutcome(
                ((PICK_BOTTLE, "pre"),),
                decision="halt pick up bottle",
                next_action=PICK_CLOTH,
                next_action_if_done="Idle",
                task_result="idle",
                not_done=(PICK_BOTTLE, POUR, "place bottle on table"),
            ),
        ),
        ScenarioSpec(
            "cloth_grasp_fail",
            "the first cloth grasp closes above the cloth (the paper's example): re-pick",
            (Trigger(Perturbation("offset_next_grasp", {"offset": (0.0, 0.0, 0.05)}), PICK_CLOTH, "pre", 0),),
            ExpectedOutcome(
                ((PICK_CLOTH, "post"),),
                decision="re-grasp cloth",
                next_action=PICK_CLOTH,
                task_result="finished_with_recovery",
            ),
        ),
        ScenarioSpec(
            "cup_missing",
            "a person takes the cup away while the bottle is carried to it",
            (Trigger(Perturbation("remove_object", {"name": "cup"}), POUR, "pre", 3),),
            ExpectedOutcome(
                ((POUR, "pre"),),
                decision="halt pour",
                next_action="place bottle on table",
                task_result="idle",
                not_done=(POUR,),
            ),
        ),
        ScenarioSpec(
            "drop_carrying",
            "the lifted bottle slips out of the hand as the carry to the cup begins: re-grasp, then pour",
            (Trigger(Perturbation("drop_held"), POUR, "pre", 0),),
            ExpectedOutcome(
                ((POUR, "pre"),),
                decision="redo pick up bottle",
                next_action=PICK_BOTTLE,
                task_result="finished_with_recovery",
            ),
        ),
    )
}


def scenario_names() -> tuple[str, ...]:
    return tuple(SCENARIOS)


def get_scenario(name: str) -> ScenarioSpec:
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)} or 'all'")
    return SCENARIOS[name]
