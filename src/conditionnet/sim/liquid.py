"""Juice: a count inside the bottle until it is poured, then particles that land where physics takes them.

Tilted past a fill-dependent angle, the bottle emits particles (small dynamic spheres) from its mouth;
they fall into the cup or onto the table. Settled particles are made static so they cost the solver
nothing. The bottle is opaque: its body bands are coloured to show the level.
"""

from __future__ import annotations

import math

import numpy as np

from . import assets
from .assets import BOTTLE
from .geometry import rotate


class Juice:
    """The juice of one scene episode (counts and particle ids are in `scene.state`).

    A subclass pours something else out of another container: `CONTAINER` names the body that holds the
    count, `COLOUR` the colour key of its particles, and it overrides `mouth` and `show_fill`.
    """

    CONTAINER = "bottle"
    COLOUR = "juice"

    def __init__(self, scene):
        """Create the particle shapes; call after the episode's colours are drawn."""
        self.scene = scene
        p, c = scene.p, scene.client
        r = scene.config.particle_radius
        self._col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=c)
        self._vis = p.createVisualShape(
            p.GEOM_SPHERE, radius=r, rgbaColor=list(scene.colours[self.COLOUR]) + [1], physicsClientId=c
        )
        self._bands_shown = -1

    def new_bottle(self) -> None:
        """A bottle body was just made; it is drawn empty."""
        self._bands_shown = 0

    def bottle_mouth(self) -> tuple[np.ndarray, np.ndarray]:
        """Position of the bottle's mouth and the bottle's up axis."""
        pos, quat = self.scene.pose("bottle")
        up = rotate(quat, [0, 0, 1])
        return pos + up * BOTTLE.mouth_height, up

    def mouth(self) -> tuple[np.ndarray, np.ndarray]:
        """Where particles leave the container, and the container's up axis."""
        return self.bottle_mouth()

    def spawn(self, pos, vel) -> int:
        s = self.scene
        p, c = s.p, s.client
        body = p.createMultiBody(
            baseMass=0.003,
            baseCollisionShapeIndex=self._col,
            baseVisualShapeIndex=self._vis,
            basePosition=list(pos),
            physicsClientId=c,
        )
        p.changeDynamics(
            body,
            -1,
            lateralFriction=0.3,
            restitution=0.0,
            rollingFriction=0.002,
            linearDamping=0.1,
            physicsClientId=c,
        )
        p.resetBaseVelocity(body, list(vel), [0, 0, 0], physicsClientId=c)
        s.state.particles.append(body)
        return body

    def emit(self, dt: float) -> None:
        """Let juice flow out of a tilted bottle for `dt` seconds (at up to 40 particles/s)."""
        s, st = self.scene, self.scene.state
        if st.juice_left <= 0 or self.CONTAINER not in s.bodies:
            return
        mouth, up = self.mouth()
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(up[2])))))
        fill = st.juice_left / max(s.config.num_particles, 1)
        threshold = 55.0 + 45.0 * (1.0 - fill)  # a fuller bottle pours at a smaller tilt
        if tilt <= threshold:
            st.flow_credit = 0.0
            return
        st.flow_credit += min(40.0, 1.5 * (tilt - threshold)) * dt
        while st.flow_credit >= 1.0 and st.juice_left > 0:
            st.flow_credit -= 1.0
            st.juice_left -= 1
            jitter = s.noise_rng.uniform(-0.004, 0.004, 3)
            pos = mouth + up * (s.config.particle_radius * 1.2) + jitter
            vel = up * 0.12
            self.spawn(pos, vel)
        self.show_fill()

    def show_fill(self) -> None:
        """Colour the bottle's body bands to its juice level (the bottle is opaque otherwise)."""
        s = self.scene
        if "bottle" not in s.bodies:
            return
        bands = assets.fill_bands(s.state.juice_left / max(s.config.num_particles, 1))
        if bands == self._bands_shown:
            return
        glass = s.colours["bottle"]
        for k in range(assets.BOTTLE_BANDS):
            s.p.changeVisualShape(
                s.bodies["bottle"],
                -1,
                shapeIndex=k,
                rgbaColor=assets.bottle_band_colour(glass, s.colours["juice"], k < bands),
                physicsClientId=s.client,
            )
        self._bands_shown = bands

    def sleep_settled(self, force: bool = False) -> None:
        """Make particles that stayed still for 3 ticks (all of them if `force`) static."""
        s, st = self.scene, self.scene.state
        p, c = s.p, s.client
        for body in st.particles:
            if body in st.asleep:
                continue
            lin, _ = p.getBaseVelocity(body, physicsClientId=c)
            if force or np.linalg.norm(lin) < 0.02:
                st.particle_still[body] = st.particle_still.get(body, 0) + 1
                if force or st.particle_still[body] >= 3:
                    # static from now on: settled juice costs the solver nothing
                    p.changeDynamics(body, -1, mass=0.0, physicsClientId=c)
                    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
                    st.asleep.add(body)
            else:
                st.particle_still[body] = 0

    def positions(self) -> np.ndarray:
        s = self.scene
        if not s.state.particles:
            return np.zeros((0, 3))
        return np.array([s.p.getBasePositionAndOrientation(b, physicsClientId=s.client)[0] for b in s.state.particles])
