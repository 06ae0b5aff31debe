"""The Python-side state of a bartending episode: what PyBullet does not hold (per scene, never global)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Push:
    """A person's force on the hand (N, world frame) for `ticks_left` more control ticks."""

    force: np.ndarray
    ticks_left: int


@dataclass
class DirtPatch:
    """A stain: a visual-only disc on the table."""

    body: int
    xy: tuple[float, float]
    radius: float


@dataclass
class SceneState:
    """Everything about one episode the scene's parts share besides PyBullet's own bodies."""

    tick: int = 0
    held: str | None = None
    held_rel: tuple[np.ndarray, np.ndarray] | None = None
    ever_held: set[str] = field(default_factory=set)
    juice_left: int = 0
    flow_credit: float = 0.0
    particles: list[int] = field(default_factory=list)
    particle_still: dict[int, int] = field(default_factory=dict)
    asleep: set[int] = field(default_factory=set)
    dirt: list[DirtPatch] = field(default_factory=list)
    pushes: list[Push] = field(default_factory=list)
    grasp_offset: np.ndarray | None = None
    events: list[tuple[int, str]] = field(default_factory=list)
