"""Perturbations: what a person (or bad luck) does to the robot's world while it works.

`Perturbation(kind, params)` is one such event, shared by the simulator's failure plans
(`failures.FailurePlan`, scheduled at a phase tick) and the monitor's scenarios
(`monitor.Trigger`). The simulated scene implements each kind as its method of the same name, with
`params` as its arguments (`BartendingScene.push_arm(force, ticks)`, ...); the monitor's symbolic
world changes its facts instead. This module imports neither pybullet nor torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .state import Push

PUSH_STIFFNESS = 500.0  # N/m: the impedance under which a person's push displaces the hand

#: kind -> (required parameters, optional parameters with the values used when not given)
SIGNATURES: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "remove_object": (("name",), {}),  # a person takes "bottle" | "cup" | "cloth" away
    "push_arm": ((), {"force": (0.0, 40.0, 0.0), "ticks": 10}),  # N (world frame) for `ticks` ticks
    "offset_next_grasp": ((), {"offset": (0.0, 0.0, 0.05)}),  # m: the next grasp reach is aimed off
    "drop_held": ((), {}),  # the held object slips out of the hand
    "knock_over": (("name",), {"direction": None}),  # direction None: away from the robot, give or take
}

#: Every perturbation kind.
PERTURBATIONS: tuple[str, ...] = tuple(SIGNATURES)


@dataclass(frozen=True)
class Perturbation:
    """One perturbation: `kind` (one of PERTURBATIONS) and its parameters (e.g. a push's force)."""

    kind: str
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in SIGNATURES:
            raise ValueError(f"unknown perturbation {self.kind!r}; use one of {PERTURBATIONS}")
        required, optional = SIGNATURES[self.kind]
        unknown = sorted(set(self.params) - set(required) - set(optional))
        missing = [k for k in required if k not in self.params]
        if unknown or missing:
            raise ValueError(
                f"perturbation {self.kind!r} takes {list(required) + list(optional)} "
                f"(required: {list(required)}); unknown {unknown}, missing {missing}"
            )

    def arguments(self) -> dict[str, Any]:
        """All parameters, the defaults filled in."""
        return {**SIGNATURES[self.kind][1], **self.params}

    def apply(self, scene) -> None:
        """Make it happen in a `BartendingScene` now."""
        getattr(scene, self.kind)(**self.arguments())


class ScenePerturbations:
    """The simulated scene's side of each kind (the scene's methods of the same names call these).

    A push follows a Cartesian impedance model: a force F displaces the hand by F / PUSH_STIFFNESS
    for the push's duration, then the hand returns to its commanded path.
    """

    def __init__(self, scene):
        self.scene = scene

    def _event(self, text: str) -> None:
        self.scene.state.events.append((self.scene.state.tick, text))

    def remove_object(self, name: str) -> bool:
        """Take an object out of the scene (a person removes it). Returns False if it was not there."""
        s = self.scene
        if name not in s.bodies:
            return False
        if s.state.held == name:
            s.grasp.release(open_gripper=True)
        s.p.removeBody(s.bodies.pop(name), physicsClientId=s.client)
        if name == s.juice.CONTAINER:  # what it held goes with it
            s.state.juice_left = 0
        self._event(f"removed {name}")
        return True

    def push_arm(self, force, ticks: int) -> None:
        """A person pushes the hand with `force` (N, world frame) for `ticks` control ticks."""
        self.scene.state.pushes.append(Push(np.asarray(force, dtype=float), int(ticks)))
        self._event(f"push {list(np.round(force, 1))} x{ticks}")

    def push_displacement(self) -> np.ndarray:
        """How far the pushes acting now move the hand off its commanded pose (m)."""
        total = np.zeros(3)
        for push in self.scene.state.pushes:
            total += push.force / PUSH_STIFFNESS
        return total

    def age_pushes(self) -> None:
        """A control tick has passed: pushes run down and end."""
        st = self.scene.state
        for push in st.pushes:
            push.ticks_left -= 1
        st.pushes = [push for push in st.pushes if push.ticks_left > 0]

    def offset_next_grasp(self, offset) -> None:
        """The next grasp approach is aimed `offset` (m, world) away from the object: a grasp miss."""
        self.scene.state.grasp_offset = np.asarray(offset, dtype=float)
        self._event(f"grasp offset {list(np.round(offset, 3))}")

    def take_grasp_offset(self) -> np.ndarray:
        """The offset for the grasp starting now (zero if none is pending); it applies once."""
        st = self.scene.state
        off = st.grasp_offset
        st.grasp_offset = None
        return np.zeros(3) if off is None else off

    def drop_held(self) -> str | None:
        """The held object slips out of the hand."""
        name = self.scene.grasp.release(open_gripper=True)
        if name is not None:
            self._event(f"dropped {name}")
        return name

    def knock_over(self, name: str, direction=None) -> bool:
        """Topple an object (a person or the arm bumps it) with a sideways impulse at its top."""
        s = self.scene
        if name not in s.bodies:
            return False
        if s.state.held == name:
            s.grasp.release(open_gripper=True)
        if direction is None:  # away from the robot, give or take
            ang = float(s.noise_rng.uniform(-1.2, 1.2))
            direction = np.array([math.cos(ang), math.sin(ang), 0.0])
        d = np.asarray(direction, dtype=float)
        d[2] = 0.0
        d /= np.linalg.norm(d) + 1e-12
        spin = np.cross([0, 0, 1], d) * 10.0
        s.p.resetBaseVelocity(s.bodies[name], list(d * 0.5), list(spin), physicsClientId=s.client)
        self._event(f"knocked over {name}")
        return True
