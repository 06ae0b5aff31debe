"""Monitoring scenarios, each with its expected outcome as data: read from the suite file (`scenarios`).

A scenario is the suite's nominal task plus perturbations fired at a phase tick of an action (`Trigger`),
e.g. a person pushes the arm, takes an object away, a grasp misses, the held object slips. The expected
outcome names which anomaly must be detected (action, phase), what the decision must be, and how the task
ends (finished, finished after a recovery, or Idle with some actions never done). `SCENARIOS` are those
of the bartending suite, the one the simulator runs; `suite_scenarios(suite)` gives any suite's.

`outcome` checks a run against its expectation, `runner` runs scenarios (`run_scenario`, `run_scenarios`,
`run_seeds`) and `summary` renders their tables; those names are importable from here too.
"""

from __future__ import annotations

from dataclasses import dataclass

from conditionnet.suites import Suite, SuiteError, SuiteScenario

from .monitor import Trigger
from .world import BARTENDING, Perturbation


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


def _spec(suite: Suite, scenario: SuiteScenario) -> ScenarioSpec:
    triggers = []
    for i, t in enumerate(scenario.triggers):
        try:
            perturbation = Perturbation(t.kind, dict(t.params))
        except ValueError as exc:
            raise SuiteError(
                f"{suite.source}: scenarios[{scenario.name!r}].triggers[{i}].params: {exc}; fix the parameters"
            ) from None
        triggers.append(Trigger(perturbation, t.action, t.phase, t.tick, t.nth))
    e = scenario.expected
    expected = ExpectedOutcome(e.anomalies, e.decision, e.next_action, e.next_action_if_done, e.task_result, e.not_done)
    return ScenarioSpec(scenario.name, scenario.description, tuple(triggers), expected)


def suite_scenarios(suite: Suite) -> dict[str, ScenarioSpec]:
    """The suite's scenarios (`scenarios` in its file), by name, in file order."""
    return {s.name: _spec(suite, s) for s in suite.scenarios}


#: The scenarios of the bartending suite, the simulator's task.
SCENARIOS: dict[str, ScenarioSpec] = suite_scenarios(BARTENDING)


def scenario_names(suite: Suite | None = None) -> tuple[str, ...]:
    return tuple(SCENARIOS if suite is None else suite_scenarios(suite))


def get_scenario(name: str, suite: Suite | None = None) -> ScenarioSpec:
    scenarios = SCENARIOS if suite is None else suite_scenarios(suite)
    if name not in scenarios:
        raise KeyError(f"unknown scenario {name!r}; choose one of {', '.join(scenarios)} or 'all'")
    return scenarios[name]
