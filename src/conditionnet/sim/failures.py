"""Failure injection: how each failure kind is made to happen physically in the simulated world.

A `FailurePlan` changes the world (objects missing from the start), the skill's parameters (a grasp
aimed off, a pour off target, a tilted release) and/or schedules `Perturbation`s at a phase tick (a
push, a drop, a knock). Whether the action then really failed is measured afterwards (`measure`), and
the label follows what happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .perturbations import Perturbation

#: Failure kinds each task action can be given, with their relative frequency in generated data.
CATALOGUE: dict[str, tuple[tuple[str, float], ...]] = {
    # A model needs more than a handful of examples of a kind: at weight 0.1-0.15 a kind appears only 1-3
    # times in the 544 paper-preset episodes. The kinds that leave the pour's world wrong (cup gone, bottle
    # dropped, juice on the table), which the monitoring scenarios test, get more weight.
    "pick up bottle": (
        ("grasp_miss", 0.25),
        ("drop", 0.25),
        ("missing_object", 0.2),
        ("knocked_over", 0.15),
        ("pushed", 0.15),
    ),
    # missing_object for pour and wipe: the robot starts with an empty gripper (the bottle / cloth it
    # should hold is gone), so the model sees these actions' precondition unmet, not only their effect.
    # pushed: a person shoves the arm mid-pour, the monitor's spill scenario
    "pour juice into cup": (
        ("spill", 0.2),
        ("pushed", 0.35),
        ("cup_missing", 0.25),
        ("drop", 0.1),
        ("missing_object", 0.1),
    ),
    "place bottle on table": (("topple", 1.0),),
    "pick up cloth": (("grasp_miss", 0.45), ("missing_object", 0.3), ("pushed", 0.25)),
    "wipe table": (("dirt_left", 0.5), ("drop", 0.2), ("missing_object", 0.3)),
    "place cloth on table": (("missing_object", 1.0),),
}

#: Relative share of the failed single-action demonstrations each action gets (1.0 when absent). The pour
#: has the most ways to fail, and (Im)PerfectPour is a pouring dataset. An equal share gives about 13 of
#: 544 demonstrations with juice on the table, too few for a model to tell a half-full cup beside a puddle
#: from success. A larger share for the pour keeps the overall success rate; each other action loses
#: about 3 of its 23 failures.
FAILURE_SHARE: dict[str, float] = {"pour juice into cup": 2.0}


def failure_rate(
    action: str, overall: float, actions: tuple[str, ...] = tuple(CATALOGUE), shares: dict[str, float] | None = None
) -> float:
    """The chance that a single-action demonstration of `action` is planned to fail.

    `overall` is the failure rate over `actions`, each drawn equally often. Rates are proportional to
    `shares` (default `FAILURE_SHARE`) and average to `overall`; an action whose rate would pass 1 fails
    always and the rest of the failures go to the others in proportion.
    """
    if action not in actions:
        raise ValueError(f"unknown action {action!r}; use one of {actions}")
    shares = FAILURE_SHARE if shares is None else shares
    share = {a: shares.get(a, 1.0) for a in actions}
    saturated: set[str] = set()
    while True:
        free = [a for a in actions if a not in saturated]
        budget = overall * len(actions) - len(saturated)
        total = sum(share[a] for a in free)
        rate = {a: budget * share[a] / total for a in free} if total > 0 else {}
        over = {a for a, r in rate.items() if r > 1.0}
        if not over:
            return 1.0 if action in saturated else max(0.0, rate.get(action, 0.0))
        saturated |= over


@dataclass(frozen=True)
class ScheduledPerturbation:
    """`perturbation` happens just before tick `tick` of `phase` of the planned action."""

    phase: str  # "pre" | "core" | "post"
    tick: int
    perturbation: Perturbation

    def to_json(self) -> dict[str, Any]:
        # episode.json's keys: resuming a dataset compares the stored plan with this one, key by key
        params = self.perturbation.params
        return {
            "phase": self.phase,
            "tick": self.tick,
            "method": self.perturbation.kind,
            "kwargs": {
                k: (np.asarray(v).tolist() if isinstance(v, (tuple, list, np.ndarray)) else v)
                for k, v in params.items()
            },
        }


def at(phase: str, tick: int, kind: str, **params) -> ScheduledPerturbation:
    """`Perturbation(kind, params)` at tick `tick` of `phase`."""
    return ScheduledPerturbation(phase, tick, Perturbation(kind, params))


@dataclass(frozen=True)
class FailurePlan:
    kind: str = "none"
    missing: tuple[str, ...] = ()  # objects absent from the start
    params: dict[str, Any] = field(default_factory=dict)  # SkillParams overrides
    perturbations: tuple[ScheduledPerturbation, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "missing": list(self.missing),
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.params.items()},
            "perturbations": [p.to_json() for p in self.perturbations],
        }


NOMINAL = FailurePlan()


def _horizontal(rng, magnitude: float) -> tuple[float, float, float]:
    a = float(rng.uniform(-math.pi, math.pi))
    return (magnitude * math.cos(a), magnitude * math.sin(a), 0.0)


def kinds_for(action: str) -> tuple[str, ...]:
    return tuple(kind for kind, _ in CATALOGUE[action])


#: Every (action, kind) of the catalogue. Whole-task episodes exist to show the world a failure leaves the
#: later actions, so failing ones take these in turn: drawn at random, a few dozen of them can miss a kind
#: altogether (e.g. no missing bottle, whose aftermath is the monitor's `bottle_removed` world).
TASK_FAILURES: tuple[tuple[str, str], ...] = tuple((a, k) for a, kinds in CATALOGUE.items() for k, _ in kinds)


def draw_kind(action: str, rng: np.random.Generator, catalogue=None) -> str:
    """A failure kind of `action` drawn by its weight in `catalogue` (default `CATALOGUE`)."""
    kinds, weights = zip(*(CATALOGUE if catalogue is None else catalogue)[action])
    w = np.asarray(weights, dtype=float)
    return str(rng.choice(kinds, p=w / w.sum()))


def plan(action: str, kind: str, rng: np.random.Generator) -> FailurePlan:
    """A concrete, randomised way of making `kind` happen to `action`."""
    if kind == "none":
        return NOMINAL
    if kind not in kinds_for(action):
        raise ValueError(f"failure {kind!r} is not defined for {action!r}; use one of {kinds_for(action)}")
    obj = "cloth" if ("cloth" in action or action == "wipe table") else "bottle"  # what the action handles
    if kind == "missing_object":
        return FailurePlan(kind, missing=(obj,))
    if kind == "cup_missing":
        return FailurePlan(kind, missing=("cup",))
    if kind == "grasp_miss":
        if obj == "bottle":
            # stop short of the bottle, or close above its neck
            off = (
                (-float(rng.uniform(0.05, 0.07)), 0.0, 0.0)
                if rng.random() < 0.5
                else (0.0, 0.0, float(rng.uniform(0.165, 0.19)))
            )
        else:
            off = (
                (0.0, 0.0, float(rng.uniform(0.04, 0.06)))
                if rng.random() < 0.5
                else (*(float(v) for v in _horizontal(rng, float(rng.uniform(0.085, 0.1)))[:2]), 0.0)
            )
        return FailurePlan(kind, params={"grasp_offset": off})
    if kind == "pushed":
        if action == "pour juice into cup":
            force = _horizontal(rng, float(rng.uniform(35, 45)))
            # A push at core tick 3 leaves ~4 of 36 particles in the cup, at tick 11 ~27 (with ~9 on the
            # table: still a spill); by tick 15 the pour is over. A random tick shows every look of a
            # spill, from a near-empty cup to a half-full one beside a puddle; one fixed tick shows one.
            tick = int(rng.integers(3, 13))
            return FailurePlan(kind, perturbations=(at("core", tick, "push_arm", force=force, ticks=10),))
        # pulled back while reaching in: the fingers close short of the object
        force = (-float(rng.uniform(30, 40)), float(rng.uniform(-5, 5)), float(rng.uniform(0, 15)))
        return FailurePlan(kind, perturbations=(at("core", 1, "push_arm", force=force, ticks=16),))
    if kind == "drop":
        where = {"pick up bottle": ("core", 13), "pour juice into cup": ("core", 3), "wipe table": ("core", 8)}[action]
        return FailurePlan(kind, perturbations=(at(*where, "drop_held"),))
    if kind == "knocked_over":
        return FailurePlan(kind, perturbations=(at("core", 0, "knock_over", name="bottle"),))
    if kind == "spill":
        a = float(rng.uniform(-math.pi, math.pi))
        r = float(rng.uniform(0.075, 0.1))
        return FailurePlan(kind, params={"pour_offset": (r * math.cos(a), r * math.sin(a))})
    if kind == "topple":
        if rng.random() < 0.6:  # let go while the bottle is still tilted
            return FailurePlan(
                kind,
                params={
                    "release_tilt_deg": float(rng.choice([-1, 1]) * rng.uniform(35, 50)),
                    "release_height": float(rng.uniform(0.03, 0.05)),
                },
            )
        # let go too high, slightly tilted
        return FailurePlan(
            kind,
            params={
                "release_tilt_deg": float(rng.choice([-1, 1]) * rng.uniform(20, 30)),
                "release_height": float(rng.uniform(0.12, 0.16)),
            },
        )
    if kind == "dirt_left":
        # the strokes run beside the stains (or only over part of them)
        return FailurePlan(kind, params={"wipe_offset": (float(rng.choice([-1, 1]) * rng.uniform(0.075, 0.095)), 0.0)})
    raise ValueError(f"no plan for failure {kind!r}")  # pragma: no cover
