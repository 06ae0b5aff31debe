"""Where the tabletop objects are and how they look: the nominal layout and the per-episode random draws.

The draws reuse the bartending scene's (`sim.layout`): jittered spots and yaws, jittered palette colours,
the light cone, the camera jitter and the held-out looks, in a fixed order so seeds reproduce worlds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraPose
from ..config import Looks, Randomization, SceneConfig
from ..layout import _LOOKS_STREAM, Distractor, _apply_looks, _draw_cameras, _draw_colours, _draw_light

# Nominal spots (world frame; the robot base stands at the origin on the table top). The cup stands on the
# bowl's -y side, so it pours towards +y; the block is pushed along +x, away from the robot, onto the mark.
HOMES = {
    "cup": (0.42, -0.20),
    "bowl": (0.50, 0.0),
    "block": (0.38, 0.19),
    "mark": (0.54, 0.19),
    "cube": (0.31, 0.33),
    "box": (0.60, 0.37),
    "brick": (0.64, -0.19),
}
# The push line keeps >= 4 cm from the bowl and the box whatever the jitter: a block that grazes the
# bowl's wall on its way is deflected off the line.
PUSH_AXIS = np.array([1.0, 0.0, 0.0])  # the direction the block is pushed in

PALETTE = {
    "cup": (0.85, 0.3, 0.25),
    "balls": (1.0, 0.85, 0.1),
    "bowl": (0.92, 0.92, 0.95),
    "block": (0.2, 0.45, 0.85),
    "mark": (0.15, 0.7, 0.3),
    "cube": (0.85, 0.45, 0.1),
    "box": (0.6, 0.45, 0.3),
    "brick": (0.65, 0.2, 0.55),
    "table": (0.95, 0.93, 0.9),
}
# the balls and the mark carry labels (balls in or out of the bowl, the block on the mark or not)
STEADY = ("balls", "mark")
RECOLOUR = ("cup", "bowl", "block", "cube", "box", "brick", "table")

#: Camera poses before the per-episode jitter: `front` faces the robot across the table, `side` looks in
#: from the robot's right. Both see every object's spot.
CAMERAS = {
    "front": CameraPose(eye=(1.1, 0.06, 1.16), target=(0.47, 0.06, 0.66)),
    "side": CameraPose(eye=(0.72, -0.68, 1.2), target=(0.48, 0.08, 0.64)),
}
# free table spots for distractors: off the objects' spots and the arm's paths
DISTRACTOR_SPOTS = ((0.80, -0.35), (0.80, 0.45), (0.28, -0.36), (0.72, 0.05), (0.26, 0.05), (0.45, 0.46))


@dataclass
class TabletopDraw:
    """Everything an episode's seed decides about its world (the fields `TableScene._use_draw` keeps)."""

    layout: dict[str, tuple[float, float, float]]  # spot name -> (x, y, yaw)
    colours: dict[str, tuple[float, float, float]]
    light_direction: np.ndarray
    cameras: dict[str, CameraPose]
    noise_seed: int  # seeds the draws made while the episode runs (ball jitter, knock direction)
    distractors: list[Distractor] = field(default_factory=list)


def draw_episode(config: SceneConfig, randomization: Randomization, scenario, rng) -> TabletopDraw:
    """Every random draw of an episode's set-up, in a fixed order."""
    r = randomization if config.randomize else Randomization(0, 0, 0, 0, 0, 0)
    layout = _draw_layout(r, rng)
    colours = _draw_colours(r, rng, scenario, palette=PALETTE, steady=STEADY)
    light = _draw_light(r, rng)
    cameras = _draw_cameras(r, rng, config.cameras, defaults=CAMERAS)
    draw = TabletopDraw(layout, colours, light, cameras, int(rng.integers(0, 2**31 - 1)))
    if config.looks != Looks():
        looks_rng = np.random.default_rng([draw.noise_seed, _LOOKS_STREAM])
        _apply_looks(draw, config.looks, looks_rng, scenario, PALETTE, RECOLOUR, DISTRACTOR_SPOTS)
    return draw


def _draw_layout(r: Randomization, rng) -> dict[str, tuple[float, float, float]]:
    def spot(name: str, yaw_scale: float = 1.0, xy_scale: float = 1.0) -> tuple[float, float, float]:
        x, y = HOMES[name]
        half = r.object_xy * xy_scale
        yaw = rng.uniform(-r.object_yaw, r.object_yaw) * yaw_scale
        return (x + rng.uniform(-half, half), y + rng.uniform(-half, half), yaw)

    layout = {
        "cup": spot("cup"),
        "cup_place": spot("cup"),
        "bowl": spot("bowl", xy_scale=0.6),
        # the block faces the pusher square on (a small yaw only)
        "block": spot("block", yaw_scale=0.15),
        "mark": spot("mark", yaw_scale=0.0, xy_scale=0.6),
        "cube": spot("cube", yaw_scale=0.5),
        "box": spot("box", yaw_scale=0.2, xy_scale=0.6),
        "brick": spot("brick", yaw_scale=0.5),
    }
    # the mark lies on the block's push line: how far to push varies, not where
    layout["mark"] = (layout["mark"][0], layout["block"][1], 0.0)
    return layout
