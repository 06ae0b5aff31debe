"""Where the hand goes in the tabletop task, computed from the CURRENT object poses.

Poses are (position, quaternion) of the Panda's grasp target (between the fingertips). The cup is grasped
from the side and poured like the bartending bottle (`sim.poses.SIDE_QUAT`, rolled about the approach
axis); cube and brick are grasped from above, the fingers across their narrow side; the block is pushed
by the closed fingers, the hand pointing down.
"""

from __future__ import annotations

import math

import numpy as np

from ..assets import TABLE_TOP_Z
from ..geometry import quat_conj, quat_from_axis_angle, quat_mul, rotate
from ..poses import APPROACH_AXIS, DOWN_QUAT, SIDE_QUAT, _wrap_half_turn, top_pose
from ..poses import lifted as lifted  # the tabletop skills and stages lift through this module
from .assets import BLOCK, BOWL, BOXES, CUP, CUP_GRASP_HEIGHT
from .layout import PUSH_AXIS

Pose = tuple[np.ndarray, np.ndarray]
LIFT_HEIGHT = 0.15
POUR_TILT = math.radians(115)
PUSH_HEIGHT = 0.022  # fingertips this far above the table push the block at about its centre of mass
FINGER_REACH = 0.009  # the block ends this far ahead of the grasp target, its slide included (measured)
PUSH_CLEARANCE = 0.012  # the fingers come down this far behind the block


def object_pose(scene, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The object's current pose, or its layout spot if it is missing (the robot acts blind)."""
    if scene.has(name):
        return scene.pose(name)
    x, y, yaw = scene.layout[name]
    return np.array([x, y, TABLE_TOP_Z]), quat_from_axis_angle([0, 0, 1], yaw)


def cup_side_grasp(scene) -> Pose:
    pos, quat = object_pose(scene, "cup")
    return pos + rotate(quat, [0, 0, 1]) * CUP_GRASP_HEIGHT, SIDE_QUAT.copy()


def _finger_yaw(name: str, quat) -> float:
    """The hand yaw whose fingers close across the object's narrowest horizontal side, seen from above (a
    cube or brick may lie on any face after a fall)."""
    half = BOXES[name].half
    axes = [rotate(quat, np.eye(3)[k]) for k in range(3)]
    flat = [k for k in range(3) if abs(axes[k][2]) < 0.5] or [1]
    axis = axes[min(flat, key=lambda k: half[k])]
    # fingers of a down-pointing hand at yaw psi lie along (sin psi, -cos psi): solve for psi
    return _wrap_half_turn(math.atan2(axis[1], axis[0]) + math.pi / 2)


def box_top_grasp(scene, name: str) -> Pose:
    """Top grasp of cube or brick at its centre, the fingers across its narrowest horizontal side."""
    pos, quat = object_pose(scene, name)
    centre = pos + rotate(quat, [0, 0, BOXES[name].half[2]])
    return top_pose(centre, _finger_yaw(name, quat))


def held_offset(scene, hand_quat) -> np.ndarray:
    """Where the held object's base is in the hand's frame (a nominal grasp when nothing is held)."""
    if scene.state.held_rel is not None:
        return scene.state.held_rel[0]
    name = "cup" if np.allclose(np.abs(hand_quat), np.abs(SIDE_QUAT), atol=0.3) else "cube"
    down = CUP_GRASP_HEIGHT if name == "cup" else BOXES["cube"].half[2]
    return rotate(quat_conj(hand_quat), [0.0, 0.0, -down])


def base_at(scene, target, hand_quat) -> Pose:
    """Hand pose that puts the held object's base at `target` with the hand at `hand_quat`."""
    return np.asarray(target, float) - rotate(hand_quat, held_offset(scene, hand_quat)), np.asarray(hand_quat)


def held_top_quat(scene) -> np.ndarray:
    """A down-pointing hand keeps the yaw it grasped with (the object stays square to the hand)."""
    return scene.arm.commanded_pose()[1] if scene.state.held is not None else DOWN_QUAT.copy()


# ---------------------------------------------------------------- pour
def pour_direction(scene) -> float:
    """+1 when the balls flow towards world +y (the cup is held on the bowl's -y side)."""
    bowl = object_pose(scene, "bowl")[0]
    return 1.0 if scene.layout["cup"][1] < bowl[1] else -1.0


def bowl_position(scene) -> np.ndarray:
    return object_pose(scene, "bowl")[0]


def pour_pose(scene, fraction: float, offset=(0.0, 0.0), bowl=None) -> Pose:
    """Hand pose at `fraction` (0 upright .. 1 fully tilted) of the pour over the bowl.

    The cup's rim centre moves on a straight line to a point above the bowl (a little short, towards the
    cup's side, so the balls leaving over the lip land near the middle) while the wrist rolls about the
    approach axis; `offset` shifts the aim (an off-target pour).
    """
    d = pour_direction(scene)
    bowl = bowl_position(scene) if bowl is None else np.asarray(bowl, float)
    rim_target = np.array([bowl[0] + offset[0], bowl[1] + offset[1] - d * 0.035, TABLE_TOP_Z + BOWL.height + 0.07])
    r = np.array([0.0, 0.0, CUP.height - CUP_GRASP_HEIGHT])
    sign = -d  # rolling about +x by a positive angle sends the cup's top to -y

    def roll(theta):
        return quat_from_axis_angle(APPROACH_AXIS, sign * theta)

    start_hand = rim_target - rotate(roll(POUR_TILT), r)
    q = roll(POUR_TILT * fraction)
    rim = (start_hand + r) + fraction * (rim_target - (start_hand + r))
    return rim - rotate(q, r), quat_mul(q, SIDE_QUAT)


# ---------------------------------------------------------------- push
def push_line(scene) -> tuple[np.ndarray, np.ndarray]:
    """Where the fingers start (behind the block) and end (the block on the mark), on the line from the
    block to the mark: along the push axis for a block where it was laid out, and back towards the mark
    for one a push left beside it."""
    block, _ = object_pose(scene, "block")
    mark = scene.mark()
    to_mark = (mark - block) * np.array([1.0, 1.0, 0.0])
    along = to_mark / np.linalg.norm(to_mark) if np.linalg.norm(to_mark) > 0.02 else PUSH_AXIS
    back = BLOCK.half[0] + FINGER_REACH
    start = block - along * (back + PUSH_CLEARANCE)
    end = mark - along * back
    start[2] = end[2] = TABLE_TOP_Z + PUSH_HEIGHT
    return start, end


def push_quat(start, end) -> np.ndarray:
    """The hand pointing down, its fingers side by side across the stroke from `start` to `end`."""
    d = np.asarray(end, float) - np.asarray(start, float)
    # a down-pointing hand at yaw psi has its fingers along (sin psi, -cos psi), across (cos psi, sin psi)
    return top_pose([0, 0, 0], math.atan2(d[1], d[0]))[1]
