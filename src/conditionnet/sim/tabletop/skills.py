"""The tabletop skills: pick up, pour, place, push, put in and put on, each with a pre, core and effect phase.

They are built from the bartending skills' parts (`sim.skills.Leg`, `Motion`, `Skill`): straight-line legs
planned from the world as it is when a motion starts, so a skill created again after a failure re-plans
(re-grasp after a drop, push again from where the block stopped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..arm import FINGER_OPEN, HOME_Q, SIDE_Q
from ..assets import TABLE_TOP_Z
from ..geometry import quat_from_axis_angle, quat_mul, rotate
from ..poses import SIDE_QUAT, backed_off
from ..skills import Leg, Motion, Skill
from . import poses
from .assets import BLOCK, BOX, BOXES, CUP_OUTER
from .config import TASK


@dataclass(frozen=True)
class TabletopParams:
    """Knobs of a skill execution; the defaults are the nominal (successful) behaviour.

    The failure injector sets some of these to make an execution go wrong in a physical way.
    """

    approach_ticks: int = 12
    effect_ticks: int = 10
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # aim the grasp this far off (m)
    pour_offset: tuple[float, float] = (0.0, 0.0)  # aim the pour this far off the bowl (m)
    pour_hold_ticks: int = 10
    release_tilt_deg: float = 0.0  # tilt of the held object when it is let go (place, put)
    release_height: float = 0.003  # height of its base above the surface it is set on at release
    approach_height: float = 0.12  # height above the target at the end of the approach (place, put)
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
        pre_plan, core_plan = BUILDERS[text](prm)
        return Skill(
            action=text,
            verb=verb,
            objects=objects,
            pre=Motion(scene, f"{text}/pre", pre_plan),
            core=Motion(scene, f"{text}/core", core_plan),
            effect_ticks=prm.effect_ticks,
            params=prm,
        )


# ---------------------------------------------------------------- skill definitions
def _grasp_end(scene) -> None:
    scene.close_gripper_and_grasp()


def _release_end(scene) -> None:
    scene.release(open_gripper=True)


def _aimed(scene, pose, prm: TabletopParams):
    """`pose` shifted by the plan's grasp offset and any pending `offset_next_grasp`."""
    off = np.asarray(prm.grasp_offset) + scene.take_grasp_offset()
    return pose[0] + off, pose[1]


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
        grasp = _aimed(scene, poses.cup_side_grasp(scene), prm)
        return [
            Leg(6, grasp, rest=SIDE_Q),
            Leg(3, None, rest=SIDE_Q, finger=CUP_OUTER, on_end=_grasp_end),
            Leg(8, poses.lifted(grasp, poses.LIFT_HEIGHT), rest=SIDE_Q),
        ]

    return pre, core


def _pick_box(name: str):
    def build(prm: TabletopParams):
        def pre(scene):
            above = poses.lifted(poses.box_top_grasp(scene, name), 0.12)
            return _rise(scene) + [Leg(prm.approach_ticks, above, rest=HOME_Q, finger=FINGER_OPEN, joint_space=True)]

        def core(scene):
            grasp = _aimed(scene, poses.box_top_grasp(scene, name), prm)
            return [
                Leg(6, grasp, rest=HOME_Q),
                Leg(3, None, rest=HOME_Q, finger=BOXES[name].half[1], on_end=_grasp_end),
                Leg(8, poses.lifted(grasp, poses.LIFT_HEIGHT), rest=HOME_Q),
            ]

        return pre, core

    return build


def _pour(prm: TabletopParams):
    def pre(scene):
        return [Leg(prm.approach_ticks, poses.pour_pose(scene, 0.0, prm.pour_offset), rest=SIDE_Q, joint_space=True)]

    def core(scene):
        # the bowl's place is frozen when the pour begins: the hand does not chase a bowl that moves
        bowl = poses.bowl_position(scene)

        def tilt(a):
            return poses.pour_pose(scene, a, prm.pour_offset, bowl=bowl)

        return [
            Leg(8, pose_fn=tilt, rest=SIDE_Q),
            Leg(prm.pour_hold_ticks, pose_fn=lambda a: tilt(1.0), rest=SIDE_Q),
            Leg(8, pose_fn=lambda a: tilt(1.0 - a), rest=SIDE_Q),
        ]

    return pre, core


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
        down = poses.base_at(scene, spot + np.array([0, 0, prm.release_height]), away)
        hand_after = backed_off(down, 0.10)
        return [
            Leg(6, down, rest=SIDE_Q),
            Leg(2, None, rest=SIDE_Q, finger=FINGER_OPEN, on_end=_release_end),
            Leg(4, hand_after, rest=SIDE_Q),
            Leg(4, poses.lifted(hand_after, 0.12), rest=SIDE_Q),
        ]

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
            return [
                Leg(6, down, rest=HOME_Q),
                Leg(2, None, rest=HOME_Q, finger=FINGER_OPEN, on_end=_release_end),
                Leg(6, poses.lifted(down, 0.12), rest=HOME_Q),
            ]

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
