"""Preconditions and effects measured from the simulator's state (never from a script's intent).

Each task action has a precondition and an effect predicate over object poses, contacts, what the hand
holds, juice particles and dirt left; `diagnose` names the failure kind of a failed action from the same
state plus the scene's event log (pushes, drops, removals are events the world really went through).
These are the labels of generated data and the monitor's `--oracle`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .assets import CUP, TABLE_HALF_EXTENTS, TABLE_POS, TABLE_TOP_Z, CupGeometry
from .geometry import relative, tilt_angle


@dataclass(frozen=True)
class Thresholds:
    upright_deg: float = 20.0  # tilt below this: standing
    toppled_deg: float = 45.0  # tilt above this: knocked over / toppled
    resting_height: float = 0.012  # base this close to the table top: on the table
    lifted_height: float = 0.03  # base this far above the table top: lifted
    juice_in_cup_fraction: float = 0.7  # of a full bottle, for a successful pour
    spill_max_fraction: float = 0.1  # more than this outside the cup: spilled


DEFAULT = Thresholds()


@dataclass(frozen=True)
class JuiceStats:
    in_bottle: int
    in_cup: int
    on_table: int  # spilled: outside the cup (settled or falling)
    total: int


def juice_stats(scene) -> JuiceStats:
    pts = scene.particle_positions()
    in_cup = particles_in(scene, pts, "cup", CUP)
    outside = len(pts) - in_cup
    return JuiceStats(scene.state.juice_left, in_cup, outside, scene.config.num_particles)


def particles_in(scene, pts, name: str, g: CupGeometry) -> int:
    """How many of the particles at `pts` are inside `name`, an open cup of geometry `g`.

    Inside: within its inner radius (4 mm of slack), from 5 mm below its base to 2 cm above its rim.
    """
    if not len(pts) or not scene.has(name):
        return 0
    pos, quat = scene.pose(name)
    n = 0
    for pt in pts:
        local, _ = relative(pos, quat, pt, [0, 0, 0, 1])
        if math.hypot(local[0], local[1]) < g.inner_radius + 0.004 and -0.005 < local[2] < g.height + 0.02:
            n += 1
    return n


def tilt_deg(scene, name: str) -> float:
    return math.degrees(tilt_angle(scene.pose(name)[1]))


def on_table_area(pos) -> bool:
    return (
        abs(pos[0] - TABLE_POS[0]) < TABLE_HALF_EXTENTS[0]
        and abs(pos[1] - TABLE_POS[1]) < TABLE_HALF_EXTENTS[1]
        and pos[2] > TABLE_TOP_Z - 0.05
    )


def present(scene, name: str) -> bool:
    """In the scene and still on (or above) the table, not fallen to the floor."""
    return scene.has(name) and on_table_area(scene.pose(name)[0])


def upright(scene, name: str, t: Thresholds = DEFAULT) -> bool:
    return present(scene, name) and tilt_deg(scene, name) < t.upright_deg


def toppled(scene, name: str, t: Thresholds = DEFAULT) -> bool:
    return present(scene, name) and tilt_deg(scene, name) > t.toppled_deg


def resting(scene, name: str, t: Thresholds = DEFAULT) -> bool:
    """Standing on the table top (base near it, touching it, not held)."""
    if not present(scene, name) or scene.held == name:
        return False
    pos, _ = scene.pose(name)
    return pos[2] < TABLE_TOP_Z + t.resting_height and scene.contact(name, "table")


def held(scene, name: str) -> bool:
    return scene.held == name and scene.has(name)


def lifted(scene, name: str, t: Thresholds = DEFAULT) -> bool:
    return held(scene, name) and scene.pose(name)[0][2] > TABLE_TOP_Z + t.lifted_height


def dirt_left(scene) -> int:
    return len(scene.state.dirt)


def _juice_enough(scene, t: Thresholds) -> bool:
    return scene.state.juice_left >= 0.5 * scene.config.num_particles


def _pour_ok(scene, t: Thresholds) -> bool:
    js = juice_stats(scene)
    return (
        held(scene, "bottle")
        and upright(scene, "cup", t)
        and js.in_cup >= t.juice_in_cup_fraction * js.total
        and js.on_table <= t.spill_max_fraction * js.total
    )


PRECONDITIONS = {
    "pick up bottle": lambda s, t: upright(s, "bottle", t) and resting(s, "bottle", t) and s.held is None,
    "pour juice into cup": lambda s, t: (
        held(s, "bottle") and _juice_enough(s, t) and upright(s, "cup", t) and resting(s, "cup", t)
    ),
    "place bottle on table": lambda s, t: held(s, "bottle"),
    "pick up cloth": lambda s, t: resting(s, "cloth", t) and s.held is None,
    "wipe table": lambda s, t: held(s, "cloth") and dirt_left(s) > 0,
    "place cloth on table": lambda s, t: held(s, "cloth"),
}

EFFECTS = {
    "pick up bottle": lambda s, t: lifted(s, "bottle", t),
    "pour juice into cup": _pour_ok,
    "place bottle on table": lambda s, t: upright(s, "bottle", t) and resting(s, "bottle", t),
    "pick up cloth": lambda s, t: lifted(s, "cloth", t),
    "wipe table": lambda s, t: held(s, "cloth") and dirt_left(s) == 0,
    "place cloth on table": lambda s, t: resting(s, "cloth", t) and tilt_deg(s, "cloth") < t.upright_deg,
}


Predicate = Callable[[Any, Thresholds], bool]  # (scene, thresholds) -> does the condition hold


class Conditions:
    """A task's measured conditions: its actions' precondition and effect predicates `(scene, t) -> bool`.

    Both simulators' `precondition`, `effect` and `condition` are one of these, so the oracle's labels are
    derived from the predicates the same way whichever the task.
    """

    def __init__(self, preconditions: Mapping[str, Predicate], effects: Mapping[str, Predicate]):
        self.preconditions = preconditions
        self.effects = effects

    def key(self, action: str) -> str:
        key = " ".join(action.lower().split())
        if key not in self.preconditions:
            raise KeyError(f"no measured conditions for action {action!r}; known: {', '.join(self.preconditions)}")
        return key

    def precondition(self, scene, action: str, t: Thresholds = DEFAULT) -> bool:
        """Does the precondition of `action` hold in the scene right now?"""
        return bool(self.preconditions[self.key(action)](scene, t))

    def effect(self, scene, action: str, t: Thresholds = DEFAULT) -> bool:
        """Does the effect of `action` hold in the scene right now?"""
        return bool(self.effects[self.key(action)](scene, t))

    def condition(self, scene, action: str, t: Thresholds = DEFAULT) -> str:
        """The oracle's 3-class state for `action`: 'effect', 'precondition' or 'unsatisfied'.

        Effect wins when both hold (e.g. after placing the bottle, its pick-up precondition holds too, but
        for `place bottle on table` the state is its effect).
        """
        if self.effect(scene, action, t):
            return "effect"
        if self.precondition(scene, action, t):
            return "precondition"
        return "unsatisfied"


_CONDITIONS = Conditions(PRECONDITIONS, EFFECTS)
_key = _CONDITIONS.key
precondition = _CONDITIONS.precondition
effect = _CONDITIONS.effect
condition = _CONDITIONS.condition


def events_since(scene, tick: int) -> list[str]:
    """The texts of the scene's events logged at `tick` or later."""
    return [text for (when, text) in scene.state.events if when >= tick]


def diagnose(scene, action: str, precondition_met: bool, since_tick: int = 0, t: Thresholds = DEFAULT) -> str:
    """Failure kind of a failed `action` from the sim state and the events since `since_tick`."""
    key = _key(action)
    events = events_since(scene, since_tick)
    pushed = any(e.startswith("push") for e in events)
    dropped = any(e.startswith("dropped") for e in events)
    if not precondition_met:
        if dropped:
            return "drop"
        if key == "pour juice into cup" and not present(scene, "cup"):
            return "cup_missing"
        return "missing_object"
    if key in ("pick up bottle", "pick up cloth"):
        obj = key.split()[-1]
        if not present(scene, obj):
            return "missing_object"
        if obj == "bottle" and toppled(scene, obj, t):
            return "knocked_over"
        if dropped or (any(e == f"grasp {obj}" for e in events) and not held(scene, obj)):
            return "drop"
        return "pushed" if pushed else "grasp_miss"
    if key == "pour juice into cup":
        if not present(scene, "cup"):
            return "cup_missing"
        if not held(scene, "bottle"):
            return "drop"
        return "pushed" if pushed else "spill"
    if key == "place bottle on table":
        if dropped:
            return "drop"
        if present(scene, "bottle") and not upright(scene, "bottle", t):
            return "topple"
        return "pushed" if pushed else "failure"
    if key == "wipe table":
        if not held(scene, "cloth"):
            return "drop"
        return "pushed" if pushed else "dirt_left"
    if key == "place cloth on table":
        if dropped:
            return "drop"
        return "pushed" if pushed else "failure"
    return "failure"
