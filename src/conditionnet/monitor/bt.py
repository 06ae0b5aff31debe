"""The execution behaviour tree (paper Fig. "behavior tree"), built with py_trees.

Shape (one branch per action of the suite's `task`, in that priority order, then Idle):

    Root (Selector, memory=False: re-evaluated every tick)
    ├── <first task action> (Sequence, memory=True)
    │   ├── Pre-Motion Execution        [Check precondition → Approach … → Pre-Motion finished]
    │   ├── Transition-Motion Execution [Has Pre-Motion finished? → core motion → Transition-Motion finished]
    │   └── Effect check                [Has Transition-Motion finished? → (Check effect and set flag | Recovery …)]
    ├── <second task action> …
    └── Idle

The suite file gives the branch order (`task`), each effect failure's recovery (`recoveries`) and the
labels of the approach and core-motion nodes (`actions[].approach`, `actions[].core`); docs/suites.md.

Why these choices:
- The root has no memory so that priorities are re-evaluated every tick (a halted action hands over to
  the next feasible one, a re-enabled higher-priority action wins); the action branches have memory so a
  running skill resumes where it is. `Check precondition` of a top-level branch therefore also refuses
  while another action is *committed* (running): without that, a flickering precondition of a higher
  priority action would preempt a skill mid-motion.
- A skill advances the world exactly one control tick per tree tick (`TreeContext.can_move`): when one
  phase ends, the next phase's behaviour waits for the next tick instead of stepping twice.
- The effect flag (`Attempt.effect_failed`) is set by the monitor when the 8-frame rule fires in the
  effect phase; `Check effect and set flag` then fails and the branch's recovery runs (a selector
  after it). Recovery subtrees are ordinary action subtrees, so they are monitored the same way.
- No py_trees blackboard: its storage is process-global; the shared `ExecutionState` is passed in.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import py_trees
from py_trees.common import Status

from conditionnet.datasets.format import EFFECT, PRECONDITION
from conditionnet.suites import Recovery, Suite, SuiteAction

from .world import DONE, MonitorWorld, SkillHandle

# -- what the suite says about each action ---------------------------------------------------------------


def default_recoveries(actions: Sequence[str], suite: Suite | None = None) -> dict[str, Recovery]:
    """The suite's recovery of each action (`recoveries` in the suite file, limited to `actions`); one
    plain retry per action without a suite."""
    if suite is not None:
        return suite.recoveries_for(actions)
    return {a: Recovery(f"retry {a}", (a,), 1) for a in actions}


def _labels(action: str, suite: Suite | None) -> SuiteAction:
    """The action's entry in the suite (its node labels), or a generic one for an action it lacks."""
    if suite is not None and action in suite.action_texts:
        return suite.action(action)
    return SuiteAction(action, "", ())


# -- shared state --------------------------------------------------------------------------------------


@dataclass
class Attempt:
    """One execution of one skill (nominal, or inside a recovery branch)."""

    id: int
    action: str
    top: str  # the task action this attempt serves
    role: str  # "nominal" or the recovery name
    skill: SkillHandle | None = None
    phase: str | None = None  # pre | core | post while active
    start_tick: int = 0
    pre_finished: bool = False
    transition_finished: bool = False
    halted: bool = False
    effect_failed: bool = False
    closed: bool = False
    outcome: str | None = None  # success | effect_failed | halted | cancelled
    post_ticks_after_skill: int = 0  # ticks waited for the effect verdict after the skill's effect frames
    repeat: bool = False  # an earlier attempt of this action failed its effect check (see ConsecutiveMismatchFilter)
    pre_hold_ticks: int = 0  # ticks held at the end of the approach for the precondition verdict


@dataclass
class ExecutionState:
    """Everything the tree and the monitor share (one instance per run; no globals)."""

    actions: tuple[str, ...]
    done: set[str] = field(default_factory=set)
    failed: set[str] = field(default_factory=set)  # closed without its effect (recovery exhausted)
    recovered: dict[str, str] = field(default_factory=dict)  # action -> recovery that fixed it
    blocked: set[str] = field(default_factory=set)  # halted in pre; skipped until something succeeds
    committed: str | None = None  # the top-level action now running
    attempts: list[Attempt] = field(default_factory=list)
    active: list[Attempt] = field(default_factory=list)  # stack: nominal attempt, then recovery attempts
    log: list[dict] = field(default_factory=list)  # tree-side decisions (commit, done, failed), for events
    _ids: itertools.count = field(default_factory=itertools.count, repr=False)

    @property
    def current(self) -> Attempt | None:
        return self.active[-1] if self.active else None

    def closed(self, action: str) -> bool:
        return action in self.done or action in self.failed

    def all_closed(self) -> bool:
        return all(self.closed(a) for a in self.actions)

    def start_refusal(self, action: str) -> str | None:
        """Why a top-level `Check precondition` of `action` fails before reading any prediction (None:
        it reads the action's latest prediction this tick). One rule for the tree and for the monitor,
        which evaluates a frame with nothing running only when some action's check will read it."""
        if action in self.blocked:
            return "halted earlier; waits for progress"
        if self.closed(action):
            return "closed"
        if self.committed not in (None, action):
            return f"{self.committed!r} is running"
        return None

    def new_attempt(self, action: str, top: str, role: str, tick: int) -> Attempt:
        # only after this action's own effect check failed (re-grasp): the label rules make that attempt's
        # aftermath `unsatisfied`. A redo after a lost effect (a drop during a later action) or after a
        # halt has no such labels, and its precondition may really be gone (a toppled bottle).
        repeat = any(x.action == action and x.outcome == "effect_failed" for x in self.attempts)
        att = Attempt(next(self._ids), action, top, role, start_tick=tick, repeat=repeat)
        self.attempts.append(att)
        self.active.append(att)
        return att

    def close_attempt(self, att: Attempt, outcome: str) -> None:
        if att.closed:
            return
        att.closed, att.outcome, att.phase = True, outcome, None
        if att.skill is not None and att.skill.phase != DONE and outcome != "success":
            att.skill.cancel()
        if att in self.active:
            self.active.remove(att)


@dataclass
class TreeContext:
    """The tree's view of the world and of the monitor's latest predictions."""

    world: MonitorWorld | None  # None: a tree that is drawn, never ticked (`suite_tree`)
    state: ExecutionState
    predicted: Callable[[str], int | None]  # latest predicted class of an action (None: no result yet)
    effect_verdict: Callable[[Attempt], bool | None]  # True ok / False anomaly / None keep waiting
    # after the approach: True go on to the core motion / False hold still (the precondition is in doubt)
    pre_verdict: Callable[[Attempt], bool] = lambda att: True
    tick: int = 0
    _ticks_at_start: int = 0
    # the task's suite (node labels, recoveries); None: the world's `suite`, if it has one
    suite: Suite | None = None

    @property
    def task_suite(self) -> Suite | None:
        return self.suite if self.suite is not None else getattr(self.world, "suite", None)

    def begin_tick(self, tick: int) -> None:
        self.tick = tick
        self._ticks_at_start = self.world.ticks if self.world is not None else 0

    def can_move(self) -> bool:
        """At most one world tick per tree tick."""
        return self.world is not None and self.world.ticks == self._ticks_at_start


# -- behaviours ----------------------------------------------------------------------------------------


class _Slot:
    """Holds the attempt of one action subtree (the subtree's nodes share it)."""

    def __init__(self, action: str, top: str, role: str):
        self.action, self.top, self.role = action, top, role
        self.attempt: Attempt | None = None


class CheckPrecondition(py_trees.behaviour.Behaviour):
    def __init__(self, ctx: TreeContext, slot: _Slot, top_level: bool):
        super().__init__("Check precondition")
        self.ctx, self.slot, self.top_level = ctx, slot, top_level

    def update(self) -> Status:
        st, a = self.ctx.state, self.slot.action
        refusal = (
            st.start_refusal(a)
            if self.top_level
            else ("halted earlier; waits for progress" if self.slot.top in st.blocked else None)
        )
        if refusal is not None:
            self.feedback_message = refusal
            return Status.FAILURE
        pred = self.ctx.predicted(a)
        if not self.top_level and a == self.slot.top:
            # A retry of the action whose effect check just failed (re-grasp): the labels call the
            # frames after a failed attempt `unsatisfied`, though the world is back in the pre-state,
            # so a trained model rarely says `precondition` there. Retry unless the effect is seen.
            if pred == EFFECT:
                self.feedback_message = "effect already predicted: no retry needed"
                return Status.FAILURE
        elif pred != PRECONDITION:
            self.feedback_message = "precondition not predicted"
            return Status.FAILURE
        if self.top_level:
            if st.committed != a:
                st.log.append({"event": "commit", "action": a, "tick": self.ctx.tick})
            st.committed = a
        self.slot.attempt = st.new_attempt(a, self.slot.top, self.slot.role, self.ctx.tick)
        st.log.append(
            {
                "event": "start",
                "action": a,
                "tick": self.ctx.tick,
                "role": self.slot.role,
                "attempt": self.slot.attempt.id,
            }
        )
        self.slot.attempt.phase = "pre"
        return Status.SUCCESS


class _Motion(py_trees.behaviour.Behaviour):
    """Steps the attempt's skill while it is in `phase`."""

    phase = "pre"

    def __init__(self, name: str, ctx: TreeContext, slot: _Slot):
        super().__init__(name)
        self.ctx, self.slot = ctx, slot

    def update(self) -> Status:
        att = self.slot.attempt
        if att is None or att.closed:
            return Status.FAILURE
        if att.halted:
            self.feedback_message = "halted by an anomaly"
            return Status.FAILURE
        if att.skill is None:
            if self.ctx.world is None:
                raise RuntimeError("this tree was built to be drawn (no world); give TreeContext a world to tick it")
            att.skill = self.ctx.world.start(att.action)
        if att.skill.phase != self.phase:
            return Status.SUCCESS
        if not self.ctx.can_move():
            return Status.RUNNING
        att.skill.step()
        att.phase = self.phase  # the frame after this step shows this phase's motion
        return Status.SUCCESS if att.skill.phase != self.phase else Status.RUNNING


class Approach(_Motion):
    phase = "pre"


class CoreMotion(_Motion):
    phase = "core"


class SetFlag(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, slot: _Slot, flag: str):
        super().__init__(name)
        self.slot, self.flag = slot, flag

    def update(self) -> Status:
        if self.slot.attempt is None:
            return Status.FAILURE
        setattr(self.slot.attempt, self.flag, True)
        return Status.SUCCESS


class HasFlag(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, slot: _Slot, flag: str):
        super().__init__(name)
        self.slot, self.flag = slot, flag

    def update(self) -> Status:
        att = self.slot.attempt
        return Status.SUCCESS if att is not None and getattr(att, self.flag) else Status.FAILURE


class PreMotionFinished(py_trees.behaviour.Behaviour):
    """Ends the pre-motion only when the precondition is not in doubt.

    With a slow model many frames of a short approach are dropped, so a precondition lost during it
    (bottle taken away) can miss the 8-frame rule before the core motion starts, and the core phase
    is not checked. Holding still while a mismatch streak is open lets the rule decide first.
    """

    def __init__(self, ctx: TreeContext, slot: _Slot):
        super().__init__("Pre-Motion finished")
        self.ctx, self.slot = ctx, slot

    def update(self) -> Status:
        att = self.slot.attempt
        if att is None or att.closed or att.halted:
            return Status.FAILURE
        if not self.ctx.pre_verdict(att):
            att.pre_hold_ticks += 1
            self.feedback_message = "precondition in doubt: holding"
            return Status.RUNNING  # the monitor idles the world this tick
        att.pre_finished = True
        return Status.SUCCESS


class CheckEffect(py_trees.behaviour.Behaviour):
    """Holds still through the effect frames, then waits for the monitor's verdict on them."""

    def __init__(self, ctx: TreeContext, slot: _Slot):
        super().__init__("Check effect and set flag")
        self.ctx, self.slot = ctx, slot

    def update(self) -> Status:
        att, st = self.slot.attempt, self.ctx.state
        if att is None or att.closed:
            return Status.FAILURE
        att.phase = "post"
        if att.effect_failed:
            st.close_attempt(att, "effect_failed")
            self.feedback_message = "effect not observed: flag set"
            return Status.FAILURE
        if att.skill is not None and att.skill.phase == "post":
            if self.ctx.can_move():
                att.skill.step()
            return Status.RUNNING
        verdict = self.ctx.effect_verdict(att)
        if verdict is None:
            att.post_ticks_after_skill += 1
            return Status.RUNNING  # the monitor idles the world this tick
        if verdict is False:
            att.effect_failed = True
            st.close_attempt(att, "effect_failed")
            return Status.FAILURE
        st.close_attempt(att, "success")
        st.done.add(att.action)
        st.blocked.clear()  # the world changed by the robot's doing: halted actions may be feasible now
        st.log.append({"event": "done", "action": att.action, "tick": self.ctx.tick, "role": att.role})
        return Status.SUCCESS


class ActionBranch(py_trees.composites.Sequence):
    """A task action's branch: releases the commitment and records the outcome when it ends."""

    def __init__(self, name: str, ctx: TreeContext, slot: _Slot, children, recovery: Recovery | None):
        super().__init__(name, memory=True, children=children)
        self.ctx, self.slot, self.recovery = ctx, slot, recovery

    def terminate(self, new_status: Status) -> None:
        # Called on SUCCESS/FAILURE and on every INVALID (priority interrupt, fresh restart): idempotent.
        st, a = self.ctx.state, self.slot.action
        att = self.slot.attempt
        if new_status == Status.SUCCESS:
            if att is not None and att.effect_failed and self.recovery is not None:
                st.recovered[a] = self.recovery.name
                st.done.add(a)
                st.blocked.clear()
                st.log.append(
                    {"event": "recovered", "action": a, "tick": self.ctx.tick, "recovery": self.recovery.name}
                )
        else:
            for x in [x for x in st.active if x.top == a]:
                st.close_attempt(x, "halted" if x.halted else "cancelled")
            if att is not None and att.effect_failed and a not in st.blocked and not st.closed(a):
                st.failed.add(a)  # every recovery try failed: close the action
                st.log.append({"event": "failed", "action": a, "tick": self.ctx.tick})
        if st.committed == a:
            st.committed = None
        self.slot.attempt = None


class Idle(py_trees.behaviour.Behaviour):
    def __init__(self):
        super().__init__("Idle")

    def update(self) -> Status:
        return Status.RUNNING


# -- builders ------------------------------------------------------------------------------------------


def _execution(ctx: TreeContext, slot: _Slot, top_level: bool) -> list[py_trees.behaviour.Behaviour]:
    pre = py_trees.composites.Sequence(
        "Pre-Motion Execution",
        memory=True,
        children=[
            CheckPrecondition(ctx, slot, top_level),
            Approach(_labels(slot.action, ctx.task_suite).approach_label, ctx, slot),
            PreMotionFinished(ctx, slot),
        ],
    )
    core = py_trees.composites.Sequence(
        "Transition-Motion Execution",
        memory=True,
        children=[
            HasFlag("Has Pre-Motion finished?", slot, "pre_finished"),
            CoreMotion(_labels(slot.action, ctx.task_suite).core_label, ctx, slot),
            SetFlag("Transition-Motion finished", slot, "transition_finished"),
        ],
    )
    return [pre, core]


def _sub_action(ctx: TreeContext, action: str, top: str, role: str) -> py_trees.behaviour.Behaviour:
    """A recovery step: the same three phases, its precondition checked but no commitment."""
    slot = _Slot(action, top, role)
    effect = py_trees.composites.Sequence(
        "Effect check",
        memory=True,
        children=[
            HasFlag("Has Transition-Motion finished?", slot, "transition_finished"),
            CheckEffect(ctx, slot),
        ],
    )
    return py_trees.composites.Sequence(action, memory=True, children=_execution(ctx, slot, False) + [effect])


def action_branch(ctx: TreeContext, action: str, recovery: Recovery | None) -> ActionBranch:
    slot = _Slot(action, action, "nominal")
    outcome: list[py_trees.behaviour.Behaviour] = [CheckEffect(ctx, slot)]
    if recovery is not None:
        for i in range(recovery.tries):
            label = f"Recovery: {recovery.name}" + (f" (try {i + 1})" if recovery.tries > 1 else "")
            steps = [_sub_action(ctx, a, action, recovery.name) for a in recovery.actions]
            outcome.append(py_trees.composites.Sequence(label, memory=True, children=steps))
    effect = py_trees.composites.Sequence(
        "Effect check",
        memory=True,
        children=[
            HasFlag("Has Transition-Motion finished?", slot, "transition_finished"),
            py_trees.composites.Selector("Effect or recovery", memory=True, children=outcome)
            if len(outcome) > 1
            else outcome[0],
        ],
    )
    return ActionBranch(action, ctx, slot, _execution(ctx, slot, True) + [effect], recovery)


def build_tree(ctx: TreeContext, recoveries: dict[str, Recovery] | None = None) -> py_trees.composites.Selector:
    """Root selector over the task's actions by priority (task order), then Idle; recoveries default to
    the suite's."""
    recoveries = default_recoveries(ctx.state.actions, ctx.task_suite) if recoveries is None else recoveries
    children = [action_branch(ctx, a, recoveries.get(a)) for a in ctx.state.actions]
    return py_trees.composites.Selector("Root", memory=False, children=children + [Idle()])


def suite_tree(suite: Suite) -> py_trees.composites.Selector:
    """The tree of a suite's task, for drawing: no world, nothing predicted (any suite, with or without a
    simulator)."""
    ctx = TreeContext(None, ExecutionState(suite.task), lambda a: None, lambda att: None, suite=suite)
    return build_tree(ctx)


def render_tree(root: py_trees.behaviour.Behaviour, out_dir=None, name: str = "behavior_tree") -> dict[str, str]:
    """Unicode text always; Graphviz .dot text always; PNG/SVG only if the `dot` program exists."""
    import shutil
    from pathlib import Path

    text = py_trees.display.unicode_tree(root)
    out = {"text": text}
    if out_dir is None:
        return out
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.txt").write_text(text + "\n", encoding="utf-8")
    out["txt"] = str(out_dir / f"{name}.txt")
    try:
        graph = py_trees.display.dot_tree(root)
        (out_dir / f"{name}.dot").write_text(graph.to_string(), encoding="utf-8")
        out["dot"] = str(out_dir / f"{name}.dot")
        if shutil.which("dot"):
            graph.write_png(str(out_dir / f"{name}.png"))
            out["png"] = str(out_dir / f"{name}.png")
    except Exception as exc:  # pydot missing or graphviz failure: the text rendering stays
        out["dot_error"] = f"{type(exc).__name__}: {exc}"
    return out
