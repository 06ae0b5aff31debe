"""Typed configuration of the bartending scene (pure Python: importable without pybullet or torch)."""

from __future__ import annotations

from dataclasses import dataclass, field

#: Objects a scenario may include. "juice" is the liquid held by the bottle, not a separate body.
# What the simulator renders and measures, as a version: bump it on any deliberate change to the scene,
# its looks, the skills, the physics settings or the labels, since a model trained on frames of one version
# may not hold on another's (a shipped model records the version it was trained on; `info` and `monitor`
# warn on a mismatch). Recorded in every generated dataset.json.
SIMULATOR_VERSION = "1"

SCENE_OBJECTS: tuple[str, ...] = ("bottle", "cup", "cloth")

#: Task stages a scene can start in: the nominal world state after this many actions of the task.
#: 0 = everything in its initial place, 1 = bottle held, 2 = juice poured (cup full, bottle held),
#: 3 = bottle back on the table, 4 = cloth held, 5 = table wiped (cloth held), 6 = cloth placed.
NUM_STAGES = 7

#: Cameras the scene defines (poses in camera.DEFAULT_CAMERAS).
CAMERA_NAMES: tuple[str, ...] = ("front", "side")


PALETTES = ("train", "novel", "random")


@dataclass(frozen=True)
class Looks:
    """Departures from the look the shipped and default models were trained on, to measure how far a model
    generalises (docs/simulation.md, "Looks"), and one to train on (`palette="random"`). All off by default;
    at the defaults an episode is drawn and rendered exactly as without them. Their random choices come from a
    stream of their own, so turning one on changes the look of an episode, never its layout, timing or labels."""

    camera_offset: float = 0.0  # m: each camera's eye moved this far in a random direction (training jitter: 0.02)
    # "novel": bottle, cup, cloth and table colours drawn away from the training palette; "random": drawn from
    # the whole colour range each episode (colour randomisation for training data, not a held-out look)
    palette: str = "train"
    # the share of episodes drawn with that palette, the rest with the training palette (which ones: a draw of
    # their own per episode), so randomised colours can be mixed into training data rather than replace it
    palette_share: float = 1.0
    light: float = 1.0  # scales the ambient and diffuse light (training: 1.0; 0.6 dim, 1.4 bright)
    distractors: int = 0  # visual-only objects (no collision) at free spots of the table, 0-6

    def __post_init__(self) -> None:
        if not 0 <= self.camera_offset <= 0.3:
            raise ValueError(f"Looks.camera_offset must be in [0, 0.3] m, got {self.camera_offset}")
        if self.palette not in PALETTES:
            raise ValueError(f"Looks.palette must be one of {PALETTES}, got {self.palette!r}")
        if not 0.0 < self.palette_share <= 1.0:
            raise ValueError(f"Looks.palette_share must be in (0, 1], got {self.palette_share}")
        if self.palette == "train" and self.palette_share != 1.0:
            raise ValueError("Looks.palette_share needs palette 'novel' or 'random' (the training palette is the rest)")
        if not 0.2 <= self.light <= 2.0:
            raise ValueError(f"Looks.light must be in [0.2, 2.0], got {self.light}")
        if not 0 <= int(self.distractors) <= 6:
            raise ValueError(f"Looks.distractors must be in [0, 6], got {self.distractors}")


@dataclass(frozen=True)
class SceneConfig:
    """How the world is simulated and rendered (fixed for a whole dataset)."""

    image_size: tuple[int, int] = (224, 224)  # (height, width)
    cameras: tuple[str, ...] = ("front", "side")
    fps: float = 10.0  # control ticks (and camera frames) per second of sim time
    physics_hz: float = 240.0  # physics steps per second; fps must divide it
    solver_iterations: int = 10  # fewer than PyBullet's 50: particles stay cheap, contacts stay stable
    renderer: str = "tiny"  # "tiny" (TinyRenderer, no system deps, reproducible), "egl" (needs libEGL), "auto"
    shadows: bool = False  # shadows halve the render rate
    num_particles: int = 36  # juice particles in a full bottle
    particle_radius: float = 0.0105
    fov_deg: float = 50.0
    randomize: bool = True  # per-episode poses, colours, light, camera jitter
    robot_visual: str = "collision"  # "collision": low-poly meshes (3x faster to render), "full": visual meshes
    looks: Looks = Looks()  # departures from the training look: camera, palette (novel, random), light, distractors

    def __post_init__(self) -> None:
        if self.robot_visual not in ("collision", "full"):
            raise ValueError(f"SceneConfig.robot_visual must be 'collision' or 'full', got {self.robot_visual!r}")
        unknown = [c for c in self.cameras if c not in CAMERA_NAMES]
        if unknown or not self.cameras:
            raise ValueError(f"SceneConfig.cameras: unknown {unknown}; choose from {CAMERA_NAMES}")
        h, w = self.image_size
        if h < 16 or w < 16:
            raise ValueError(f"SceneConfig.image_size: {self.image_size} is too small (>= 16 x 16)")
        _ = self.substeps  # fps must divide physics_hz
        if self.renderer not in ("tiny", "egl", "auto"):
            raise ValueError(f"SceneConfig.renderer must be 'tiny', 'egl' or 'auto', got {self.renderer!r}")

    @property
    def substeps(self) -> int:
        n = round(self.physics_hz / self.fps)
        if n < 1 or abs(n * self.fps - self.physics_hz) > 1e-6:
            raise ValueError(f"physics_hz ({self.physics_hz}) must be a multiple of fps ({self.fps})")
        return int(n)


@dataclass(frozen=True)
class Randomization:
    """Per-episode randomisation ranges (uniform, ± half-widths)."""

    object_xy: float = 0.025  # m, every object's table position
    object_yaw: float = 0.6  # rad
    camera_eye: float = 0.02  # m
    camera_target: float = 0.01  # m
    colour: float = 0.12  # per-channel jitter around each object's palette colour
    light_cone_deg: float = 35.0  # light direction within this cone around the default


@dataclass
class Scenario:
    """Which world an episode starts in. Fields left as None are drawn from the seed."""

    stage: int = 0
    present: tuple[str, ...] = SCENE_OBJECTS
    num_dirt: int | None = None  # dirt patches on the table (2-4 when None, except after wiping)
    colours: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # name -> rgb
    juice_in_bottle: bool | None = None  # default: full before pouring (stage < 2), empty after

    def __post_init__(self) -> None:
        if not 0 <= int(self.stage) < NUM_STAGES:
            raise ValueError(f"Scenario.stage must be in [0, {NUM_STAGES - 1}], got {self.stage}")
        unknown = set(self.present) - set(SCENE_OBJECTS)
        if unknown:
            raise ValueError(f"Scenario.present: unknown object(s) {sorted(unknown)}; use {SCENE_OBJECTS}")
        self.present = tuple(self.present)
