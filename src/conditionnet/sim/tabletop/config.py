"""The tabletop task as the simulator knows it: its actions, chains, objects and stages (pure Python)."""

from __future__ import annotations

from dataclasses import dataclass, field

# What this simulator renders and measures, as a version of its own (the bartending simulator has its
# own): bump it on any deliberate change to the scene, looks, skills, physics or labels. Recorded in every
# generated dataset.json; resuming a dataset of another version is refused.
SIMULATOR_VERSION = "1"

#: The task in the suite's order (`suites/tabletop.yaml`): the five manipulation skills of the FAILURE
#: dataset (place, pour, push, put in, put on) with the pick-ups that hand them their object.
TASK: tuple[str, ...] = (
    "pick up cup",
    "pour balls into bowl",
    "place cup on table",
    "push block to mark",
    "pick up cube",
    "put cube in box",
    "pick up brick",
    "put brick on block",
)

#: Actions that follow one another, each chain holding one object (one gripper: chains never interleave).
CHAINS: tuple[tuple[str, ...], ...] = (TASK[0:3], TASK[3:4], TASK[4:6], TASK[6:8])

# Whole-task orders: the task order, and its chains the other way round except that the push still comes
# before the stacking (the brick goes on the block where the push left it; pushing a stacked block is
# another task).
TASK_ORDERS: tuple[tuple[str, ...], ...] = (TASK, TASK[3:4] + TASK[6:8] + TASK[4:6] + TASK[0:3])

#: Bodies a scenario may include ("balls" are particles the cup holds; the mark is drawn on the table).
SCENE_OBJECTS: tuple[str, ...] = ("cup", "bowl", "block", "cube", "box", "brick")

#: Stage k: the nominal world after the first k actions of TASK.
NUM_STAGES = len(TASK) + 1


@dataclass
class TabletopScenario:
    """Which world an episode starts in. Fields left as None are drawn from the seed."""

    stage: int = 0
    present: tuple[str, ...] = SCENE_OBJECTS
    colours: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # name -> rgb
    balls_in_cup: bool | None = None  # default: full before the pour (stage < 2), poured into the bowl after

    def __post_init__(self) -> None:
        if not 0 <= int(self.stage) < NUM_STAGES:
            raise ValueError(f"TabletopScenario.stage must be in [0, {NUM_STAGES - 1}], got {self.stage}")
        unknown = set(self.present) - set(SCENE_OBJECTS)
        if unknown:
            raise ValueError(f"TabletopScenario.present: unknown object(s) {sorted(unknown)}; use {SCENE_OBJECTS}")
        self.present = tuple(self.present)
