"""The skill library of the paper: pick up, pour, place, wipe, each with a pre, core and effect phase.

A skill's pre (approach) and core motions are sequences of straight-line segments in Cartesian space
(position lerp, orientation slerp), executed one control tick per `step()`. Targets are computed from
the scene's CURRENT state when a motion starts (lazily, on its first step), so creating the same skill
again after a failure re-plans against the world as it is (re-grasp after a drop, wipe again, ...).

    lib = SkillLibrary()
    skill = lib.create("pick up bottle", scene)
    while not skill.pre.step(): frames.append(scene.render())     # one tick per call
    while not skill.core.step(): ...
    for _ in range(skill.effect_ticks): scene.tick()
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import poses
from .arm import FINGER_OPEN, HOME_Q, SIDE_Q
from .assets import BOTTLE, CLOTH, TABLE_TOP_Z
from .geometry import quat_from_axis_angle, quat_mul, slerp
from .layout import WIPE_HALF
from .scene import BartendingScene

Pose = tuple[np.ndarray, np.ndarray]
VERBS = ("pick up", "pour", "place", "wipe")


@dataclass(frozen=True)
class CommonParams:
    """The knobs both simulators' skills have, read by the parts they share (`assemble`, `aimed`,
    `pour_phases`); the defaults are the nominal (successful) behaviour.

    The failure injector sets some of these to make an execution go wrong in a physical way.
    """

    approach_ticks: int = 12
    effect_ticks: int = 10
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # aim the grasp this far off (m)
    pour_offset: tuple[float, float] = (0.0, 0.0)  # aim the pour this far off what is poured into (m)
    pour_hold_ticks: int = 10
    release_tilt_deg: float = 0.0  # tilt of the held object when it is let go
    release_height: float = 0.003  # height of its base above the surface it is set on at release
    approach_height: float = 0.12  # height above the target at the end of a place's approach


@dataclass(frozen=True)
class SkillParams(CommonParams):
    """Knobs of a bartending skill execution: the common ones and the wipe's."""

    wipe_offset: tuple[float, float] = (0.0, 0.0)  # shift of the wiping strokes (m)
    wipe_strokes: int = 4
    wipe_stroke_fraction: float = 1.0  # < 1: shortened strokes


@dataclass
class Leg:
    """One straight-line piece of a motion: `ticks` ticks from the previous pose to `target`."""

    ticks: int
    target: Pose | None = None  # None: hold position
    joint_space: bool = False  # interpolate joint angles to the IK solution of `target` (approaches)
    pose_fn: Callable[[float], Pose] | None = None  # alternative: an explicit path over [0, 1]
    rest: tuple[float, ...] = HOME_Q
    finger: float | None = None
    on_end: Callable[[BartendingScene], None] | None = None


class Motion:
    """A steppable, cancellable motion made of `Leg`s, planned when it first steps."""

    def __init__(self, scene: BartendingScene, name: str, plan: Callable[[BartendingScene], list[Leg]]):
        self.scene = scene
        self.name = name
        self._plan = plan
        self._legs: list[Leg] | None = None
        self._leg = 0
        self._tick_in_leg = 0
        self._start: Pose | None = None
        self.ticks = 0
        self.done = False
        self.cancelled = False

    @property
    def planned(self) -> bool:
        return self._legs is not None

    def total_ticks(self) -> int:
        """Number of ticks of the whole motion (plans it if needed)."""
        self._ensure_plan()
        return sum(leg.ticks for leg in self._legs)

    def _ensure_plan(self) -> None:
        if self._legs is None:
            self._legs = [leg for leg in self._plan(self.scene) if leg.ticks > 0]
            self._start = self.scene.arm.commanded_pose()

    def cancel(self) -> None:
        """Stop here; the arm holds its current commanded pose."""
        self.cancelled = True
        self.done = True

    def step(self) -> bool:
        """Advance one control tick (commands the arm, then `scene.tick()`); True once finished."""
        if self.done:
            return True
        self._ensure_plan()
        if not self._legs:
            self.done = True
            return True
        leg = self._legs[self._leg]
        alpha = (self._tick_in_leg + 1) / leg.ticks
        if leg.joint_space and leg.target is not None:
            if self._tick_in_leg == 0:
                self._q_from = self.scene.arm_joints()
                self._q_to = self.scene.solve_ik(leg.target[0], leg.target[1], leg.rest)
            q = self._q_from + alpha * (self._q_to - self._q_from)
            self.scene.command_joints(q)
            pos, quat = leg.target
            return self._advance(leg, pos, quat)
        if leg.pose_fn is not None:
            pos, quat = leg.pose_fn(alpha)
        elif leg.target is not None:
            p0, q0 = self._start
            p1, q1 = leg.target
            pos, quat = p0 + alpha * (np.asarray(p1) - p0), slerp(q0, q1, alpha)
        else:
            pos, quat = self._start
        self.scene.command(pos, quat, rest=leg.rest, finger=None)
        return self._advance(leg, pos, quat)

    def _advance(self, leg: Leg, pos, quat) -> bool:
        if leg.finger is not None:
            f0 = self.scene.arm.finger
            self.scene.set_gripper(f0 + (leg.finger - f0) * (1.0 / max(1, leg.ticks - self._tick_in_leg)))
        self.scene.tick()
        self.ticks += 1
        self._tick_in_leg += 1
        if self._tick_in_leg >= leg.ticks:
            if leg.on_end is not None:
                leg.on_end(self.scene)
            self._start = (np.asarray(pos, float), np.asarray(quat, float))
            self._leg += 1
            self._tick_in_leg = 0
            if self._leg >= len(self._legs):
                self.done = True
        return self.done

    def run(self, on_tick: Callable[[], None] | None = None) -> int:
        """Step to the end, calling `on_tick` after every tick; returns the ticks taken."""
        n = 0
        while not self.done:
            self.step()
            n += 1
            if on_tick is not None:
                on_tick()
        return n


@dataclass
class Skill:
    """One executable action: `pre` and `core` motions plus `effect_ticks` still frames."""

    action: str
    verb: str
    objects: tuple[str, ...]
    pre: Motion
    core: Motion
    effect_ticks: int
    params: CommonParams = field(default_factory=SkillParams)

    phases = ("pre", "core", "post")

    def motion(self, phase: str) -> Motion | None:
        return {"pre": self.pre, "core": self.core}.get(phase)

    def cancel(self) -> None:
        self.pre.cancel()
        self.core.cancel()

    def hold(self) -> None:
        """One effect-phase tick: no motion, the world keeps simulating."""
        self.pre.scene.tick()


def parse_action(text: str) -> tuple[str, tuple[str, ...]]:
    """'pour juice into cup' -> ('pour', ('juice', 'cup')); raises ValueError for unknown text."""
    words = " ".join(str(text).lower().split())
    if words.startswith("pick up "):
        return "pick up", (words[len("pick up ") :],)
    if words.startswith("pour ") and " into " in words:
        a, b = words[len("pour ") :].split(" into ", 1)
        return "pour", (a, b)
    if words.startswith("place ") and " on " in words:
        a, b = words[len("place ") :].split(" on ", 1)
        return "place", (a, b)
    if words.startswith("wipe "):
        return "wipe", (words[len("wipe ") :],)
    raise ValueError(f"unknown action {text!r}: expected 'pick up O', 'pour O into O', 'place O on O', 'wipe O'")


class SkillLibrary:
    """Creates skills from canonical action text; `create()` returns a fresh, unplanned skill."""

    ACTIONS = (
        "pick up bottle",
        "pour juice into cup",
        "place bottle on table",
        "pick up cloth",
        "wipe table",
        "place cloth on table",
    )

    def __init__(self, default_params: SkillParams | None = None):
        self.default_params = default_params or SkillParams()

    def actions(self) -> tuple[str, ...]:
        return self.ACTIONS

    def create(self, action: str, scene: BartendingScene, params: SkillParams | None = None, **overrides) -> Skill:
        verb, objects = parse_action(action)
        prm = params or self.default_params
        if overrides:
            prm = replace(prm, **overrides)
        builder = {
            ("pick up", ("bottle",)): _pick_bottle,
            ("pour", ("juice", "cup")): _pour,
            ("place", ("bottle", "table")): _place_bottle,
            ("pick up", ("cloth",)): _pick_cloth,
            ("wipe", ("table",)): _wipe,
            ("place", ("cloth", "table")): _place_cloth,
        }.get((verb, objects))
        if builder is None:
            raise ValueError(f"no skill for {action!r}; available: {', '.join(self.ACTIONS)}")
        return assemble(scene, " ".join(action.lower().split()), verb, objects, prm, builder)


def assemble(scene, text: str, verb: str, objects: tuple[str, ...], prm, builder) -> Skill:
    """The skill `builder(prm)` plans (a (pre, core) pair of planners), its motions named after `text`.

    Both simulators' libraries build their skills here, so a skill is stepped the same whichever task it is.
    """
    pre_plan, core_plan = builder(prm)
    return Skill(
        action=text,
        verb=verb,
        objects=objects,
        pre=Motion(scene, f"{text}/pre", pre_plan),
        core=Motion(scene, f"{text}/core", core_plan),
        effect_ticks=prm.effect_ticks,
        params=prm,
    )


# ---------------------------------------------------------------- parts shared by both simulators' skills
def grasp_end(scene) -> None:
    scene.close_gripper_and_grasp()


def release_end(scene) -> None:
    scene.release(open_gripper=True)


def aimed(scene, pose: Pose, prm) -> Pose:
    """`pose` shifted by the plan's grasp offset and any pending `offset_next_grasp`."""
    off = np.asarray(prm.grasp_offset) + scene.take_grasp_offset()
    return pose[0] + off, pose[1]


def grasp_legs(grasp: Pose, finger: float, rest: tuple[float, ...], lift: float) -> list[Leg]:
    """A pick-up's core: into `grasp`, close the fingers to `finger` and grasp, then `lift` straight up."""
    return [
        Leg(6, grasp, rest=rest),
        Leg(3, None, rest=rest, finger=finger, on_end=grasp_end),
        Leg(8, poses.lifted(grasp, lift), rest=rest),
    ]


def release_legs(down: Pose, rest: tuple[float, ...]) -> list[Leg]:
    """Down to `down`, then open the fingers and let go of what the hand holds."""
    return [Leg(6, down, rest=rest), Leg(2, None, rest=rest, finger=FINGER_OPEN, on_end=release_end)]


def side_release_legs(down: Pose) -> list[Leg]:
    """`release_legs` for an object held from the side: the open hand backs out from around it along its
    approach, then rises, rather than lifting the fingers through it."""
    hand_after = poses.backed_off(down, 0.10)
    return release_legs(down, SIDE_Q) + [
        Leg(4, hand_after, rest=SIDE_Q),
        Leg(4, poses.lifted(hand_after, 0.12), rest=SIDE_Q),
    ]


def pour_phases(prm, pour_pose: Callable[..., Pose], target: Callable[[Any], np.ndarray]):
    """A pour's (pre, core): to `pour_pose(scene, 0, offset)`, then tilt in, hold and tilt back.

    `pour_pose(scene, fraction, offset, at)` tilts about `at`, the place of what is poured into: `target(scene)`
    when the pour begins, frozen, so the hand does not chase a cup or bowl that moves.
    """

    def pre(scene):
        return [Leg(prm.approach_ticks, pour_pose(scene, 0.0, prm.pour_offset), rest=SIDE_Q, joint_space=True)]

    def core(scene):
        at = target(scene)

        def tilt(a):
            return pour_pose(scene, a, prm.pour_offset, at)

        return [
            Leg(8, pose_fn=tilt, rest=SIDE_Q),
            Leg(prm.pour_hold_ticks, pose_fn=lambda a: tilt(1.0), rest=SIDE_Q),
            Leg(8, pose_fn=lambda a: tilt(1.0 - a), rest=SIDE_Q),
        ]

    return pre, core


# ---------------------------------------------------------------- skill definitions
def _pick_bottle(prm: SkillParams):
    def pre(scene):
        grasp = poses.bottle_side_grasp(scene)
        # a redo after a drop starts with the hand over the dropped bottle: out of its way first
        clear = [
            Leg(2, waypoint, rest=SIDE_Q, finger=FINGER_OPEN)
            for waypoint in poses.clear_of_bottle(scene, scene.ee_pose())
        ]
        return clear + [
            Leg(prm.approach_ticks, poses.backed_off(grasp), rest=SIDE_Q, finger=FINGER_OPEN, joint_space=True)
        ]

    def core(scene):
        return grasp_legs(aimed(scene, poses.bottle_side_grasp(scene), prm), BOTTLE.radius, SIDE_Q, poses.LIFT_HEIGHT)

    return pre, core


def _pour(prm: SkillParams):
    return pour_phases(prm, poses.pour_pose, poses.cup_position)


def _place_bottle(prm: SkillParams):
    def release_quat(scene):
        tilt = math.radians(prm.release_tilt_deg)
        return quat_mul(quat_from_axis_angle([1, 0, 0], tilt), poses.SIDE_QUAT)

    def pre(scene):
        spot, _ = poses.table_spot(scene, "bottle_place")
        above = poses.place_pose(scene, spot + np.array([0, 0, prm.approach_height]), poses.SIDE_QUAT)
        return [Leg(prm.approach_ticks, above, rest=SIDE_Q, joint_space=True)]

    def core(scene):
        spot, _ = poses.table_spot(scene, "bottle_place")
        return side_release_legs(
            poses.place_pose(scene, spot + np.array([0, 0, prm.release_height]), release_quat(scene))
        )

    return pre, core


def _pick_cloth(prm: SkillParams):
    def pre(scene):
        grasp = poses.cloth_top_grasp(scene)
        return [Leg(prm.approach_ticks, poses.lifted(grasp, 0.12), rest=HOME_Q, finger=FINGER_OPEN, joint_space=True)]

    def core(scene):
        return grasp_legs(aimed(scene, poses.cloth_top_grasp(scene), prm), CLOTH.width / 2, HOME_Q, poses.LIFT_HEIGHT)

    return pre, core


def _wipe_quat(scene) -> np.ndarray:
    """Hand orientation that lines the held cloth's long side up with world x."""
    _, held_q = scene.state.held_rel if scene.state.held_rel is not None else (None, None)
    if held_q is None:
        return poses.top_pose([0, 0, 0], 0.0)[1]
    # cloth yaw relative to the hand; choose the hand yaw that makes the cloth yaw zero
    rel_yaw = poses.yaw_of(quat_mul(poses.DOWN_QUAT, held_q))
    return poses.top_pose([0, 0, 0], -rel_yaw if abs(rel_yaw) < math.pi / 2 else math.pi - rel_yaw)[1]


def _wipe(prm: SkillParams):
    def strokes(scene):
        cx, cy, _ = scene.layout["wipe"]
        cx += prm.wipe_offset[0]
        cy += prm.wipe_offset[1]
        quat = _wipe_quat(scene)
        pos, _ = poses.place_pose(scene, np.array([cx, cy, TABLE_TOP_Z + 0.002]), quat)
        return pos, quat

    def pre(scene):
        pos, quat = strokes(scene)

        start = pos + np.array([0.0, -(WIPE_HALF[1] + 0.035) * prm.wipe_stroke_fraction, 0.0])
        return [
            Leg(prm.approach_ticks - 4, (start + np.array([0, 0, 0.06]), quat), rest=HOME_Q, joint_space=True),
            Leg(4, (start, quat), rest=HOME_Q),
        ]

    def core(scene):
        pos, quat = strokes(scene)

        half = (WIPE_HALF[1] + 0.035) * prm.wipe_stroke_fraction
        legs = []
        for k in range(prm.wipe_strokes):
            # alternate direction; shift slightly in x between strokes to cover the stain edges
            y = half if k % 2 == 0 else -half
            x = 0.008 * (1 if k % 4 < 2 else -1)
            legs.append(Leg(6, (pos + np.array([x, y, 0.0]), quat), rest=HOME_Q))
        last = legs[-1].target[0] if legs else pos
        legs.append(Leg(4, (last + np.array([0, 0, 0.08]), quat), rest=HOME_Q))
        return legs

    return pre, core


def _place_cloth(prm: SkillParams):
    def pre(scene):
        spot, yaw = poses.table_spot(scene, "cloth_place")
        quat = poses.top_pose(spot, _cloth_hand_yaw(scene, yaw))[1]
        above = poses.place_pose(scene, spot + np.array([0, 0, 0.1]), quat)
        return [Leg(prm.approach_ticks, above, rest=HOME_Q, joint_space=True)]

    def core(scene):
        spot, yaw = poses.table_spot(scene, "cloth_place")
        quat = poses.top_pose(spot, _cloth_hand_yaw(scene, yaw))[1]
        down = poses.place_pose(scene, spot + np.array([0, 0, prm.release_height]), quat)
        return release_legs(down, HOME_Q) + [Leg(8, poses.lifted(down, 0.15), rest=HOME_Q)]

    return pre, core


def _cloth_hand_yaw(scene, cloth_yaw: float) -> float:
    held = scene.state.held_rel
    if held is None:
        return cloth_yaw
    rel_yaw = poses.yaw_of(quat_mul(poses.DOWN_QUAT, held[1]))
    return poses._wrap_half_turn(cloth_yaw - rel_yaw)
