"""The tabletop world: the Panda on the bartending table with a cup of balls, a bowl, a block and its mark,
a cube and a box, and a brick.

`TabletopScene` is a `sim.scene.TableScene`: the arm, the grasp, the particles, the cameras and the
perturbations are the bartending scene's parts; this module adds the objects (`stage.build_stage`), their
grasps (`assets.GRASPABLES`) and the balls, poured from the cup as the juice is from the bottle.
"""

from __future__ import annotations

import math

import numpy as np

from ..assets import TABLE_TOP_Z, make_distractor
from ..geometry import rotate
from ..liquid import Juice
from ..scene import TableScene
from . import assets
from .assets import CONTENT_BANDS, CUP
from .config import TabletopScenario
from .layout import draw_episode
from .stage import build_stage


class Balls(Juice):
    """The cup's balls: a count inside the cup until it is tilted past its pour angle, then particles that
    leave over its lowest rim point and land where physics takes them. Discs inside the cup show the count."""

    CONTAINER = "cup"
    COLOUR = "balls"

    def new_cup(self) -> None:
        """A cup body was just made; its discs are drawn empty."""
        self._bands_shown = 0

    def mouth(self) -> tuple[np.ndarray, np.ndarray]:
        pos, quat = self.scene.pose("cup")
        up = rotate(quat, [0, 0, 1])
        down = np.array([0.0, 0.0, -1.0]) - up * float(-up[2])  # downhill in the cup's rim plane
        norm = float(np.linalg.norm(down))
        lip = down / norm * CUP.inner_radius * 0.8 if norm > 1e-6 else np.zeros(3)
        return pos + up * CUP.height + lip, up

    def show_fill(self) -> None:
        s = self.scene
        if "cup" not in s.bodies:
            return
        fill = s.state.juice_left / max(s.config.num_particles, 1)
        bands = int(math.ceil(fill * CONTENT_BANDS - 0.25)) if fill > 0 else 0
        if bands == self._bands_shown:
            return
        empty = [0.7 * c for c in s.colours["cup"]] + [1.0]  # the cup's inside, in its shade
        for k in range(CONTENT_BANDS):
            s.p.changeVisualShape(
                s.bodies["cup"],
                -1,
                shapeIndex=CUP.segments + 1 + k,
                rgbaColor=list(s.colours["balls"]) + [1.0] if k < bands else empty,
                physicsClientId=s.client,
            )
        self._bands_shown = bands


class TabletopScene(TableScene):
    """A headless PyBullet tabletop world (docs/simulation.md, "The tabletop suite")."""

    SIMULATOR = "tabletop"  # its entry in `sim.simulators`
    GRASPABLES = assets.GRASPABLES
    COM_OFFSET = assets.COM_OFFSET

    def _default_scenario(self) -> TabletopScenario:
        return TabletopScenario()

    def _set_up(self) -> None:
        self._use_draw(draw_episode(self.config, self.randomization, self.scenario, self.rng))
        self.arm.motors_off()
        self.juice = Balls(self)
        build_stage(self, self.scenario)
        for d in self.distractors:
            make_distractor(self.p, self.client, d)

    def mark(self) -> np.ndarray:
        """The push target's centre on the table top."""
        x, y, _ = self.layout["mark"]
        return np.array([x, y, TABLE_TOP_Z])
