"""What the monitor needs from a robot world, and a tiny symbolic bartending world that provides it.

The behaviour tree and the monitor loop talk to the world only through `MonitorWorld` / `SkillHandle`,
so the same tree runs on the PyBullet simulator (`conditionnet.monitor.simworld`, an adapter over
`conditionnet.sim`) and on `SymbolicBartending` below: a pure-Python world (no physics, no pixels)
whose state is a handful of discrete facts. The symbolic world exists so the tree and the decision
logic are testable in milliseconds and without pybullet; it is not a substitute for the simulator.

Contract (one control tick = 1/fps seconds of world time):
- `start(action)` creates a skill; each `SkillHandle.step()` advances the world by exactly one tick
  while moving through the skill's phases `pre` → `core` → `post` → `done`.
- `idle_step()` advances the world by one tick without motion (Idle, or waiting for the effect check).
- `measure(actions)` returns, per action, the condition label measured from the world state
  (PRECONDITION / EFFECT / UNSATISFIED): the oracle. The monitor also records it beside a model's
  answers; a world that cannot measure itself (a real robot) returns None.
- `render()` returns the camera image (HxWx3 uint8) or None when the world has no pixels.
- `apply(perturbation)` makes a `conditionnet.sim.perturbations.Perturbation` happen now (remove an
  object, push the arm, aim the next grasp off, drop the held object, knock an object over).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.sim.perturbations import Perturbation
from conditionnet.suites import Suite, load_suite

DONE = "done"

#: The suite the simulator and `SymbolicBartending` run.
BARTENDING: Suite = load_suite("bartending")
BARTENDING_ACTIONS: tuple[str, ...] = BARTENDING.task


@runtime_checkable
class SkillHandle(Protocol):
    action: str

    @property
    def phase(self) -> str: ...  # "pre" | "core" | "post" | "done"

    def step(self) -> None: ...

    def cancel(self) -> None: ...


@runtime_checkable
class MonitorWorld(Protocol):
    """`suite` (optional attribute): the task's suite; the monitor takes the recoveries and the tree's
    labels from it (a world without one gets a plain retry per action)."""

    fps: float
    actions: tuple[str, ...]
    ticks: int  # control ticks advanced since reset

    def start(self, action: str) -> SkillHandle: ...

    def idle_step(self) -> None: ...

    def measure(self, actions: Sequence[str]) -> dict[str, int] | None: ...

    def render(self) -> np.ndarray | None: ...

    def apply(self, perturbation: Perturbation) -> None: ...

    def close(self) -> None: ...


# ----------------------------------------------------------------------------------------------------
# Symbolic bartending world


@dataclass
class SymbolicState:
    bottle: str = "table"  # table | held | missing | fallen
    juice: str = "bottle"  # bottle | cup | spilled
    cup: bool = True  # upright on the table
    cloth: str = "table"  # table | held | missing
    table_clean: bool = False
    spill: bool = False
    grasp_miss_armed: bool = False
    push_armed: bool = False


@dataclass(frozen=True)
class SkillTiming:
    """Ticks per phase of every symbolic skill (10 fps: 1.5 s approach, 1.5 s motion, 1.2 s effect)."""

    pre: int = 15
    core: int = 15
    post: int = 12


class _SymbolicSkill:
    def __init__(self, world: SymbolicBartending, action: str, timing: SkillTiming):
        self.world, self.action = world, action
        self._lengths = {"pre": timing.pre, "core": timing.core, "post": timing.post}
        self._phase, self._t = "pre", 0
        self.cancelled = False

    @property
    def phase(self) -> str:
        return self._phase

    def step(self) -> None:
        if self._phase == DONE or self.cancelled:
            self.world.idle_step()
            return
        self._t += 1
        self.world._advance()
        if self._t >= self._lengths[self._phase]:
            if self._phase == "core":
                self.world._complete(self.action)
            self._phase = {"pre": "core", "core": "post", "post": DONE}[self._phase]
            self._t = 0

    def cancel(self) -> None:
        self.cancelled = True
        self._phase = DONE


class SymbolicBartending:
    """Discrete-fact bartending world: an action's effect happens at the end of its core motion,
    unless the world state no longer allows it (object missing, grasp armed to miss, arm pushed)."""

    def __init__(
        self, fps: float = 10.0, timing: SkillTiming = SkillTiming(), actions: Sequence[str] = BARTENDING_ACTIONS
    ):
        self.fps = float(fps)
        self.timing = timing
        self.actions = tuple(actions)
        self.suite = BARTENDING
        self.state = SymbolicState()
        self.ticks = 0

    def reset(self, seed: int = 0) -> None:  # seed unused: the symbolic world is deterministic
        self.state = SymbolicState()
        self.ticks = 0

    def _advance(self) -> None:
        self.ticks += 1

    def idle_step(self) -> None:
        self._advance()

    def start(self, action: str) -> _SymbolicSkill:
        if action not in self.actions:
            raise ValueError(f"unknown action {action!r}; the task has {self.actions}")
        return _SymbolicSkill(self, action, self.timing)

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass

    # -- physics of the facts: an action acts through its verb and objects in the suite ------------
    def _held(self) -> str | None:
        s = self.state
        return "bottle" if s.bottle == "held" else ("cloth" if s.cloth == "held" else None)

    def _complete(self, action: str) -> None:
        a = self.suite.action(action)
        s, obj = self.state, a.objects[0]
        if a.verb == "pick up" and getattr(s, obj) == "table" and self._held() is None:
            if s.grasp_miss_armed:
                s.grasp_miss_armed = False
            else:
                setattr(s, obj, "held")
        elif a.verb == "pour" and s.bottle == "held" and s.juice == "bottle":
            if not s.cup or s.push_armed:
                s.juice, s.spill, s.table_clean = "spilled", True, False
                s.push_armed = False
            else:
                s.juice = "cup"
        elif a.verb == "place" and getattr(s, obj) == "held":
            setattr(s, obj, "table")
        elif a.verb == "wipe" and s.cloth == "held":
            s.table_clean, s.spill = True, False

    def apply(self, perturbation: Perturbation) -> None:
        s, kind, args = self.state, perturbation.kind, perturbation.arguments()
        if kind == "remove_object":
            self._remove(args["name"])
        elif kind == "push_arm":
            s.push_armed = True
        elif kind == "offset_next_grasp":
            s.grasp_miss_armed = True
        elif kind == "drop_held":
            if s.bottle == "held":
                s.bottle = "table"  # lands upright: it can be grasped again
            elif s.cloth == "held":
                s.cloth = "table"
        elif kind == "knock_over":
            self._knock_over(args["name"])

    def _remove(self, name: str) -> None:
        s = self.state
        if name == "bottle" and s.bottle != "held":
            s.bottle = "missing"
        elif name == "cloth" and s.cloth != "held":
            s.cloth = "missing"
        elif name == "cup":
            s.cup = False
            if s.juice == "cup":
                s.juice = "spilled"

    def _knock_over(self, name: str) -> None:
        """A knocked-over bottle pours its juice onto the table, and so does a knocked-over cup."""
        s = self.state
        if name == "bottle" and s.bottle != "missing":
            s.bottle = "fallen"
            spilled = s.juice == "bottle"
        elif name == "cup" and s.cup:
            s.cup = False
            spilled = s.juice == "cup"
        else:
            return
        if spilled:
            s.juice, s.spill, s.table_clean = "spilled", True, False

    def _label(self, action: str) -> int:
        """Precondition / effect of `action` from the facts, by its verb and first object."""
        s = self.state
        verb, obj = self.suite.action(action).verb, self.suite.action(action).objects[0]
        hand_empty = self._held() is None
        dirty = (not s.table_clean) or s.spill
        if verb == "pick up":
            pre, eff = getattr(s, obj) == "table" and hand_empty, getattr(s, obj) == "held"
        elif verb == "pour":
            pre = s.bottle == "held" and s.juice == "bottle" and s.cup
            eff = s.bottle == "held" and s.juice == "cup" and s.cup and not s.spill
        elif verb == "place":
            pre, eff = getattr(s, obj) == "held", getattr(s, obj) == "table" and hand_empty
        elif verb == "wipe":
            pre, eff = s.cloth == "held" and dirty, s.cloth == "held" and not dirty
        else:
            raise KeyError(f"symbolic world has no facts for the verb {verb!r} of {action!r}")
        return EFFECT if eff else (PRECONDITION if pre else UNSATISFIED)

    def measure(self, actions: Sequence[str]) -> dict[str, int]:
        out = {}
        for a in actions:
            if a not in self.suite.action_texts:
                raise KeyError(f"symbolic world cannot measure {a!r}; it knows {self.suite.action_texts}")
            out[a] = self._label(a)
        return out
