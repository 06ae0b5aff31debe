"""Object geometry for the bartending scene, built from PyBullet primitives (pybullet_data has no bottle).

Every object's base frame sits at the centre of its bottom face, so "resting on the table" means
base z == table height, and its +z axis is the object's up direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TABLE_TOP_Z = 0.625  # pybullet_data table.urdf: 0.6 + half of its 0.05 top
TABLE_POS = (0.5, 0.0, 0.0)
TABLE_HALF_EXTENTS = (0.75, 0.5)  # x, y of the table top around TABLE_POS


@dataclass(frozen=True)
class BottleGeometry:
    radius: float = 0.03
    body_height: float = 0.18
    neck_radius: float = 0.013
    neck_height: float = 0.06
    grasp_height: float = 0.09  # near the centre of mass: a side grasp here does not swing
    mass: float = 0.4

    @property
    def height(self) -> float:
        return self.body_height + self.neck_height

    @property
    def mouth_height(self) -> float:
        return self.height


@dataclass(frozen=True)
class CupGeometry:
    inner_radius: float = 0.048
    wall: float = 0.006
    height: float = 0.075
    base: float = 0.008
    segments: int = 14
    mass: float = 0.3


@dataclass(frozen=True)
class ClothGeometry:
    # A folded towel: thick enough for the fingers to pinch it, narrow across the fingers.
    length: float = 0.12  # along its local x
    width: float = 0.05  # along its local y (the fingers close across it)
    thickness: float = 0.024
    mass: float = 0.08


BOTTLE = BottleGeometry()
CUP = CupGeometry()
CLOTH = ClothGeometry()

#: Centre of mass of each object in its base frame (PyBullet reports and sets base poses at the COM).
COM_OFFSET = {
    "bottle": (0.0, 0.0, BOTTLE.body_height * 0.45),
    "cup": (0.0, 0.0, CUP.base),
    "cloth": (0.0, 0.0, CLOTH.thickness / 2),
}


BOTTLE_BANDS = 4  # the body is drawn as stacked bands so the juice level can be shown


def bottle_band_colour(glass_rgb, juice_rgb, filled: bool) -> list[float]:
    """Juice seen through tinted glass, or the empty glass."""
    if filled:
        return [0.75 * j + 0.25 * g for j, g in zip(juice_rgb, glass_rgb)] + [1.0]
    return list(glass_rgb) + [1.0]


def _rigid_body(p, client: int, mass: float, col: int, vis: int, pos, quat, **dynamics) -> int:
    """One-link rigid body from a collision and a visual shape, with its contact dynamics."""
    body = p.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=pos,
        baseOrientation=quat,
        physicsClientId=client,
    )
    p.changeDynamics(body, -1, physicsClientId=client, **dynamics)
    return body


def make_bottle(p, client: int, rgba, pos, quat, juice_rgb=(1.0, 0.5, 0.0), fill: float = 1.0) -> int:
    g = BOTTLE
    com = COM_OFFSET["bottle"][2]  # shapes are placed relative to the centre of mass (the body frame)
    col = p.createCollisionShapeArray(
        shapeTypes=[p.GEOM_CYLINDER, p.GEOM_CYLINDER],
        radii=[g.radius, g.neck_radius],
        lengths=[g.body_height, g.neck_height],
        collisionFramePositions=[[0, 0, g.body_height / 2 - com], [0, 0, g.body_height + g.neck_height / 2 - com]],
        physicsClientId=client,
    )
    band = g.body_height / BOTTLE_BANDS
    glass = list(rgba[:3])
    colours = [bottle_band_colour(glass, juice_rgb, k < fill_bands(fill)) for k in range(BOTTLE_BANDS)]
    colours.append([min(1.0, c * 0.6) for c in glass] + [1.0])  # the neck
    vis = p.createVisualShapeArray(
        shapeTypes=[p.GEOM_CYLINDER] * (BOTTLE_BANDS + 1),
        radii=[g.radius] * BOTTLE_BANDS + [g.neck_radius],
        lengths=[band] * BOTTLE_BANDS + [g.neck_height],
        visualFramePositions=[[0, 0, band * (k + 0.5) - com] for k in range(BOTTLE_BANDS)]
        + [[0, 0, g.body_height + g.neck_height / 2 - com]],
        rgbaColors=colours,
        physicsClientId=client,
    )
    return _rigid_body(p, client, g.mass, col, vis, pos, quat, lateralFriction=0.8, rollingFriction=0.001)


def fill_bands(fill: float) -> int:
    """How many body bands show juice at this fill fraction (0 when empty, all when full)."""
    return int(math.ceil(max(0.0, min(1.0, fill)) * BOTTLE_BANDS - 0.25)) if fill > 0 else 0


def make_cup(p, client: int, rgba, pos, quat, g: CupGeometry = CUP, contents=(), com: float | None = None) -> int:
    """A cup of geometry `g`: a ring of wall boxes on a base plate, so particles can land inside.

    `com`: the height of its centre of mass above the base (default: the base plate's top, a cup that
    does not tip over); `pos` is where the centre of mass goes.

    `contents`: (rgba, height) of visual-only discs stacked on the base inside the ring, bottom first, that
    show what the cup holds (their colours change with the fill, `changeVisualShape(shapeIndex=...)`;
    their indices follow the walls and the base: `g.segments + 1 + k`).
    """
    com = g.base if com is None else com
    shapes, half_extents, frames, orns = [], [], [], []
    ring = g.inner_radius + g.wall / 2
    seg_len = 2 * math.pi * ring / g.segments * 1.15  # overlap so no particle slips between walls
    for k in range(g.segments):
        a = 2 * math.pi * k / g.segments
        shapes.append(p.GEOM_BOX)
        half_extents.append([g.wall / 2, seg_len / 2, g.height / 2])
        frames.append([ring * math.cos(a), ring * math.sin(a), g.height / 2 - com])
        orns.append(p.getQuaternionFromEuler([0, 0, a]))
    # base plate
    shapes.append(p.GEOM_BOX)
    half_extents.append([g.inner_radius + g.wall, g.inner_radius + g.wall, g.base / 2])
    frames.append([0, 0, g.base / 2 - com])
    orns.append([0, 0, 0, 1])
    col = p.createCollisionShapeArray(
        shapeTypes=shapes,
        halfExtents=half_extents,
        collisionFramePositions=frames,
        collisionFrameOrientations=orns,
        physicsClientId=client,
    )
    vis_shapes = shapes[:-1] + [p.GEOM_CYLINDER]
    vis_half = half_extents[:-1] + [[0, 0, 0]]
    radii = [0.0] * g.segments + [g.inner_radius + g.wall]
    lengths = [0.0] * g.segments + [g.base]
    colours = [list(rgba)] * (g.segments + 1)
    vis_frames, vis_orns = list(frames), list(orns)
    z = g.base - com  # top of the contents so far: the base plate's top, from the centre of mass
    for band_rgba, height in contents:
        vis_shapes.append(p.GEOM_CYLINDER)
        vis_half.append([0, 0, 0])
        radii.append(g.inner_radius - 0.002)
        lengths.append(height)
        vis_frames.append([0, 0, z + height / 2])
        vis_orns.append([0, 0, 0, 1])
        colours.append(list(band_rgba))
        z += height
    vis = p.createVisualShapeArray(
        shapeTypes=vis_shapes,
        halfExtents=vis_half,
        radii=radii,
        lengths=lengths,
        visualFramePositions=vis_frames,
        visualFrameOrientations=vis_orns,
        rgbaColors=colours,
        physicsClientId=client,
    )
    return _rigid_body(p, client, g.mass, col, vis, pos, quat, lateralFriction=0.9)


def make_cloth(p, client: int, rgba, pos, quat) -> int:
    g = CLOTH
    half = [g.length / 2, g.width / 2, g.thickness / 2]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, collisionFramePosition=[0, 0, 0], physicsClientId=client)
    vis = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=half,
        visualFramePosition=[0, 0, 0],
        rgbaColor=list(rgba),
        physicsClientId=client,
    )
    return _rigid_body(p, client, g.mass, col, vis, pos, quat, lateralFriction=1.0)


def make_distractor(p, client: int, d) -> int:
    """A visual-only object standing on the table (`layout.Distractor`): no collision, no mass."""
    rgba = [*d.rgb, 1.0]
    if d.shape == "box":
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[d.size, d.size, d.height / 2], rgbaColor=rgba, physicsClientId=client
        )
        z = d.height / 2
    elif d.shape == "cylinder":
        vis = p.createVisualShape(
            p.GEOM_CYLINDER, radius=d.size, length=d.height, rgbaColor=rgba, physicsClientId=client
        )
        z = d.height / 2
    else:
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=d.size, rgbaColor=rgba, physicsClientId=client)
        z = d.size
    return visual_body(p, client, vis, [d.xy[0], d.xy[1], TABLE_TOP_Z + z])


def make_dirt(p, client: int, rgba, xy, radius: float) -> int:
    """A visual-only stain on the table top (no collision: it costs the physics nothing)."""
    vis = p.createVisualShape(
        p.GEOM_CYLINDER, radius=radius, length=0.001, rgbaColor=list(rgba), physicsClientId=client
    )
    return visual_body(p, client, vis, [xy[0], xy[1], TABLE_TOP_Z + 0.0006])


def visual_body(p, client: int, vis: int, pos) -> int:
    """A body that is only seen: no collision shape and no mass, so the physics never touches it."""
    return p.createMultiBody(
        baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis, basePosition=pos, physicsClientId=client
    )
