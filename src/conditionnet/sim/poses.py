"""Where the hand goes: grasp, pour, place and wipe poses computed from the CURRENT object poses.

Poses are (position, quaternion) of the Panda's grasp target (between the fingertips). Side grasps
approach along world +x with the fingers closing along world y; top grasps point the hand down.
"""

from __future__ import annotations

import math

import numpy as np

from .assets import BOTTLE, CLOTH, CUP, TABLE_TOP_Z
from .geometry import matrix_to_quat, quat_conj, quat_from_axis_angle, quat_mul, quat_to_matrix, rotate

LIFT_HEIGHT = 0.18  # fingers clear the bottle's top even if the grasp missed
APPROACH_BACKOFF = 0.10
POUR_TILT = math.radians(115)
# columns: ee x (down), ee y (fingers, world y), ee z (approach, world +x)
SIDE_QUAT = matrix_to_quat(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
DOWN_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # hand pointing at the table
APPROACH_AXIS = np.array([1.0, 0.0, 0.0])

Pose = tuple[np.ndarray, np.ndarray]


def top_pose(pos, yaw: float) -> Pose:
    return np.asarray(pos, float), quat_mul(quat_from_axis_angle([0, 0, 1], yaw), DOWN_QUAT)


def lifted(pose: Pose, height: float) -> Pose:
    return pose[0] + np.array([0.0, 0.0, height]), pose[1]


def backed_off(pose: Pose, distance: float = APPROACH_BACKOFF) -> Pose:
    return pose[0] - APPROACH_AXIS * distance, pose[1]


def _obj_or_layout(scene, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The object's current pose, or where it should be if it is missing (the robot acts blind)."""
    if scene.has(name):
        return scene.pose(name)
    x, y, yaw = scene.layout[name]
    return np.array([x, y, TABLE_TOP_Z]), quat_from_axis_angle([0, 0, 1], yaw)


def clear_of_bottle(scene, hand: Pose, margin: float = 0.03) -> list[Pose]:
    """Waypoints that take the hand up over the bottle's top, then back behind its pre-grasp pose.

    A bottle that slipped out of the hand lands under it, its neck between the open fingers; a
    joint-space approach from there sweeps the fingers through the neck and knocks the bottle over.
    Empty unless the hand is within 8 cm of the bottle's axis and lower than `margin` over its top.
    """
    if not scene.has("bottle"):
        return []
    grasp = bottle_side_grasp(scene)[0]
    top = scene.bottle_mouth()[0][2]
    pos, quat = np.asarray(hand[0], float), np.asarray(hand[1], float)
    # the fingers open 2 x 4 cm: a hand this close straddles the neck or touches the bottle (4-7 cm after a
    # drop; an approach from anywhere else starts 20 cm or more away)
    near = np.linalg.norm(pos[:2] - grasp[:2]) < 0.08
    if not near or pos[2] > top + margin:
        return []
    up = np.array([pos[0], pos[1], top + margin])
    back = np.array([grasp[0] - APPROACH_BACKOFF, grasp[1], top + margin])
    return [(up, quat), (back, SIDE_QUAT.copy())]


def bottle_side_grasp(scene) -> Pose:
    pos, quat = _obj_or_layout(scene, "bottle")
    up = rotate(quat, [0, 0, 1])
    return pos + up * BOTTLE.grasp_height, SIDE_QUAT.copy()


def _wrap_half_turn(yaw: float) -> float:
    """A parallel gripper is symmetric under a half turn: keep the yaw nearest the home wrist angle."""
    while yaw > math.pi / 2:
        yaw -= math.pi
    while yaw < -math.pi / 2:
        yaw += math.pi
    return yaw


def yaw_of(quat) -> float:
    m = quat_to_matrix(quat)
    return math.atan2(m[1, 0], m[0, 0])


def cloth_top_grasp(scene) -> Pose:
    pos, quat = _obj_or_layout(scene, "cloth")
    up = rotate(quat, [0, 0, 1])
    return top_pose(pos + up * (CLOTH.thickness * 0.55), _wrap_half_turn(yaw_of(quat)))


def pour_direction(scene) -> float:
    """+1 when the juice flows towards world +y (the bottle is held on the cup's -y side)."""
    cup = _obj_or_layout(scene, "cup")[0]
    bottle_y = scene.layout["bottle"][1]
    return 1.0 if bottle_y < cup[1] else -1.0


def cup_position(scene) -> np.ndarray:
    return _obj_or_layout(scene, "cup")[0]


def pour_pose(scene, fraction: float, offset=(0.0, 0.0), cup=None) -> Pose:
    """Hand pose at `fraction` (0 upright .. 1 fully tilted) of the pour over the cup.

    The mouth moves on a straight line from its upright position to a point above the cup (aimed a
    little short so the juice's exit speed carries it to the centre) while the wrist rolls about the
    approach axis; `offset` shifts the aim (an off-target pour).
    """
    d = pour_direction(scene)
    cup = cup_position(scene) if cup is None else np.asarray(cup, float)
    mouth_target = np.array([cup[0] + offset[0], cup[1] + offset[1] - d * 0.018, TABLE_TOP_Z + CUP.height + 0.055])
    r = np.array([0.0, 0.0, BOTTLE.mouth_height - BOTTLE.grasp_height])
    sign = -d  # rotating about +x by a positive angle sends the bottle's top to -y

    def rot(theta):
        return quat_from_axis_angle(APPROACH_AXIS, sign * theta)

    start_hand = mouth_target - rotate(rot(POUR_TILT), r)
    theta = POUR_TILT * fraction
    q = rot(theta)
    mouth = (start_hand + r) + fraction * (mouth_target - (start_hand + r))
    return mouth - rotate(q, r), quat_mul(q, SIDE_QUAT)


def place_pose(scene, target_pos, hand_quat) -> Pose:
    """Hand pose that puts the held object's base at `target_pos` with the hand at `hand_quat`."""
    rel_pos, _ = scene.state.held_rel if scene.state.held_rel is not None else (None, None)
    if rel_pos is None:
        # nothing held: go where the hand would be if it held the object the nominal way
        rel_pos = default_rel(scene, hand_quat)
    return np.asarray(target_pos, float) - rotate(hand_quat, rel_pos), np.asarray(hand_quat, float)


def default_rel(scene, hand_quat) -> np.ndarray:
    """Object base in the hand frame for a nominal grasp (used when the hand is empty)."""
    if np.allclose(np.abs(hand_quat), np.abs(SIDE_QUAT), atol=0.3):
        world_offset = np.array([0.0, 0.0, -BOTTLE.grasp_height])
    else:
        world_offset = np.array([0.0, 0.0, -CLOTH.thickness * 0.55])
    return rotate(quat_conj(hand_quat), world_offset)


def table_spot(scene, key: str) -> tuple[np.ndarray, float]:
    x, y, yaw = scene.layout[key]
    return np.array([x, y, TABLE_TOP_Z]), yaw
