"""Failure injection for the tabletop task: how each failure kind is made to happen physically.

As for bartending (`sim.failures`, whose types and rates this module uses), a plan only sets the world
up, aims a motion off or schedules a perturbation; whether the action failed, and how, is measured after
(`tabletop.measure`), and the label follows what happened.
"""

from __future__ import annotations

import math

import numpy as np

from .. import failures as shared
from ..failures import NOMINAL, FailurePlan, at
from .config import TASK
from .skills import parse_action

#: Failure kinds each task action can be given, with their relative frequency in generated data. The
#: FAILURE dataset's kinds per skill: the object falls (place, put on), balls spill (pour), the push stops
#: short or overshoots, the object lands outside the box; the pick-ups miss or lose their object.
CATALOGUE: dict[str, tuple[tuple[str, float], ...]] = {
    "pick up cup": (("grasp_miss", 0.4), ("drop", 0.3), ("missing_object", 0.3)),
    # pushed: a person shoves the arm mid-pour; spill: the pour aimed beside the bowl; drop: the cup slips
    "pour balls into bowl": (("spill", 0.45), ("pushed", 0.3), ("drop", 0.25)),
    "place cup on table": (("topple", 1.0),),
    "push block to mark": (("stopped_short", 0.45), ("overshoot", 0.45), ("missing_object", 0.1)),
    "pick up cube": (("grasp_miss", 0.6), ("missing_object", 0.4)),
    "put cube in box": (("outside_box", 0.7), ("drop", 0.3)),
    "pick up brick": (("grasp_miss", 0.6), ("missing_object", 0.4)),
    "put brick on block": (("topple", 0.8), ("drop", 0.2)),
}

#: The pick-ups hand the five FAILURE skills their objects; those skills get the larger share of failures.
FAILURE_SHARE: dict[str, float] = {"pick up cup": 0.6, "pick up cube": 0.6, "pick up brick": 0.6}

#: Every (action, kind) of the catalogue, taken in turn by failing whole-task episodes (`sim.generate`).
TASK_FAILURES: tuple[tuple[str, str], ...] = tuple((a, k) for a, kinds in CATALOGUE.items() for k, _ in kinds)


def kinds_for(action: str) -> tuple[str, ...]:
    return tuple(kind for kind, _ in CATALOGUE[action])


def failure_rate(action: str, overall: float, actions: tuple[str, ...] = TASK) -> float:
    """The chance that a single-action demonstration of `action` is planned to fail (`sim.failures`)."""
    return shared.failure_rate(action, overall, actions, shares=FAILURE_SHARE)


def draw_kind(action: str, rng: np.random.Generator) -> str:
    return shared.draw_kind(action, rng, catalogue=CATALOGUE)


def _direction(rng, low: float, high: float) -> np.ndarray:
    a = float(rng.uniform(low, high))
    return np.array([math.cos(a), math.sin(a)])


def _xy(v) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


def plan(action: str, kind: str, rng: np.random.Generator) -> FailurePlan:
    """A concrete, randomised way of making `kind` happen to `action`."""
    if kind == "none":
        return NOMINAL
    if kind not in kinds_for(action):
        raise ValueError(f"failure {kind!r} is not defined for {action!r}; use one of {kinds_for(action)}")
    verb, objects = parse_action(action)
    if kind == "missing_object":
        return FailurePlan(kind, missing=(objects[0],))
    if kind == "grasp_miss":
        return FailurePlan(kind, params={"grasp_offset": _grasp_miss(objects[0], rng)})
    if kind == "drop":
        # while lifting (pick-up), as the tilt starts (pour), while carried to the target (put)
        where = ("core", 13) if verb == "pick up" else ("core", 3) if verb == "pour" else ("pre", 5)
        return FailurePlan(kind, perturbations=(at(*where, "drop_held"),))
    if kind == "pushed":
        force = np.append(_direction(rng, -math.pi, math.pi) * float(rng.uniform(35, 45)), 0.0)
        tick = int(rng.integers(3, 13))  # early: the cup stays nearly full; late: part of the balls are in
        return FailurePlan(kind, perturbations=(at("core", tick, "push_arm", force=tuple(force), ticks=10),))
    if kind == "spill":
        return FailurePlan(
            kind, params={"pour_offset": _xy(_direction(rng, -math.pi, math.pi) * rng.uniform(0.1, 0.13))}
        )
    if kind in ("stopped_short", "overshoot"):
        fraction = rng.uniform(0.35, 0.6) if kind == "stopped_short" else rng.uniform(1.4, 1.65)
        return FailurePlan(kind, params={"push_fraction": float(fraction)})
    if kind == "outside_box":
        # beside the box on the side away from the other objects (towards +y or the robot)
        return FailurePlan(
            kind, params={"put_offset": _xy(_direction(rng, math.pi / 2, math.pi) * rng.uniform(0.12, 0.15))}
        )
    if kind == "topple":
        return _topple(action, rng)
    raise ValueError(f"no plan for failure {kind!r}")  # pragma: no cover


def _grasp_miss(obj: str, rng) -> tuple[float, float, float]:
    if obj == "cup":  # stop short of the cup, or close above its rim
        if rng.random() < 0.5:
            return (-float(rng.uniform(0.06, 0.08)), 0.0, 0.0)
        return (0.0, 0.0, float(rng.uniform(0.05, 0.07)))
    if rng.random() < 0.5:  # close above the cube / brick, or beside it
        return (0.0, 0.0, float(rng.uniform(0.045, 0.06)))
    return (*_xy(_direction(rng, -math.pi, math.pi) * rng.uniform(0.05, 0.07)), 0.0)


def _topple(action: str, rng) -> FailurePlan:
    if action == "put brick on block":  # let go with the brick's centre beyond the block's edge
        offset = _direction(rng, -math.pi, math.pi) * rng.uniform(0.05, 0.065)
        return FailurePlan("topple", params={"put_offset": _xy(offset)})
    # the cup: let go while still tilted (its top away from the palm; 35 degrees rights itself)
    if rng.random() < 0.6:
        return FailurePlan(
            "topple",
            params={"release_tilt_deg": float(rng.uniform(48, 62)), "release_height": float(rng.uniform(0.03, 0.05))},
        )
    return FailurePlan(  # let go too high, tilted
        "topple",
        params={"release_tilt_deg": float(rng.uniform(45, 55)), "release_height": float(rng.uniform(0.1, 0.14))},
    )
