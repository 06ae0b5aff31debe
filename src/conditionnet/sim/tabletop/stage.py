"""Setting the tabletop scene up in a task stage: the nominal world after its first k actions (objects,
balls, the arm's posture and what it holds). Set-up places things directly; it runs no motion."""

from __future__ import annotations

import math

import numpy as np

from ..arm import FINGER_OPEN, HOME_Q, SIDE_Q
from ..geometry import compose, rotate
from ..stage import hold, settle, table_pose, teleport
from . import assets, poses
from .assets import BLOCK, BOWL, BOX, BOXES, CUBE
from .config import TabletopScenario


def build_stage(scene, sc: TabletopScenario) -> None:
    """Put `scene` (just reset, nothing on the table) in the nominal state after `sc.stage` task actions."""
    scene.arm.reset_to(np.array(HOME_Q), FINGER_OPEN)
    assets.make_mark(scene.p, scene.client, list(scene.colours["mark"]) + [1.0], scene.layout["mark"][:2])
    _add_objects(scene, sc)
    full = sc.stage < 2 if sc.balls_in_cup is None else sc.balls_in_cup
    scene.state.juice_left = scene.config.num_particles if full and "cup" in sc.present else 0
    scene.juice.show_fill()
    if sc.stage >= 2 and sc.balls_in_cup is None and "bowl" in sc.present:
        _fill_bowl(scene, scene.config.num_particles)
    _pose_arm(scene, sc)
    settle(scene, 30)


def add_object(scene, name: str, pos, quat) -> int:
    """Make the body of `name` with its base frame at (pos, quat)."""
    p, c = scene.p, scene.client
    rgba = list(scene.colours[name]) + [1.0]
    com = list(np.asarray(pos, float) + rotate(quat, assets.COM_OFFSET[name]))
    if name == "cup":
        body = assets.make_ball_cup(p, c, rgba, com, list(quat), [0.7 * v for v in rgba[:3]] + [1.0])
        scene.juice.new_cup()
    elif name == "bowl":
        body = assets.make_cup(p, c, rgba, com, list(quat), g=BOWL)
    elif name == "box":
        body = assets.make_crate(p, c, rgba, com, list(quat))
    else:
        body = assets.make_block(p, c, rgba, com, list(quat), BOXES[name])
    scene.bodies[name] = body
    return body


def _add_objects(scene, sc: TabletopScenario) -> None:
    present = set(sc.present)
    for name in ("bowl", "box"):
        if name in present:
            add_object(scene, name, *table_pose(scene, name))
    if "cup" in present:  # held from its own spot in stages 1-2, set down on its place spot after
        add_object(scene, "cup", *table_pose(scene, "cup" if sc.stage <= 2 else "cup_place"))
    if "block" in present:  # pushed onto the mark from stage 4 on
        add_object(scene, "block", *_block_pose(scene, sc.stage))
    if "cube" in present:
        in_box = sc.stage >= 6 and "box" in present
        add_object(scene, "cube", *(_in_box(scene) if in_box else table_pose(scene, "cube")))
    if "brick" in present:
        on_block = sc.stage >= 8 and "block" in present
        add_object(scene, "brick", *(_on_block(scene) if on_block else table_pose(scene, "brick")))


def _block_pose(scene, stage: int) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = table_pose(scene, "block")
    if stage >= 4:
        pos[:2] = scene.mark()[:2]
    return pos, quat


def _in_box(scene) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = table_pose(scene, "box")
    return pos + np.array([0.0, 0.0, BOX.base + 0.001]), quat


def _on_block(scene) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = scene.pose("block")
    return pos + rotate(quat, [0.0, 0.0, 2 * BLOCK.half[2] + 0.001]), quat


def _fill_bowl(scene, n: int) -> None:
    """Balls already poured: dropped into the bowl and allowed to settle."""
    pos, quat = scene.pose("bowl")
    r = scene.config.particle_radius
    for k in range(n):
        ring, idx = divmod(k, 12)
        ang = 2 * math.pi * idx / 12 + ring * 0.5
        rad = (BOWL.inner_radius - r * 1.5) * (1.0 - 0.45 * (ring % 2))
        local = [rad * math.cos(ang), rad * math.sin(ang), BOWL.base + r * 1.1 + (ring // 2) * 2.05 * r]
        scene.juice.spawn(compose(pos, quat, local, [0, 0, 0, 1])[0], np.zeros(3))
    settle(scene, 60)


def _pose_arm(scene, sc: TabletopScenario) -> None:
    """The arm's posture, and the object it holds, at the end of the stage's last action."""
    present = set(sc.present)
    if sc.stage in (1, 2) and "cup" in present:
        grasp = hold(scene, "cup", poses.cup_side_grasp(scene), assets.CUP_OUTER, SIDE_Q)
        lift = poses.pour_pose(scene, 0.0) if sc.stage == 2 else poses.lifted(grasp, poses.LIFT_HEIGHT)
        teleport(scene, *lift, SIDE_Q)
    elif sc.stage == 5 and "cube" in present:
        _hold_lifted(scene, "cube", CUBE.half[1])
    elif sc.stage == 7 and "brick" in present:
        _hold_lifted(scene, "brick", BOXES["brick"].half[1])
    elif sc.stage in (3, 4, 6, 8):
        above = _stage_spot(scene, sc.stage) + np.array([0.0, 0.0, 0.3])
        teleport(scene, *poses.top_pose(above, 0.0), HOME_Q)


def _hold_lifted(scene, name: str, finger: float) -> None:
    grasp = hold(scene, name, poses.box_top_grasp(scene, name), finger, HOME_Q)
    teleport(scene, *poses.lifted(grasp, poses.LIFT_HEIGHT), HOME_Q)


def _stage_spot(scene, stage: int) -> np.ndarray:
    """Where the hand ended the stage's last action: over what it set down or pushed."""
    key = {3: "cup_place", 4: "mark", 6: "box", 8: "block"}[stage]
    if key == "block" and scene.has("block"):
        return scene.pose("block")[0]
    return table_pose(scene, key)[0]
