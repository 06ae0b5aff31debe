"""Dirt and wiping: stains are visual-only discs; a held cloth pressed on the table removes the stains
(and the spilled juice) under it."""

from __future__ import annotations

import math

from . import assets
from .assets import CLOTH, TABLE_TOP_Z
from .geometry import relative, tilt_angle
from .state import DirtPatch


class Wiping:
    """The stains of one scene (they are listed in `scene.state.dirt`) and the cloth that removes them."""

    def __init__(self, scene):
        self.scene = scene

    def lay_dirt(self, spots) -> None:
        """Put a stain at each ((x, y), radius) of `spots`."""
        s = self.scene
        for xy, radius in spots:
            body = assets.make_dirt(s.p, s.client, list(s.colours["dirt"]) + [1], xy, radius)
            s.state.dirt.append(DirtPatch(body, xy, radius))

    def cloth_on_table(self) -> bool:
        s = self.scene
        if "cloth" not in s.bodies:
            return False
        pos, quat = s.pose("cloth")
        return pos[2] < TABLE_TOP_Z + 0.006 and tilt_angle(quat) < math.radians(15)

    def wipe(self) -> None:
        """Remove what the held cloth covers, if it lies on the table."""
        if self.scene.state.held != "cloth" or not self.cloth_on_table():
            return
        pos, quat = self.scene.pose("cloth")
        self._wipe_stains(pos, quat)
        self._wipe_juice(pos, quat)

    def _wipe_stains(self, pos, quat) -> None:
        s, st = self.scene, self.scene.state
        hx, hy = CLOTH.length / 2, CLOTH.width / 2
        keep = []
        for patch in st.dirt:
            local, _ = relative(pos, quat, [patch.xy[0], patch.xy[1], TABLE_TOP_Z], [0, 0, 0, 1])
            # a stain goes once the cloth has covered its centre and most of its area
            if abs(local[0]) < hx - patch.radius * 0.3 and abs(local[1]) < hy + patch.radius * 0.1:
                s.p.removeBody(patch.body, physicsClientId=s.client)
                st.events.append((st.tick, "wiped stain"))
            else:
                keep.append(patch)
        st.dirt = keep

    def _wipe_juice(self, pos, quat) -> None:
        s, st = self.scene, self.scene.state
        hx, hy = CLOTH.length / 2, CLOTH.width / 2
        kept = []
        for body in st.particles:
            bpos = s.p.getBasePositionAndOrientation(body, physicsClientId=s.client)[0]
            local, _ = relative(pos, quat, bpos, [0, 0, 0, 1])
            if bpos[2] < TABLE_TOP_Z + 0.03 and abs(local[0]) < hx and abs(local[1]) < hy:
                s.p.removeBody(body, physicsClientId=s.client)
            else:
                kept.append(body)
        st.particles = kept
