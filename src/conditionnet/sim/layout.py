"""Where things are and how they look: the nominal layout and the per-episode random draws."""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

from .camera import DEFAULT_CAMERAS, CameraPose
from .config import Looks, Randomization, Scenario, SceneConfig
from .geometry import quat_from_axis_angle, rotate

# Nominal layout on the table (world frame; the robot base stands at the origin on the table top).
BOTTLE_HOME = (0.50, -0.22)
CUP_HOME = (0.53, 0.03)
CLOTH_HOME = (0.36, 0.30)
WIPE_CENTRE = (0.63, 0.26)
WIPE_HALF = (0.055, 0.045)

PALETTE = {
    "bottle": (0.15, 0.55, 0.25),
    "cup": (0.93, 0.93, 0.96),
    "cloth": (0.15, 0.3, 0.85),
    "table": (0.95, 0.93, 0.9),
    "juice": (1.0, 0.5, 0.0),
    "dirt": (0.3, 0.18, 0.07),
}


@dataclass
class EpisodeDraw:
    """Everything an episode's seed decides about its world."""

    layout: dict[str, tuple[float, float, float]]  # spot name -> (x, y, yaw)
    colours: dict[str, tuple[float, float, float]]
    light_direction: np.ndarray
    cameras: dict[str, CameraPose]
    dirt_spots: list[tuple[tuple[float, float], float]]  # ((x, y), radius) of each stain
    noise_seed: int  # seeds the draws made while the episode runs (juice jitter, knock direction)
    distractors: list[Distractor] = field(default_factory=list)  # `Looks.distractors`


@dataclass
class Distractor:
    """A visual-only object on the table (`Looks.distractors`): it is seen, never touched."""

    shape: str  # box | cylinder | sphere
    xy: tuple[float, float]
    size: float  # half extent / radius, m
    height: float  # m (box and cylinder)
    rgb: tuple[float, float, float]


# Free table spots for distractors: off the objects' homes, the wipe area, the arm's paths and the cameras'
# lines of sight to the task objects.
DISTRACTOR_SPOTS = ((0.40, -0.42), (0.64, -0.40), (0.80, -0.30), (0.26, -0.28), (0.82, 0.42), (0.46, 0.44))
# per-(episode seed) stream for the looks, separate from the episode's own draws
_LOOKS_STREAM = 0x100C5
_PALETTE_SHARE_STREAM = 0x5A4E  # with _LOOKS_STREAM: whether an episode takes the palette, apart from its colours


def draw_episode(
    config: SceneConfig, randomization: Randomization, scenario: Scenario, rng: np.random.Generator
) -> EpisodeDraw:
    """Every random draw of an episode's set-up, in a fixed order, so that seeds reproduce worlds."""
    r = randomization if config.randomize else Randomization(0, 0, 0, 0, 0, 0)
    layout = _draw_layout(r, rng)
    colours = _draw_colours(r, rng, scenario)
    light = _draw_light(r, rng)
    cameras = _draw_cameras(r, rng, config.cameras)
    spots = _draw_dirt_spots(rng, layout["wipe"], scenario.num_dirt)
    draw = EpisodeDraw(layout, colours, light, cameras, spots, int(rng.integers(0, 2**31 - 1)))
    if config.looks != Looks():
        _apply_looks(draw, config.looks, np.random.default_rng([draw.noise_seed, _LOOKS_STREAM]), scenario)
    return draw


def _apply_looks(
    draw,
    looks: Looks,
    rng,
    scenario,
    palette: dict[str, tuple[float, float, float]] = PALETTE,
    recolour: tuple[str, ...] = ("bottle", "cup", "cloth", "table"),
    spots: tuple[tuple[float, float], ...] = DISTRACTOR_SPOTS,
) -> None:
    """Change what `looks` asks for, drawing from its own stream (the episode's other draws stay as they were).

    `recolour`: the names a novel or random palette changes (not those whose colour carries a label), `spots`: the
    free table spots for distractors; a task's own layout passes its own."""
    if looks.camera_offset:
        for pose in draw.cameras.values():
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction) + 1e-12
            pose.eye = tuple(np.array(pose.eye) + looks.camera_offset * direction)
    palette_name = looks.palette
    if looks.palette_share < 1.0:
        taken = np.random.default_rng([draw.noise_seed, _LOOKS_STREAM, _PALETTE_SHARE_STREAM]).uniform()
        palette_name = looks.palette if taken < looks.palette_share else "train"
    if palette_name == "novel":
        for name in recolour:
            if name not in scenario.colours:  # a scenario's explicit colour wins, as for the training palette
                # saturated, at least 0.35 (RGB) from the training colour's whole jitter range
                away = 0.35 + Randomization().colour
                draw.colours[name] = _colour_away_from([palette[name]], rng, away, (0.45, 0.9), (0.35, 0.85))
    elif palette_name == "random":
        # any colour, grey to saturated, dark to light, 0.35 (RGB) from the colours that carry labels (bartending:
        # juice, dirt; a table or cup of theirs would hide the spill, the stain or the poured juice) and, for an
        # object, from the table's (a cloth of the table's colour cannot be seen lying on it)
        labels = [palette[name] for name in palette if name not in recolour]
        for name in sorted(recolour, key=lambda n: n != "table"):  # the table first: the objects contrast with it
            if name not in scenario.colours:
                table = [draw.colours["table"]] if name != "table" and "table" in draw.colours else []
                draw.colours[name] = _colour_away_from(labels + table, rng, 0.35, (0.0, 0.9), (0.3, 0.95))
    for k in rng.permutation(len(spots))[: looks.distractors]:
        x, y = spots[k]
        draw.distractors.append(
            Distractor(
                shape=str(rng.choice(["box", "cylinder", "sphere"])),
                xy=(x + rng.uniform(-0.02, 0.02), y + rng.uniform(-0.02, 0.02)),
                size=float(rng.uniform(0.02, 0.035)),
                height=float(rng.uniform(0.04, 0.10)),
                rgb=colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.5, 0.9), rng.uniform(0.4, 0.9)),
            )
        )


def _colour_away_from(keep_clear, rng, min_distance: float, saturation, value) -> tuple[float, float, float]:
    """A colour of any hue, its saturation and value drawn from the given ranges, at least `min_distance` (RGB)
    from each colour of `keep_clear` (after 100 draws, the last one)."""
    for _ in range(100):
        rgb = np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*saturation), rng.uniform(*value)))
        if all(np.linalg.norm(rgb - np.asarray(c)) >= min_distance for c in keep_clear):
            break
    return tuple(float(v) for v in rgb)


def _draw_layout(r: Randomization, rng) -> dict[str, tuple[float, float, float]]:
    def jitter(xy, half):
        return (xy[0] + rng.uniform(-half, half), xy[1] + rng.uniform(-half, half))

    return {
        "bottle": (*jitter(BOTTLE_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw)),
        "cup": (*jitter(CUP_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw)),
        "cloth": (*jitter(CLOTH_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw) * 0.5),
        "bottle_place": (*jitter(BOTTLE_HOME, r.object_xy), 0.0),
        "cloth_place": (*jitter(CLOTH_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw) * 0.5),
        "wipe": (*jitter(WIPE_CENTRE, r.object_xy * 0.5), 0.0),
    }


def _draw_colours(
    r: Randomization, rng, scenario, palette: dict = PALETTE, steady: tuple[str, ...] = ("juice", "dirt")
) -> dict[str, tuple[float, float, float]]:
    """Each palette colour jittered; the `steady` ones (those that carry a label) vary less."""
    colours = {}
    for name, rgb in palette.items():
        j = r.colour if name not in steady else r.colour * 0.4  # juice and dirt stay recognisable
        colours[name] = tuple(float(np.clip(v + rng.uniform(-j, j), 0, 1)) for v in rgb)
    colours.update({k: tuple(v) for k, v in scenario.colours.items()})
    return colours


def _draw_light(r: Randomization, rng) -> np.ndarray:
    """A direction within a cone around "from the front-left, above"."""
    base = np.array([0.6, -0.4, 1.0])
    base /= np.linalg.norm(base)
    cone = math.radians(r.light_cone_deg)
    axis = np.cross(base, rng.normal(size=3))
    axis /= np.linalg.norm(axis) + 1e-12
    return rotate(quat_from_axis_angle(axis, rng.uniform(0, cone)), base)


def _draw_cameras(
    r: Randomization, rng, names, defaults: dict[str, CameraPose] = DEFAULT_CAMERAS
) -> dict[str, CameraPose]:
    cameras = {}
    for name in names:
        if name not in defaults:
            raise ValueError(f"unknown camera {name!r}; available: {', '.join(defaults)}")
        cam = defaults[name]
        eye = np.array(cam.eye) + rng.uniform(-r.camera_eye, r.camera_eye, 3)
        tgt = np.array(cam.target) + rng.uniform(-r.camera_target, r.camera_target, 3)
        cameras[name] = CameraPose(tuple(eye), tuple(tgt))
    return cameras


def _draw_dirt_spots(rng, wipe, num_dirt: int | None) -> list[tuple[tuple[float, float], float]]:
    n_dirt = num_dirt if num_dirt is not None else int(rng.integers(2, 5))
    cx, cy = wipe[:2]
    spots = []
    for k in range(n_dirt):
        # spread the stains over the wipe area in columns so they don't pile onto one spot
        fx = -1 + 2 * (k + 0.5) / max(n_dirt, 1)
        x = cx + fx * WIPE_HALF[0] * 0.75 + rng.uniform(-0.01, 0.01)
        y = cy + rng.uniform(-WIPE_HALF[1] * 0.6, WIPE_HALF[1] * 0.6)
        spots.append(((x, y), float(rng.uniform(0.018, 0.026))))
    return spots
