"""The per-frame monitoring loop: tick the tree, capture a frame, evaluate it, decide.

Each control tick (1/fps s of world time):
1. collect the inference results that are ready (never wait for one);
2. feed each result to the 8-frame rule (`conditionnet.anomaly.ConsecutiveMismatchFilter`, one per skill
   attempt, kept by a `conditionnet.monitor.live.LiveMonitor` as for a robot or a recording) with the
   phase the tree was in *when that frame was captured*; a new anomaly produces a decision at once (pre
   phase: halt, next feasible action by priority; effect phase: recovery flag);
3. tick the behaviour tree (which moves the robot by at most one tick; Idle/waiting ticks idle the world);
4. apply any scenario perturbation due now; capture the camera frame;
5. hand the frame to the evaluator: if it is still busy with an older frame, the frame is dropped
   (counted) — the monitor always works on the newest frame and a slow model never blocks the tree.
   A frame whose result no node of the tree would read is skipped instead (counted, with the reason):
   - `core`: the running attempt is in its core motion, where the anomaly rule is suspended. No node
     reads a core frame's answer: the effect check counts effect-phase frames only, and the latest
     prediction is read at the end of an approach, while nothing runs, or when a recovery step
     starts, each time after newer pre-phase, effect-phase or anomaly-deciding frames;
   - `idle`: nothing is running and no action's `Check precondition` gets as far as reading a
     prediction (every open action halted and blocked, or every action closed); that cannot change
     before some action starts, which needs such a check.
   The evaluator is then free for the next checked frame: with a slow model the effect phase starts
   with an evaluation instead of waiting for the last core frame's.

An answer below `MonitorConfig.min_confidence` is `uncertain` (`conditionnet.monitor.live`): the rule skips
it, no `Check precondition` takes it for the precondition, and the effect check does not count it among the
frames it waits for. An effect check that ends without one confident effect frame accepts the effect, as one
with no evaluated frame does, and says so (an `unverified` tree event, counted in the summary). The oracle's
measured labels are never uncertain.

Two evaluators implement step 5:
- `VirtualLatencyEvaluator` (default): runs the source synchronously but releases its result on the
  *world* clock, `latency_s` after the capture (a fixed value, e.g. a fake latency in tests, or the
  measured wall time of the inference): reproducible, and faithful to a camera at `fps` even when the
  simulator itself renders slower than real time.
- `ThreadedEvaluator`: a worker thread and the wall clock (`clock=` injectable); with `pace=True` the
  loop runs in real time.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from conditionnet.anomaly import DEFAULT_WINDOW, expectation, expected_class
from conditionnet.datasets.format import CONDITION_CLASSES, PRECONDITION, UNSATISFIED

from .bt import Attempt, ExecutionState, Recovery, TreeContext, build_tree, default_recoveries
from .condition_sources import ConditionSource, Observation
from .live import (
    DEFAULT_MIN_CONFIDENCE,
    UNCERTAIN_CLASS,
    LiveMonitor,
    answer,
    answer_name,
    check_min_confidence,
    mismatch_probability,
)
from .world import MonitorWorld, Perturbation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MonitorConfig:
    window: int = DEFAULT_WINDOW  # consecutive mismatching frames for an anomaly
    # calibrated alarms: action -> phase -> window (`conditionnet calibrate`); None: `window` everywhere
    windows: Mapping[str, Mapping[str, int]] | None = None
    max_ticks: int = 3000
    idle_stop_ticks: int = 30  # stop after this many consecutive Idle ticks (nothing feasible)
    effect_wait_ticks: int = 40  # most extra ticks the effect check waits for enough evaluated frames
    pre_wait_ticks: int = 40  # most ticks the end of an approach is held while a pre-phase mismatch streak is open
    latency_s: float | None = 0.0  # virtual evaluator: None = measured wall time of each inference
    threaded: bool = False  # real worker thread + wall clock instead of the virtual evaluator
    pace: bool = False  # threaded only: sleep so ticks run at the camera rate
    render: bool = True  # capture camera images (the oracle without video does not need pixels)
    # measure the world's state at every capture even when a model answers: events then say, per frame,
    # what the sim measured, so a missed failure or a false alarm can be told from a real one
    record_truth: bool = True
    # evaluate only frames some node reads (see the module docstring); False evaluates every frame, for
    # comparison: the decisions are the same up to which frames a slow evaluator drops
    skip_unread: bool = True
    # an answer whose most probable class is less likely than this is `uncertain` (0: never; the oracle never is)
    min_confidence: float = DEFAULT_MIN_CONFIDENCE

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"MonitorConfig.window must be >= 1, got {self.window}")
        check_min_confidence(self.min_confidence)


@dataclass
class Result:
    obs: Observation
    probs: np.ndarray  # (A, 3)
    latency_s: float


# -- evaluators ----------------------------------------------------------------------------------------


class VirtualLatencyEvaluator:
    """One inference at a time; results become visible `latency` seconds of world time after capture."""

    def __init__(
        self,
        source: ConditionSource,
        latency_s: float | None = 0.0,
        wall_clock: Callable[[], float] = time.perf_counter,
    ):
        self.source, self.latency_s, self.wall_clock = source, latency_s, wall_clock
        self._pending: tuple[float, Result] | None = None

    def busy(self, now: float) -> bool:
        return self._pending is not None and self._pending[0] > now + 1e-9

    def submit(self, obs: Observation, now: float) -> bool:
        if self.busy(now):
            return False
        t0 = self.wall_clock()
        probs = self.source.predict(obs)
        measured = self.wall_clock() - t0
        latency = measured if self.latency_s is None else float(self.latency_s)
        if self._pending is not None:  # ready but not yet polled: keep it, it is older
            raise RuntimeError("poll() before submit(): an unread result would be lost")
        self._pending = (now + latency, Result(obs, probs, measured))
        return True

    def poll(self, now: float) -> list[Result]:
        if self._pending is not None and self._pending[0] <= now + 1e-9:
            res = self._pending[1]
            self._pending = None
            return [res]
        return []

    def in_flight(self) -> Observation | None:
        return None if self._pending is None else self._pending[1].obs

    def drain(self) -> list[Result]:
        res = [] if self._pending is None else [self._pending[1]]
        self._pending = None
        return res

    def close(self) -> None:
        pass


class ThreadedEvaluator:
    """A worker thread runs the source; a frame that arrives while it is busy is dropped."""

    def __init__(self, source: ConditionSource, clock: Callable[[], float] = time.perf_counter):
        self.source, self.clock = source, clock
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="conditionnet-monitor")
        self._future: Future | None = None
        self._obs: Observation | None = None
        self._ready: list[Result] = []

    def _run(self, obs: Observation) -> Result:
        t0 = self.clock()
        probs = self.source.predict(obs)
        return Result(obs, probs, self.clock() - t0)

    def busy(self, now: float) -> bool:
        return self._future is not None and not self._future.done()

    def submit(self, obs: Observation, now: float) -> bool:
        if self.busy(now):
            return False
        if self._future is not None:  # finished since the last poll: keep it for the next poll
            self._ready.append(self._future.result())
        self._obs = obs
        self._future = self._pool.submit(self._run, obs)
        return True

    def poll(self, now: float) -> list[Result]:
        out, self._ready = self._ready, []
        if self._future is not None and self._future.done():
            fut, self._future = self._future, None
            out.append(fut.result())
        return out

    def in_flight(self) -> Observation | None:
        return None if self._future is None else self._obs

    def drain(self) -> list[Result]:
        out, self._ready = self._ready, []
        if self._future is not None:
            fut, self._future = self._future, None
            out.append(fut.result())
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True)


# -- scenario triggers -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trigger:
    """Apply `perturbation` when the `nth` attempt of `action` has spent `offset` ticks in `phase`."""

    perturbation: Perturbation
    action: str
    phase: str  # pre | core | post
    offset: int = 0
    nth: int = 1  # which attempt of the action (1 = first)


# -- the loop ------------------------------------------------------------------------------------------


@dataclass
class AnomalyEvent:
    frame: int
    tick: int  # tick at which the result arrived and the decision was taken
    action: str
    phase: str
    attempt: int
    role: str
    decision: str
    rule: str = "consecutive"  # or "short-phase" (phase shorter than the window, every frame mismatched)


@dataclass
class MonitorRun:
    """Everything a run produced (events are also streamed to `on_event`)."""

    actions: tuple[str, ...]
    fps: float
    ticks: int
    frames_captured: int
    frames_evaluated: int
    frames_dropped: int  # needed by the tree but captured while the evaluator was busy
    frames_skipped: int  # read by no node (core motion, idle with nothing to check): never evaluated
    anomalies: list[AnomalyEvent]
    done: list[str]
    failed: list[str]
    recovered: dict[str, str]
    halted: list[str]
    task_result: str  # finished | finished_with_recovery | idle | timeout
    frame_labels: list[dict]  # per frame: tick, action, phase, attempt
    results: list[dict]  # per evaluated frame: frame, tick_arrived, probs, predicted, expected
    tree_log: list[dict]
    latency_ms: list[float]
    # evaluated frames of a checked phase whose answer for the running action was uncertain
    frames_uncertain: int = 0
    # effect checks that accepted the effect without one confident effect frame (tree events `unverified`)
    unverified: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        return {
            "task_result": self.task_result,
            "anomalies": [asdict(a) for a in self.anomalies],
            "done": self.done,
            "failed": self.failed,
            "recovered": self.recovered,
            "halted": self.halted,
            "ticks": self.ticks,
            "frames_captured": self.frames_captured,
            "frames_evaluated": self.frames_evaluated,
            "frames_dropped": self.frames_dropped,
            "frames_skipped": self.frames_skipped,
            "frames_uncertain": self.frames_uncertain,
            "unverified": self.unverified,
        }


class Monitor:
    """Runs a task on a world with a condition source; see the module docstring for the tick order."""

    def __init__(
        self,
        world: MonitorWorld,
        source: ConditionSource,
        config: MonitorConfig = MonitorConfig(),
        triggers: Sequence[Trigger] = (),
        recoveries: dict[str, Recovery] | None = None,
        evaluator=None,
        predecessors: dict[str, tuple[str, ...]] | None = None,
        on_event: Callable[[dict], None] | None = None,
        on_frame: Callable[[np.ndarray | None, dict], None] | None = None,
    ):
        if tuple(source.actions) != tuple(world.actions):
            raise ValueError(f"source actions {source.actions} differ from the world's task {world.actions}")
        self.world, self.source, self.config = world, source, config
        self.actions = tuple(world.actions)
        self.index = {a: i for i, a in enumerate(self.actions)}
        self.triggers = list(triggers)
        # the recoveries of the world's suite (a world without one: a plain retry per action)
        suite = getattr(world, "suite", None)
        self.recoveries = default_recoveries(self.actions, suite) if recoveries is None else recoveries
        # whose effect is each action's precondition (default: the previous action of the task)
        self.predecessors = (
            predecessors
            if predecessors is not None
            else {a: ((self.actions[i - 1],) if i > 0 else ()) for i, a in enumerate(self.actions)}
        )
        if evaluator is None:
            evaluator = (
                ThreadedEvaluator(source) if config.threaded else VirtualLatencyEvaluator(source, config.latency_s)
            )
        self.evaluator = evaluator
        self.on_event, self.on_frame = on_event, on_frame

        self.state = ExecutionState(self.actions)
        self.ctx = TreeContext(world, self.state, self._predicted, self._effect_verdict, self._pre_verdict)
        self.tree = build_tree(self.ctx, self.recoveries)
        # measured labels are exact: only a model's answer can be uncertain
        self.min_confidence = 0.0 if getattr(source, "exact", False) else config.min_confidence
        # the anomaly rule per attempt, shared with robots and recordings (the tree keeps the decisions)
        self.live = LiveMonitor(
            self.actions, window=config.window, windows=config.windows, min_confidence=self.min_confidence
        )
        self.latest: dict[str, int] = {}  # per action: the latest answer (a class or UNCERTAIN_CLASS)
        self.latest_confident: dict[str, int] = {}  # per action: the latest confident class
        self.unverified: list[dict] = []
        self.latest_probs: np.ndarray | None = None
        self.anomalies: list[AnomalyEvent] = []
        self.halted: list[str] = []
        self.phase_ticks: dict[tuple[int, str], int] = {}
        self.nth_attempt: dict[str, int] = {}
        self.fired: set[int] = set()
        self.frame_labels: list[dict] = []
        self.results: list[dict] = []
        self._pending_decisions: list[tuple[Attempt, str, str]] = []
        self._t0_wall = None

    # -- callbacks used by the tree --
    def _predicted(self, action: str) -> int | None:
        return self.latest.get(action)

    def _evaluating(self, att: Attempt, phase: str | None = None) -> bool:
        """Whether the frame being evaluated now was captured during `att` (in `phase`, if given)."""
        obs = self.evaluator.in_flight()
        if obs is None or obs.context.get("attempt") != att.id:
            return False
        return phase is None or obs.context.get("phase") == phase

    def _open_streak(self, att: Attempt, phase: str) -> int:
        """Consecutive mismatching evaluated frames of `att` in `phase`, so far (0 in another phase)."""
        return self.live.streak(att.id, phase)

    def _pre_verdict(self, att: Attempt) -> bool:
        """Go on to the core motion unless the precondition looks lost: hold (bounded) while a pre-phase
        streak of `unsatisfied` is open, or an approach frame is still being evaluated, so the 8-frame
        rule can decide first.

        A streak of `effect` at the end of an approach is the grasp pose resembling the action's result,
        not a lost precondition; holding still there would keep that pose in view until it fires, so the
        core motion starts, as in the paper's tree.
        """
        if att.pre_hold_ticks >= self.config.pre_wait_ticks:
            return True
        if self._evaluating(att, "pre"):
            return False  # the last approach frame is still being evaluated: its answer may open a streak
        if self._open_streak(att, "pre") == 0:
            return True
        # the streak's kind is its last confident frame's: an uncertain frame since then settles nothing
        return self.latest_confident.get(att.action) != UNSATISFIED

    def _effect_verdict(self, att: Attempt) -> bool | None:
        if att.effect_failed:
            return False
        if self._evaluating(att):
            return None  # a frame of this effect phase is still being evaluated
        n = self.live.judged(att.id, "post")  # confident frames only: an uncertain one confirms nothing
        uncertain = self.live.uncertain(att.id, "post")
        streak = self._open_streak(att, "post")
        if n >= self.live.window_for(att.action, "post") and streak == 0:
            return True
        if att.post_ticks_after_skill < self.config.effect_wait_ticks:
            return None
        # Waited long enough: fewer confident frames than the window (or a streak still open). The
        # dataset rule for a phase shorter than the window: anomalous iff every one of its evaluated frames
        # is a confident mismatch (an uncertain frame is not a mismatch).
        if n > 0 and streak == n + uncertain:
            self._pending_decisions.append((att, "post", "short-phase"))
            return False
        if self.live.matched(att.id, "post") == 0:
            # accepted as when no frame could be evaluated, but not silently: nothing confirmed the effect
            entry = {"event": "unverified", "action": att.action, "tick": self.ctx.tick, "attempt": att.id}
            entry.update({"phase": "post", "frames": n + uncertain, "uncertain": uncertain})
            self.state.log.append(entry)
            self.unverified.append(entry)
            log.info("effect of %s accepted unverified (%d evaluated frames, %d uncertain)", att.action, n, uncertain)
        return True

    # -- helpers --
    def _now(self, tick: int) -> float:
        if isinstance(self.evaluator, ThreadedEvaluator):
            return self.evaluator.clock()
        return tick / self.world.fps

    def _emit(self, event: dict) -> None:
        if self.on_event is not None:
            self.on_event(event)

    def _decide(self, att: Attempt, phase: str, frame: int, tick: int, rule: str) -> AnomalyEvent:
        st = self.state
        top = att.top
        if phase == "pre":
            if att.closed:
                decision = f"none: {att.action} attempt already over"
            else:
                att.halted = True
                if att.skill is not None:
                    att.skill.cancel()
                for x in [x for x in st.active if x.top == top]:
                    x.halted = True
                    st.close_attempt(x, "halted")
                st.blocked.add(top)
                if st.committed == top:
                    st.committed = None
                self.halted.append(top)
                decision = f"halt {top}"
                lost = [
                    p for p in self.predecessors.get(top, ()) if p in st.done and self.latest.get(p) == PRECONDITION
                ]
                if lost:
                    # The world is back in the pre-state of the action that provided this precondition
                    # (e.g. the bottle was dropped): its effect is lost, so it is pending again and,
                    # having the higher priority, runs next.
                    for p in lost:
                        st.done.discard(p)
                        st.recovered.pop(p, None)
                    decision += f"; effect of {lost[0]!r} lost -> redo {lost[0]}"
                else:
                    decision += "; next feasible action by priority"
        else:
            if att.closed and att.outcome == "success":
                decision = f"none: {att.action} effect already accepted"
            else:
                att.effect_failed = True
                rec = self.recoveries.get(top)
                if att.role == "nominal":
                    decision = f"recover {top}: {rec.name}" if rec else f"no recovery for {top}: give up"
                else:
                    decision = f"{att.role}: {att.action} failed again; next try or give up"
        ev = AnomalyEvent(frame, tick, att.action, phase, att.id, att.role, decision, rule)
        self.anomalies.append(ev)
        log.info("anomaly at frame %d (%s, %s): %s", frame, att.action, phase, decision)
        return ev

    def _measured(self, obs: Observation) -> dict:
        """The sim's label per action at capture, by name ({} when the world was not measured)."""
        if obs.oracle is None:
            return {}
        return {"measured": {a: CONDITION_CLASSES[obs.oracle[a]] for a in self.actions}}

    def _on_result(self, res: Result, tick: int) -> dict:
        obs = res.obs
        self.latest_probs = res.probs
        self.latest = {a: answer(res.probs[i], self.min_confidence) for i, a in enumerate(self.actions)}
        self.latest_confident.update({a: c for a, c in self.latest.items() if c != UNCERTAIN_CLASS})
        ctx = obs.context
        rec = {
            "frame": obs.frame,
            "tick": tick,
            "latency_ms": round(res.latency_s * 1e3, 3),
            "action": ctx.get("action"),
            "phase": ctx.get("phase"),
            "attempt": ctx.get("attempt"),
            "probs": {a: [round(float(p), 4) for p in res.probs[i]] for i, a in enumerate(self.actions)},
            "predicted": None,
            "expected": None,
            "mismatches": 0,
            "anomaly": None,
            "uncertain": [a for a in self.actions if self.latest[a] == UNCERTAIN_CLASS],
        }
        rec.update(self._measured(obs))
        att_id = ctx.get("attempt")
        if att_id is not None:
            att = self.state.attempts[att_id]
            phase = ctx["phase"]
            pred = self.latest[att.action]
            rec["predicted"] = answer_name(pred)
            if att_id not in self.live.attempts:
                self.live.new_attempt(att.action, att.repeat, attempt=att_id)
            rec["expected"] = self.live.expectation(att_id, phase)
            p_mismatch = mismatch_probability(res.probs[self.index[att.action]], phase, att.repeat)
            fired = self.live.judge(att_id, phase, pred, p_mismatch, obs.frame)
            rec["mismatches"] = self.live.streak(att_id, phase)
            if fired:
                ev = self._decide(att, phase, obs.frame, tick, "consecutive")
                rec["anomaly"] = asdict(ev)
        self.results.append(rec)
        return rec

    def _skip_reason(self, cur: Attempt | None) -> str | None:
        """Why no node will read the result of the frame captured now (None: evaluate it)."""
        if not self.config.skip_unread:
            return None
        if cur is not None:
            # the filter ignores a phase without an expectation (core), and nothing else reads its frames
            return cur.phase if expected_class(cur.phase) is None else None
        st = self.state
        if st.committed is None and all(st.start_refusal(a) is not None for a in self.actions):
            return "idle"
        return None

    def _check_triggers(self, att: Attempt | None) -> list[str]:
        applied = []
        if att is None or att.phase is None:
            return applied
        key = (att.id, att.phase)
        n = self.phase_ticks.get(key, 0)
        self.phase_ticks[key] = n + 1
        for i, trig in enumerate(self.triggers):
            if i in self.fired or trig.action != att.action or trig.phase != att.phase:
                continue
            nth = sum(1 for x in self.state.attempts if x.action == att.action and x.id <= att.id)
            if nth == trig.nth and n == trig.offset:
                self.world.apply(trig.perturbation)
                self.fired.add(i)
                applied.append(trig.perturbation.kind)
        return applied

    def run(self) -> MonitorRun:
        cfg, st = self.config, self.state
        captured = evaluated = dropped = skipped = 0
        idle_run = 0
        tick = 0
        task_result = "timeout"
        period = 1.0 / self.world.fps
        wall0 = time.perf_counter()
        try:
            for tick in range(cfg.max_ticks):
                now = self._now(tick)
                # 1-2. results that are ready, and the decisions they cause
                received = [self._on_result(r, tick) for r in self.evaluator.poll(now)]
                evaluated += len(received)
                # 3. tree tick (the robot moves at most one tick)
                self.ctx.begin_tick(tick)
                ticks_before = self.world.ticks
                self.tree.tick_once()
                if self.world.ticks == ticks_before:
                    self.world.idle_step()
                for att, phase, rule in self._pending_decisions:
                    ev = self._decide_short(att, phase, tick, rule)
                    received.append({"frame": ev.frame, "anomaly": asdict(ev), "tick": tick, "short_phase": True})
                self._pending_decisions.clear()
                cur = st.current
                node = self.tree.tip().name if self.tree.tip() is not None else None
                # 4. perturbations, capture
                applied = self._check_triggers(cur)
                label = {
                    "frame": tick,
                    "tick": tick,
                    "action": cur.action if cur else None,
                    "phase": cur.phase if cur else None,
                    "attempt": cur.id if cur else None,
                    "role": cur.role if cur else None,
                    "top": st.committed,
                }
                self.frame_labels.append(label)
                skip = self._skip_reason(cur)
                evaluate = skip is None
                image = self.world.render() if cfg.render or (evaluate and self.source.needs_image) else None
                captured += 1
                # 5. evaluate the newest frame, or drop it (evaluator busy), or skip it (nothing reads it)
                accepted = False
                if evaluate:
                    oracle = self.world.measure(self.actions) if self.source.needs_oracle or cfg.record_truth else None
                    obs = Observation(
                        tick,
                        tick,
                        tick * period,
                        image,
                        oracle,
                        {"attempt": label["attempt"], "action": label["action"], "phase": label["phase"]},
                    )
                    accepted = self.evaluator.submit(obs, self._now(tick))
                    dropped += 0 if accepted else 1
                else:
                    skipped += 1
                event = {
                    **label,
                    "node": node,
                    "dropped": evaluate and not accepted,
                    "skipped": skip,
                    "perturbation": applied or None,
                    "results": received,
                    "decisions": [r["anomaly"]["decision"] for r in received if r.get("anomaly")],
                    "tree": [e for e in st.log if e["tick"] == tick],
                }
                self._emit(event)
                if self.on_frame is not None:
                    self.on_frame(
                        image,
                        {
                            **label,
                            "results": received,
                            "latest": self.latest,
                            "latest_probs": self.latest_probs,
                            "anomalies": self.anomalies,
                            "expected": expectation(cur.phase, cur.repeat) if cur else None,
                        },
                    )
                # stop conditions
                if st.all_closed() and st.committed is None:
                    if st.failed:
                        task_result = "finished_with_failures"
                    elif st.recovered or self.anomalies:
                        task_result = "finished_with_recovery"
                    else:
                        task_result = "finished"
                    break
                idle_run = idle_run + 1 if node == "Idle" else 0
                if idle_run >= cfg.idle_stop_ticks:  # nothing feasible for a while (or never): Idle
                    task_result = "idle"
                    break
                if cfg.threaded and cfg.pace:
                    delay = wall0 + (tick + 1) * period - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
            for r in self.evaluator.drain():  # the last frame in flight: recorded, no decision taken
                self.results.append(
                    {
                        "frame": r.obs.frame,
                        "tick": tick,
                        "latency_ms": round(r.latency_s * 1e3, 3),
                        "probs": {a: [round(float(p), 4) for p in r.probs[i]] for i, a in enumerate(self.actions)},
                        "action": r.obs.context.get("action"),
                        "phase": r.obs.context.get("phase"),
                        "attempt": r.obs.context.get("attempt"),
                        "predicted": None,
                        "expected": None,
                        "mismatches": 0,
                        "anomaly": None,
                        "after_stop": True,
                        **self._measured(r.obs),
                    }
                )
                evaluated += 1
        finally:
            self.evaluator.close()
        return MonitorRun(
            actions=self.actions,
            fps=self.world.fps,
            ticks=tick + 1,
            frames_captured=captured,
            frames_evaluated=evaluated,
            frames_dropped=dropped,
            frames_skipped=skipped,
            anomalies=self.anomalies,
            done=[a for a in self.actions if a in st.done],
            failed=[a for a in self.actions if a in st.failed],
            recovered=dict(st.recovered),
            halted=self.halted,
            task_result=task_result,
            frame_labels=self.frame_labels,
            results=self.results,
            tree_log=list(st.log),
            latency_ms=[r["latency_ms"] for r in self.results],
            frames_uncertain=self.live.frames_uncertain,
            unverified=list(self.unverified),
        )

    def _decide_short(self, att: Attempt, phase: str, tick: int, rule: str) -> AnomalyEvent:
        rec = self.recoveries.get(att.top)
        if att.role == "nominal":
            decision = f"recover {att.top}: {rec.name}" if rec else f"no recovery for {att.top}: give up"
        else:
            decision = f"{att.role}: {att.action} failed again; next try or give up"
        last = max((r["frame"] for r in self.results if r.get("attempt") == att.id), default=tick)
        ev = AnomalyEvent(last, tick, att.action, phase, att.id, att.role, decision, rule)
        self.anomalies.append(ev)
        return ev


def write_jsonl(path, events: Sequence[dict]) -> None:
    """Atomic write of one JSON object per line."""
    from conditionnet.fileio import write_text_atomic

    write_text_atomic(path, "".join(json.dumps(e, default=_json_default) + "\n" for e in events))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
