"""Preconditions and effects of the tabletop actions, measured from the simulator's state.

Each action has a precondition and an effect predicate over object poses, contacts, what the hand holds
and where the balls are; `diagnose` names the failure kind of a failed action from the same state plus the
scene's event log. The generic predicates (present, upright, resting, held, lifted) are the bartending
scene's (`sim.measure`). These are the labels of generated data and the monitor's `--oracle`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assets import TABLE_TOP_Z
from ..geometry import relative, rotate
from ..measure import (
    DEFAULT,
    Conditions,
    Thresholds,
    events_since,
    held,
    lifted,
    particles_in,
    present,
    resting,
    toppled,
    upright,
)
from .assets import BLOCK, BOWL, BOX, BOXES
from .layout import PUSH_AXIS
from .skills import parse_action

MARK_TOLERANCE = 0.025  # the block's centre this close to the mark's (along and across the push): on it


@dataclass(frozen=True)
class BallStats:
    in_cup: int
    in_bowl: int
    outside: int  # spilled: neither in the cup nor in the bowl (settled or falling)
    total: int


def ball_stats(scene) -> BallStats:
    pts = scene.particle_positions()
    in_bowl = particles_in(scene, pts, "bowl", BOWL)
    return BallStats(scene.state.juice_left, in_bowl, len(pts) - in_bowl, scene.config.num_particles)


def mark_offset(scene) -> tuple[float, float]:
    """The block's centre from the mark's: (along the push axis, across it), metres."""
    d = scene.pose("block")[0] - scene.mark()
    across = np.cross([0.0, 0.0, 1.0], PUSH_AXIS)
    return float(np.dot(d, PUSH_AXIS)), float(np.dot(d, across))


def lying(scene, name: str) -> bool:
    """Cube or brick resting on the table on any of its faces (it may land on a side after a fall), not held."""
    if not present(scene, name) or scene.held == name or not scene.contact(name, "table"):
        return False
    pos, quat = scene.pose(name)
    centre = pos + rotate(quat, [0.0, 0.0, BOXES[name].half[2]])
    height = centre[2] - TABLE_TOP_Z
    return any(abs(height - h) < 0.006 for h in BOXES[name].half)


def _free(scene, name: str, t: Thresholds) -> bool:
    """Standing upright on the table, not held."""
    return upright(scene, name, t) and resting(scene, name, t)


def _pour_ok(scene, t: Thresholds) -> bool:
    b = ball_stats(scene)
    return (
        held(scene, "cup")
        and upright(scene, "bowl", t)
        and b.in_bowl >= t.juice_in_cup_fraction * b.total
        and b.outside <= t.spill_max_fraction * b.total
    )


def _pushable(scene, t: Thresholds) -> bool:
    """The block stands behind the mark on its push line, the hand free to push it."""
    if not _free(scene, "block", t) or scene.held is not None:
        return False
    along, across = mark_offset(scene)
    return along < -MARK_TOLERANCE and abs(across) <= MARK_TOLERANCE


def _on_mark(scene, t: Thresholds) -> bool:
    if not _free(scene, "block", t):
        return False
    along, across = mark_offset(scene)
    return abs(along) <= MARK_TOLERANCE and abs(across) <= MARK_TOLERANCE


def in_box(scene, name: str) -> bool:
    """`name` lies inside the box's walls, below their rim, not held."""
    if not (present(scene, name) and present(scene, "box")) or scene.held == name:
        return False
    local, _ = relative(*scene.pose("box"), scene.pose(name)[0], [0, 0, 0, 1])
    return max(abs(local[0]), abs(local[1])) < BOX.inner_half and -0.01 < local[2] < BOX.height


def stacked(scene, t: Thresholds = DEFAULT) -> bool:
    """The brick lies flat on the block's top, off the table, not held."""
    if not (upright(scene, "brick", t) and present(scene, "block")) or scene.held == "brick":
        return False
    local, _ = relative(*scene.pose("block"), scene.pose("brick")[0], [0, 0, 0, 1])
    top = 2 * BLOCK.half[2]
    return (
        top - 0.008 < local[2] < top + 0.012
        and max(abs(local[0]), abs(local[1])) < BLOCK.half[0] + 0.005
        and scene.contact("brick", "block")
        and not scene.contact("brick", "table")
    )


PRECONDITIONS = {
    "pick up cup": lambda s, t: _free(s, "cup", t) and s.held is None,
    "pour balls into bowl": lambda s, t: (
        held(s, "cup") and s.state.juice_left >= 0.5 * s.config.num_particles and _free(s, "bowl", t)
    ),
    "place cup on table": lambda s, t: held(s, "cup"),
    "push block to mark": _pushable,
    "pick up cube": lambda s, t: lying(s, "cube") and s.held is None,
    "put cube in box": lambda s, t: held(s, "cube") and _free(s, "box", t),
    "pick up brick": lambda s, t: lying(s, "brick") and s.held is None,
    "put brick on block": lambda s, t: held(s, "brick") and _free(s, "block", t),
}

EFFECTS = {
    "pick up cup": lambda s, t: lifted(s, "cup", t),
    "pour balls into bowl": _pour_ok,
    "place cup on table": lambda s, t: _free(s, "cup", t),
    "push block to mark": _on_mark,
    "pick up cube": lambda s, t: lifted(s, "cube", t),
    "put cube in box": lambda s, t: in_box(s, "cube") and upright(s, "box", t),
    "pick up brick": lambda s, t: lifted(s, "brick", t),
    "put brick on block": lambda s, t: stacked(s, t),
}


_CONDITIONS = Conditions(PRECONDITIONS, EFFECTS)
_key = _CONDITIONS.key
precondition = _CONDITIONS.precondition
effect = _CONDITIONS.effect
condition = _CONDITIONS.condition


def diagnose(scene, action: str, precondition_met: bool, since_tick: int = 0, t: Thresholds = DEFAULT) -> str:
    """Failure kind of a failed `action` from the sim state and the events since `since_tick`."""
    verb, objects = parse_action(_key(action))
    events = events_since(scene, since_tick)
    pushed = any(e.startswith("push") for e in events)
    dropped = any(e.startswith("dropped") for e in events)
    obj = "cup" if verb == "pour" else objects[0]  # the body the action handles (the balls are particles)
    if not precondition_met:
        return "drop" if dropped else "missing_object"
    if not present(scene, obj):
        return "missing_object"
    if verb == "pick up":
        if obj == "cup" and toppled(scene, obj, t):  # a cube or brick on another face is still graspable
            return "knocked_over"
        if dropped or (f"grasp {obj}" in events and not held(scene, obj)):
            return "drop"
        return "pushed" if pushed else "grasp_miss"
    if verb == "push":
        return _push_failure(scene, t)
    if dropped or (verb == "pour" and not held(scene, obj)):
        return "drop"
    if verb == "pour":
        return "pushed" if pushed else "spill"
    if verb == "put" and objects[1] == "box":
        return "outside_box"
    return "topple" if not upright(scene, obj, t) or verb == "put" else ("pushed" if pushed else "failure")


def _push_failure(scene, t: Thresholds) -> str:
    if not upright(scene, "block", t):
        return "topple"
    along, across = mark_offset(scene)
    if abs(across) > MARK_TOLERANCE and abs(along) <= MARK_TOLERANCE:
        return "off_line"
    return "stopped_short" if along < 0 else "overshoot"


__all__ = ["BallStats", "ball_stats", "condition", "diagnose", "effect", "in_box", "precondition", "stacked"]
