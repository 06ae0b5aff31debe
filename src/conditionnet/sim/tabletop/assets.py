"""Object geometry of the tabletop scene, built from PyBullet primitives, and how each object is grasped.

As in the bartending scene, every object's base frame sits at the centre of its bottom face with +z up.
The cup and the bowl are rings of wall boxes (`sim.assets.make_cup`) so balls can land inside them; the
box is an open crate of four walls; block, cube and brick are solid boxes; the mark is drawn on the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..assets import TABLE_TOP_Z, CupGeometry, _rigid_body, make_cup, visual_body
from ..geometry import rotate
from ..grasp import Graspable


@dataclass(frozen=True)
class BoxGeometry:
    half: tuple[float, float, float]  # half extents along the object's x, y, z
    mass: float
    friction: float = 0.6


@dataclass(frozen=True)
class CrateGeometry:
    """An open box: `inner_half` of floor inside the walls, walls `wall` thick and `height` tall."""

    inner_half: float = 0.06
    wall: float = 0.006
    height: float = 0.06
    base: float = 0.006
    mass: float = 0.5


# The cup is grasped from the side across its body: 2 x 3.2 cm leaves the open fingers (2 x 4 cm) 8 mm each.
CUP = CupGeometry(inner_radius=0.027, wall=0.005, height=0.08, base=0.008, segments=12, mass=0.12)
# PyBullet crashes on shape arrays of much more than 16 shapes: 14 walls and a base for the wide bowl too
BOWL = CupGeometry(inner_radius=0.07, wall=0.006, height=0.045, base=0.006, segments=14, mass=0.6)
BOX = CrateGeometry()
# pushed to the mark, then the brick's base. Slippery: at the cube's friction the finger contacts drag it up
# to 8 mm off the push line, at 0.35 up to 3 mm (seeds 0-9)
BLOCK = BoxGeometry((0.03, 0.03, 0.0225), 0.2, friction=0.35)
CUBE = BoxGeometry((0.02, 0.02, 0.02), 0.05)
BRICK = BoxGeometry((0.035, 0.0175, 0.015), 0.06)  # 7 cm long: it overhangs the 6 cm block a little
MARK_HALF = 0.036  # the mark: a square a little larger than the block
CUP_GRASP_HEIGHT = 0.045  # side grasp of the cup
CUP_COM = 0.035  # a cup's centre of mass, near its middle: one let go tilted can tip over
CUP_OUTER = CUP.inner_radius + CUP.wall
CONTENT_BANDS = 3  # discs inside the cup that show the balls it holds
CONTENT_HEIGHT = 0.022  # each disc's height: a full cup shows its balls over the rim from the cameras

BOXES = {"block": BLOCK, "cube": CUBE, "brick": BRICK}

#: Centre of mass of each object in its base frame (PyBullet positions bodies by it).
COM_OFFSET = {
    "cup": (0.0, 0.0, CUP_COM),
    "bowl": (0.0, 0.0, BOWL.base),
    "box": (0.0, 0.0, BOX.base),
    **{name: (0.0, 0.0, g.half[2]) for name, g in BOXES.items()},
}


def make_crate(p, client: int, rgba, pos, quat, g: CrateGeometry = BOX) -> int:
    """An open box: a floor plate and four walls around it."""
    outer = g.inner_half + g.wall
    wall_z = g.height / 2 - g.base
    half_extents = [[outer, outer, g.base / 2]]
    frames = [[0.0, 0.0, -g.base / 2]]
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        half = [outer, g.wall / 2, g.height / 2] if axis == 1 else [g.wall / 2, outer, g.height / 2]
        centre = [0.0, 0.0, wall_z]
        centre[axis] = sign * (g.inner_half + g.wall / 2)
        half_extents.append(half)
        frames.append(centre)
    n = len(half_extents)
    col = p.createCollisionShapeArray(
        shapeTypes=[p.GEOM_BOX] * n, halfExtents=half_extents, collisionFramePositions=frames, physicsClientId=client
    )
    floor = [min(1.0, c * 0.8) for c in rgba[:3]] + [1.0]  # the inside floor a shade darker, so the box reads as open
    vis = p.createVisualShapeArray(
        shapeTypes=[p.GEOM_BOX] * n,
        halfExtents=half_extents,
        visualFramePositions=frames,
        rgbaColors=[floor] + [list(rgba)] * (n - 1),
        physicsClientId=client,
    )
    return _rigid_body(p, client, g.mass, col, vis, pos, quat, lateralFriction=0.8)


def make_block(p, client: int, rgba, pos, quat, g: BoxGeometry) -> int:
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(g.half), physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(g.half), rgbaColor=list(rgba), physicsClientId=client)
    return _rigid_body(p, client, g.mass, col, vis, pos, quat, lateralFriction=g.friction, rollingFriction=0.001)


def make_ball_cup(p, client: int, rgba, pos, quat, empty_rgba) -> int:
    """The cup, with the discs that show its balls (drawn empty: `Balls.show_fill` colours them)."""
    contents = [(empty_rgba, CONTENT_HEIGHT)] * CONTENT_BANDS
    return make_cup(p, client, rgba, pos, quat, g=CUP, contents=contents, com=CUP_COM)


def make_mark(p, client: int, rgba, xy) -> int:
    """The push target: a visual-only square on the table top (no collision)."""
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=[MARK_HALF, MARK_HALF, 0.0005], rgbaColor=list(rgba), physicsClientId=client
    )
    return visual_body(p, client, vis, [xy[0], xy[1], TABLE_TOP_Z + 0.0006])


# ---------------------------------------------------------------- grasping
def _cup_between(local: np.ndarray, quat, finger_axis: np.ndarray) -> bool:
    """The grasp point is on the cup's axis between its base and rim, the fingers across the axis."""
    across = abs(float(np.dot(finger_axis, rotate(quat, [0, 0, 1]))))
    return math.hypot(local[0], local[1]) < 0.018 and 0.02 < local[2] < CUP.height - 0.01 and across < 0.5


def _box_between(g: BoxGeometry):
    """The grasp point is inside the box, centred between the fingers, which close across a side they span."""

    def between(local: np.ndarray, quat, finger_axis: np.ndarray) -> bool:
        centre = np.asarray(local) - np.array([0.0, 0.0, g.half[2]])
        axis = rotate(np.array([-quat[0], -quat[1], -quat[2], quat[3]]), finger_axis)  # in the object's frame
        k = int(np.argmax(np.abs(axis)))
        if abs(axis[k]) < 0.85 or g.half[k] > 0.037:  # not across one side, or a side wider than the fingers open
            return False
        others = [j for j in range(3) if j != k]
        return abs(centre[k]) < 0.012 and all(abs(centre[j]) < g.half[j] - 0.004 for j in others)

    return between


GRASPABLES: dict[str, Graspable] = {
    "cup": Graspable(_cup_between, CUP_OUTER),
    "cube": Graspable(_box_between(CUBE), CUBE.half[1]),
    "brick": Graspable(_box_between(BRICK), BRICK.half[1]),
}
