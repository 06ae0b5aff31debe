"""What the hand holds: grasping what is measured between the fingers, carrying it, letting it go.

A held object is carried rigidly with the hand (an ideal grasp constraint), so nothing swings;
releasing it hands it back to the physics with the hand's velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .arm import FINGER_OPEN
from .assets import BOTTLE, CLOTH
from .geometry import compose, relative, rotate


@dataclass(frozen=True)
class Graspable:
    """How an object is grasped: `between(local, quat, finger_axis)` says whether the grasp point (`local`,
    in the object's base frame) holds it, the fingers along `finger_axis`; `finger` is the per-finger
    opening the fingers close to on it."""

    between: Callable[[np.ndarray, np.ndarray, np.ndarray], bool]
    finger: float


class Grasp:
    """The grasp constraint of one scene (the held object itself is in `scene.state`).

    `graspables` maps each object that can be grasped to the test that it lies between the fingers and the
    finger opening it is held at; they are tried in their order.
    """

    def __init__(self, scene, graspables: dict[str, Graspable] | None = None):
        self.scene = scene
        self.graspables = BARTENDING_GRASPABLES if graspables is None else graspables

    def attach(self, name: str, finger: float) -> None:
        """Hold `name` where it is now, the fingers closed to `finger`."""
        s = self.scene
        body = s.bodies[name]
        ee_pos, ee_quat = s.arm.ee_pose()
        obj_pos, obj_quat = s.pose(name)
        s.state.held = name
        s.state.held_rel = relative(ee_pos, ee_quat, obj_pos, obj_quat)
        s.state.ever_held.add(name)
        s.arm.close_on(finger)
        s.p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=s.client)

    def between_fingers(self) -> str | None:
        """Which object (if any) lies between the open fingers right now (measured geometry)."""
        s = self.scene
        ee_pos, ee_quat = s.arm.ee_pose()
        finger_axis = rotate(ee_quat, [0, 1, 0])
        for name, graspable in self.graspables.items():
            if name not in s.bodies or s.state.held == name:
                continue
            pos, quat = s.pose(name)
            local, _ = relative(pos, quat, ee_pos, [0, 0, 0, 1])
            if graspable.between(local, quat, finger_axis):
                return name
        return None

    def close_and_grasp(self) -> str | None:
        """Close the fingers; if an object is between them it is grasped. Returns what was grasped."""
        name = self.between_fingers()
        if name is None:
            self.scene.arm.set_gripper(0.0)
            return None
        self.attach(name, self.graspables[name].finger)
        self.scene.state.events.append((self.scene.state.tick, f"grasp {name}"))
        return name

    def release(self, open_gripper: bool = True) -> str | None:
        """Let go of the held object (it keeps the hand's current velocity)."""
        st = self.scene.state
        name = st.held
        st.held = None
        st.held_rel = None
        if open_gripper:
            self.scene.arm.set_gripper(FINGER_OPEN)
        if name is not None:
            st.events.append((st.tick, f"release {name}"))
        return name

    def carry(self, velocity: np.ndarray) -> None:
        """Move the held object with the hand, moving at `velocity` (m/s)."""
        s, st = self.scene, self.scene.state
        if st.held is None or st.held not in s.bodies:
            return
        ee_pos, ee_quat = s.arm.ee_pose()
        pos, quat = compose(ee_pos, ee_quat, *st.held_rel)
        s.place(st.held, pos, quat)
        s.p.resetBaseVelocity(s.bodies[st.held], list(velocity), [0, 0, 0], physicsClientId=s.client)


def _bottle_between(local: np.ndarray, quat, finger_axis: np.ndarray) -> bool:
    """The grasp point (`local`, in the bottle's frame) is on the bottle's axis, fingers across it."""
    radial = math.hypot(local[0], local[1])
    across = abs(float(np.dot(finger_axis, rotate(quat, [0, 0, 1]))))
    return radial < 0.018 and 0.03 < local[2] < BOTTLE.body_height - 0.01 and across < 0.5


def _cloth_between(local: np.ndarray, quat, finger_axis: np.ndarray) -> bool:
    """The grasp point (`local`, in the cloth's frame) is over the cloth, fingers across its width."""
    aligned = abs(float(np.dot(finger_axis, rotate(quat, [0, 1, 0]))))
    return (
        abs(local[0]) < CLOTH.length / 2 - 0.01
        and abs(local[1]) < 0.015
        and -0.005 < local[2] < CLOTH.thickness + 0.02
        and aligned > 0.85
    )


BARTENDING_GRASPABLES: dict[str, Graspable] = {
    "bottle": Graspable(_bottle_between, BOTTLE.radius),
    "cloth": Graspable(_cloth_between, CLOTH.width / 2),
}
