"""Setting a scene up in a task stage: the nominal world after its first k actions (objects, juice,
dirt, the arm's posture and what it holds). Set-up places things directly; it runs no motion."""

from __future__ import annotations

import math

import numpy as np

from . import assets, poses
from .arm import FINGER_OPEN, HOME_Q, SIDE_Q
from .assets import BOTTLE, CLOTH, CUP, TABLE_TOP_Z
from .config import Scenario
from .geometry import compose, quat_from_axis_angle, rotate


def build_stage(scene, sc: Scenario) -> None:
    """Put `scene` (just reset, nothing on the table) in the nominal state after `sc.stage` task actions."""
    scene.arm.reset_to(np.array(HOME_Q), FINGER_OPEN)
    _add_objects(scene, sc)
    _add_juice_and_dirt(scene, sc)
    _pose_arm(scene, sc)
    settle(scene, 30)


def table_pose(scene, key: str) -> tuple[np.ndarray, np.ndarray]:
    """The base pose of an object standing at layout spot `key`."""
    x, y, yaw = scene.layout[key]
    return np.array([x, y, TABLE_TOP_Z]), quat_from_axis_angle([0, 0, 1], yaw)


def add_object(scene, name: str, pos, quat) -> int:
    """Make the body of `name` ("bottle" | "cup" | "cloth") with its base frame at (pos, quat)."""
    p, c = scene.p, scene.client
    rgba = list(scene.colours[name]) + [1.0]
    com_pos = np.asarray(pos, float) + rotate(quat, assets.COM_OFFSET[name])
    if name == "bottle":
        body = assets.make_bottle(p, c, rgba, list(com_pos), list(quat), juice_rgb=scene.colours["juice"], fill=0.0)
        scene.juice.new_bottle()
    else:
        maker = {"cup": assets.make_cup, "cloth": assets.make_cloth}[name]
        body = maker(p, c, rgba, list(com_pos), list(quat))
    scene.bodies[name] = body
    return body


def _add_objects(scene, sc: Scenario) -> None:
    present = set(sc.present)
    if "cup" in present:
        add_object(scene, "cup", *table_pose(scene, "cup"))
    if "bottle" in present:  # held from its pick-up spot in stages 1-2, placed on its own spot after
        add_object(scene, "bottle", *table_pose(scene, "bottle" if sc.stage <= 2 else "bottle_place"))
    if "cloth" in present:
        add_object(scene, "cloth", *table_pose(scene, "cloth_place" if sc.stage == 6 else "cloth"))


def _add_juice_and_dirt(scene, sc: Scenario) -> None:
    n = scene.config.num_particles
    full = sc.stage < 2 if sc.juice_in_bottle is None else sc.juice_in_bottle
    scene.state.juice_left = n if full and "bottle" in sc.present else 0
    scene.juice.show_fill()
    # after wiping (stage >= 5) the table is clean unless the scenario asks for dirt explicitly
    n_dirt = len(scene.dirt_spots) if sc.stage < 5 or sc.num_dirt is not None else 0
    scene.wiping.lay_dirt(scene.dirt_spots[:n_dirt])
    if sc.stage >= 2 and "cup" in sc.present and sc.juice_in_bottle is None:
        _fill_cup(scene, n)


def _fill_cup(scene, n: int) -> None:
    """Juice already poured: particles dropped into the cup and allowed to settle."""
    pos, quat = scene.pose("cup")
    r = scene.config.particle_radius
    for k in range(n):
        layer, idx = divmod(k, 9)
        ang = 2 * math.pi * idx / 8 + layer * 0.4
        rad = 0.0 if idx == 0 else CUP.inner_radius - r * 1.3
        local = [rad * math.cos(ang), rad * math.sin(ang), CUP.base + r * 1.1 + layer * 2.05 * r]
        scene.juice.spawn(compose(pos, quat, local, [0, 0, 0, 1])[0], np.zeros(3))
    settle(scene, 60)


def _pose_arm(scene, sc: Scenario) -> None:
    """The arm's posture, and the object it holds, at the end of the stage's last action."""
    present = set(sc.present)
    if sc.stage in (1, 2) and "bottle" in present:
        grasp = hold(scene, "bottle", poses.bottle_side_grasp(scene), BOTTLE.radius, SIDE_Q)
        lift = poses.pour_pose(scene, 0.0) if sc.stage == 2 else poses.lifted(grasp, poses.LIFT_HEIGHT)
        teleport(scene, *lift, SIDE_Q)
    elif sc.stage in (4, 5) and "cloth" in present:
        grasp = hold(scene, "cloth", poses.cloth_top_grasp(scene), CLOTH.width / 2, HOME_Q)
        teleport(scene, *poses.lifted(grasp, poses.LIFT_HEIGHT), HOME_Q)
    elif sc.stage in (3, 6):
        pos, _ = table_pose(scene, "bottle_place" if sc.stage == 3 else "cloth_place")
        teleport(scene, *poses.top_pose(pos + np.array([0, 0, 0.3]), 0.0), HOME_Q)


def hold(scene, name: str, grasp: tuple[np.ndarray, np.ndarray], finger: float, rest) -> tuple[np.ndarray, np.ndarray]:
    """Jump the hand to `grasp` and attach `name` with the fingers at `finger`, the world as a grasp leaves
    it; returns `grasp`, for the stage to move the hand on from (lifted, or to the pour)."""
    teleport(scene, *grasp, rest)
    scene.grasp.attach(name, finger=finger)
    return grasp


def teleport(scene, pos, quat, rest) -> None:
    """Jump the arm to a pose, carrying any held object."""
    scene.arm.jump_to(pos, quat, rest)
    scene.grasp.carry(np.zeros(3))


def settle(scene, steps: int) -> None:
    """Let physics run `steps` steps with the arm still, then make all juice particles static."""
    for _ in range(steps):
        scene.p.stepSimulation(physicsClientId=scene.client)
    scene.juice.sleep_settled(force=True)
