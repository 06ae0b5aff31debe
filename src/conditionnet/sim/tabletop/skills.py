"""The tabletop skills: pick up, pour, place, push, put in and put on, each with a pre, core and effect phase.

They are built from the bartending skills' parts (`sim.skills`: `Leg`, `Skill`, the grasp, release and pour
legs): straight-line legs planned from the world as it is when a motion starts, so a skill created again
after a failure re-plans (re-grasp after a drop, push again from where the block stopped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..arm import FINGER_OPEN, HOME_Q, SIDE_Q
from ..assets import TABLE_TOP_Z
from ..geometry import quat_from_axis_angle, quat_mul, rotate
from ..poses import SIDE_QUAT, backed_off
from ..skills import CommonParams, Leg, Skill, aimed, assemble, grasp_legs, pour_phases, release_legs, side_release_legs
from . import poses
from .assets import BLOCK, BOX, BOXES, CUP_OUTER
from .config import TASK


@dataclass(frozen=True)
class TabletopParams(CommonParams):
    """Knobs of a tabletop skill execution: the common ones (`sim.skills.CommonParams`), the push's and the put's."""

    push_fraction: float = 1.0  # how much of the way to the mark the push stroke goes (< 1 short, > 1 past)
    put_offset: tuple[float, float] = (0.0, 0.0)  # aim the put this far off its target (m)


def parse_action(text: str) -> tuple[str, tuple[str, ...]]:
    """'put cube in box' -> ('put', ('cube', 'box')); raises ValueError for unknown text."""
    words = " ".join(str(text).lower().split())
    if words.startswith("pick up "):
        return "pick up", (words[len("pick up ") :],)
    for verb, joint in (("pour", " into "), ("place", " on "), ("push", " to "), ("put", " in "), ("put", " on ")):
        if words.startswith(verb + " ") and joint in words:
            a, b = words[len(verb) + 1 :].split(joint, 1)
            return verb, (a, b)
    raise ValueError(
        f"unknown action {text!r}: expected 'pick up O', 'pour O into O', 'place O on O', 'push O to O', "
        "'put O in O' or 'put O on O'"
    )


class TabletopSkillLibrary:
    """Creates tabletop skills from canonical action text; `create()` returns a fresh, unplanned skill."""

    ACTIONS = TASK

    def __init__(self, default_params: TabletopParams | None = None):
        self.default_params = default_params or TabletopParams()

    def actions(self) -> tuple[str, ...]:
        return self.ACTIONS

    def create(self, action: str, scene, params: TabletopParams | None = None, **overrides) -> Skill:
        text = " ".join(action.lower().split())
        if text not in BUILDERS:
            raise ValueError(f"no skill for {action!r}; available: {', '.join(self.ACTIONS)}")
        verb, objects = parse_action(text)
        prm = params or self.default_params
        if overrides:
            prm = replace(prm, **overrides)
        return assemble(scene, text, verb, objects, prm, BUILDERS[text])


# ---------------------------------------------------------------- skill definitions

CLEAR_HEIGHT = 0.22  # a hand below this (over the table top) rises to it before an approach


def _rise(scene) -> list[Leg]:
    """Straight up to CLEAR_HEIGHT first if the hand is low: a joint-space approach from a low hand (after a
    put, a push, a place) sweeps the wrist through whatever stands between (the bowl, the cup)."""
    pos, quat = scene.arm.commanded_pose()
    if pos[2] >= TABLE_TOP_Z + CLEAR_HEIGHT - 0.04:
        return []
    side = abs(float(rotate(quat, [0, 0, 1])[2])) < 0.5  # the hand points sideways, not down
    return [Leg(3, (np.array([pos[0], pos[1], TABLE_TOP_Z + CLEAR_HEIGHT]), quat), rest=SIDE_Q if side else HOME_Q)]


def _pick_cup(prm: TabletopParams):
    def pre(scene):
        start = backed_off(poses.cup_side_grasp(scene))
        # joint-space to above the pre-grasp pose, then down to it: the wrist never passes low over the table
        return _rise(scene) + [
            Leg(prm.approach_ticks - 4, poses.lifted(start, 0.12), rest=SIDE_Q, finger=FINGER_OPEN, joint_space=True),
            Leg(4, start, rest=SIDE_Q),
        ]

    def core(scene):
        return grasp_legs(aimed(scene, poses.cup_side_grasp(scene), prm), CUP_OUTER, SIDE_Q, poses.LIFT_HEIGHT)

    return pre, core


def _pick_box(name: str):
    def build(prm: TabletopParams):
        def pre(scene):
            above = poses.lifted(poses.box_top_grasp(scene, name), 0.12)
            return _rise(scene) + [Leg(prm.approach_ticks, above, rest=HOME_Q, finger=FINGER_OPEN, joint_space=True)]

        def core(scene):
            grasp = aimed(scene, poses.box_top_grasp(scene, name), prm)
            return grasp_legs(grasp, BOXES[name].half[1], HOME_Q, poses.LIFT_HEIGHT)

        return pre, core

    return build


def _pour(prm: TabletopParams):
    return pour_phases(prm, poses.pour_pose, poses.bowl_position)


def _tilted(quat, prm: TabletopParams, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    """The hand turned about `axis` (world) by the release tilt: what it holds is let go at that tilt."""
    return quat_mul(quat_from_axis_angle(axis, math.radians(prm.release_tilt_deg)), quat)


def _place_cup(prm: TabletopParams):
    def pre(scene):
        spot, _ = _spot(scene, "cup_place")
        above = poses.base_at(scene, spot + np.array([0, 0, prm.approach_height]), SIDE_QUAT)
        return [Leg(prm.approach_ticks, above, rest=SIDE_Q, joint_space=True)]

    def core(scene):
        spot, _ = _spot(scene, "cup_place")
        # tilted about the finger axis, the cup's top away from the palm: tilted towards a finger, the open
        # finger props it up again as it falls
        away = _tilted(SIDE_QUAT, replace(prm, release_tilt_deg=abs(prm.release_tilt_deg)), axis=(0.0, 1.0, 0.0))
        return side_release_legs(poses.base_at(scene, spot + np.array([0, 0, prm.release_height]), away))

    return pre, core


def _spot(scene, key: str) -> tuple[np.ndarray, float]:
    x, y, yaw = scene.layout[key]
    return np.array([x, y, TABLE_TOP_Z]), yaw


# Fingers half open for the push: two contacts 4-5 cm apart on the block's 6 cm face hold it square to the
# stroke (closed fingers, one contact, let it turn and slide off the line)
PUSH_FINGER = 0.022


def _push(prm: TabletopParams):
    def pre(scene):
        start, end = poses.push_line(scene)
        quat = poses.push_quat(start, end)
        return _rise(scene) + [
            Leg(prm.approach_ticks - 4, (start + np.array([0, 0, 0.08]), quat), rest=HOME_Q, joint_space=True),
            Leg(4, (start, quat), rest=HOME_Q, finger=PUSH_FINGER),
        ]

    def core(scene):
        start, end = poses.push_line(scene)
        quat = poses.push_quat(start, end)
        stop = start + prm.push_fraction * (end - start)
        return [
            Leg(16, (stop, quat), rest=HOME_Q),
            Leg(3, None, rest=HOME_Q),
            Leg(5, (stop + np.array([0, 0, 0.10]), quat), rest=HOME_Q),
        ]

    return pre, core


def _put(name: str, target: str):
    def surface(scene) -> np.ndarray:
        """Where the held object's base goes: on the box floor's rim height, or on the block's top."""
        pos, quat = poses.object_pose(scene, target)
        height = BOX.height + 0.015 if target == "box" else 2 * BLOCK.half[2]
        return pos + rotate(quat, [0.0, 0.0, height])

    def build(prm: TabletopParams):
        offset = np.array([prm.put_offset[0], prm.put_offset[1], 0.0])

        def pre(scene):
            above = surface(scene) + offset + np.array([0, 0, prm.approach_height])
            return [Leg(prm.approach_ticks, poses.base_at(scene, above, poses.held_top_quat(scene)), joint_space=True)]

        def core(scene):
            quat = _tilted(poses.held_top_quat(scene), prm)
            down = poses.base_at(scene, surface(scene) + offset + np.array([0, 0, prm.release_height]), quat)
            return release_legs(down, HOME_Q) + [Leg(6, poses.lifted(down, 0.12), rest=HOME_Q)]

        return pre, core

    return build


BUILDERS = {
    "pick up cup": _pick_cup,
    "pour balls into bowl": _pour,
    "place cup on table": _place_cup,
    "push block to mark": _push,
    "pick up cube": _pick_box("cube"),
    "put cube in box": _put("cube", "box"),
    "pick up brick": _pick_box("brick"),
    "put brick on block": _put("brick", "block"),
}
