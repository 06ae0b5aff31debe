"""`LiveMonitor`: the monitor's anomaly rule on camera frames from anywhere (a robot, a recording, the simulator).

    from conditionnet.monitor import LiveMonitor
    from conditionnet.prediction import Predictor

    from conditionnet.suites import load_suite

    suite = load_suite("my_task.yaml")              # the task: its actions in priority order
    live = LiveMonitor(suite.task, Predictor.from_run("runs/full"), predecessors=suite.predecessors(suite.task))
    live.skill_started(suite.task[0])               # skill status callbacks ...
    live.phase_changed("pre")
    event = live.step(frame)                        # ... or live.step(frame, suite.task[0], "pre")
    event.probs, event.anomalies, event.feasible    # FrameEvent

Frames are uint8 RGB arrays (H, W, 3) of any size. They are not resized here: the run's backbone (the
Predictor's image encoder) scales the *shorter* side to the run's `features.image_size` (224 px unless the
run was trained at another size; bicubic, antialiased) and cuts out the centre square, so a 640x480 frame
loses 80 columns on each side. Put what matters near the centre of a wide frame, or crop it first.

Per frame the model answers, for every task action, P(precondition), P(effect), P(unsatisfied). The action
being executed is judged with `conditionnet.anomaly.ConsecutiveMismatchFilter`, the rule of the sim monitor
and of `conditionnet evaluate`: `window` (8) consecutive mismatching frames of one phase are an anomaly;
`pre` expects the precondition, `post` the effect, `core` is not checked. A phase that ends with fewer
judged frames than the window is anomalous when every one of them mismatched. A pre-phase anomaly is a
violated precondition: the action is blocked until another action succeeds, and a done action whose
precondition is seen again lost its effect and is pending again (`Anomaly.redo`). A post-phase anomaly is a
failed effect; the next attempt of that action is a retry (its `pre` frames mismatch only when they show the
effect, as in the sim monitor). `FrameEvent.feasible` lists the actions that could run next, in priority
(task) order: not done, not blocked, not running, precondition predicted.

An answer whose most probable class is below `min_confidence` (`DEFAULT_MIN_CONFIDENCE`, 0.5) is `uncertain`
(`FrameEvent.predicted` says so). The rule treats such a frame as unobserved, as `conditionnet evaluate` treats
a frame missing from a segment: it neither extends nor breaks a streak and is never a match, so it satisfies no
precondition (`feasible`) and confirms no effect. It still belongs to its phase: a phase shorter than the
window fires only when every one of its frames is a confident mismatch. A checked phase that ends without an
anomaly and without one confident frame showing what it expects is *unverified* (`Unverified`, in
`FrameEvent.unverified` and `LiveMonitor.unverified`): nothing confirmed it, nothing contradicted it.

The class holds no simulator and imports neither torch nor pybullet; the Predictor it is given does the
inference. It is not thread-safe: call it from one thread (the service runs it on its one inference worker).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from conditionnet.anomaly import (
    DEFAULT_MIN_CONFIDENCE,
    DEFAULT_WINDOW,
    ConsecutiveMismatchFilter,
    expectation,
    expected_class,
)
from conditionnet.datasets.format import CONDITION_CLASSES, EFFECT, PHASES, PRECONDITION

#: What an anomaly in each phase means for the action.
ANOMALY_KINDS = {"pre": "precondition violated", "post": "effect failed"}

UNCERTAIN = "uncertain"
#: The answer code of an uncertain frame: past the class indices, so it can never be read as a class.
UNCERTAIN_CLASS = len(CONDITION_CLASSES)


@dataclass(frozen=True)
class Anomaly:
    """The rule fired for `action` in `phase` at `frame`."""

    action: str
    phase: str
    kind: str  # precondition violated | effect failed
    frame: int
    attempt: int
    rule: str  # consecutive | short-phase (a phase shorter than the window, every frame mismatched)
    streak: int  # mismatching frames in a row when it fired
    confidence: float  # mean probability, over the streak, that the frame does not show what the phase expects
    redo: tuple[str, ...] = ()  # pre only: done actions whose precondition is seen again (effect lost)


@dataclass(frozen=True)
class Unverified:
    """A checked phase of `action` ended without an anomaly and without one confident frame showing what it
    expects (its frames were uncertain, or too few confident mismatches to fire)."""

    action: str
    phase: str
    attempt: int
    frame: int  # the phase's last judged frame
    frames: int  # the phase's frames the model answered
    uncertain: int  # of those, uncertain ones


@dataclass(frozen=True)
class FrameEvent:
    """What one frame told the monitor."""

    frame: int
    action: str | None  # the action being executed (None: nothing runs)
    phase: str | None
    attempt: int | None
    probs: dict[str, tuple[float, float, float]]  # every task action: (precondition, effect, unsatisfied)
    predicted: dict[str, str]  # every task action: its most probable class, or `uncertain`
    expected: str | None  # what the running action's phase expects (None in core / when idle)
    mismatches: int  # the running action's open mismatch streak
    anomalies: tuple[Anomaly, ...]  # raised on this frame, or by a callback since the previous one (short phase)
    feasible: tuple[str, ...]  # actions that could run next, by priority
    latency_ms: float | None = None  # inference time of this frame (None: probabilities were given)
    unverified: tuple[Unverified, ...] = ()  # phases that ended unverified since the previous frame

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Attempt:
    id: int
    action: str
    repeat: bool
    phase: str | None = None
    judged: dict[str, int] = field(default_factory=dict)  # phase -> confident frames judged
    matched: dict[str, int] = field(default_factory=dict)  # phase -> confident frames showing what it expects
    uncertain: dict[str, int] = field(default_factory=dict)  # phase -> uncertain frames
    lengths: dict[str, int] = field(default_factory=dict)  # phase -> its length in frames, when known
    anomaly_phases: set[str] = field(default_factory=set)
    filter: ConsecutiveMismatchFilter | None = None
    streak_probs: list[float] = field(default_factory=list)
    last_frame: int = -1


def check_frame(image) -> np.ndarray:
    """A camera frame as the model takes it, or ValueError saying what is wrong and how to fix it."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ValueError(
            f"frame: expected uint8 pixels, got {arr.dtype} (scale to 0..255 and cast with .astype(np.uint8))"
        )
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(
            f"frame: expected an RGB array of shape (H, W, 3), got {arr.shape} (grey: np.repeat(f[..., None], 3, -1); "
            "RGBA: f[..., :3])"
        )
    if min(arr.shape[:2]) < 1:
        raise ValueError(f"frame: empty image of shape {arr.shape}")
    return arr


def _as_predict(model) -> Callable[[Sequence[np.ndarray], Sequence[str]], np.ndarray] | None:
    if model is None or callable(getattr(model, "predict", None)):
        return None if model is None else model.predict
    if callable(model):
        return model
    raise TypeError(
        f"model: expected a Predictor (with .predict) or a function (images, actions) -> probs, got {model!r}"
    )


class LiveMonitor:
    """The anomaly rule and the feasible-action view over a stream of frames; see the module docstring.

    `model` is a `conditionnet.prediction.Predictor` (or anything with `.predict(images, actions)` returning
    (N, A, 3) probabilities, or such a function itself); None when probabilities come from elsewhere
    (`observe`). `predecessors` maps each action to the actions whose effect is its precondition (default:
    the previous action of the task); `on_event` receives every FrameEvent.
    """

    def __init__(
        self,
        actions: Sequence[str],
        model=None,
        *,
        window: int = DEFAULT_WINDOW,
        windows: Mapping[str, Mapping[str, int]] | None = None,
        predecessors: Mapping[str, Sequence[str]] | None = None,
        on_event: Callable[[FrameEvent], None] | None = None,
        min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    ):
        self.actions = tuple(" ".join(str(a).split()) for a in actions)
        if not self.actions or any(not a for a in self.actions):
            raise ValueError("actions: give the task's action sentences in priority order (none may be empty)")
        if len(set(self.actions)) != len(self.actions):
            raise ValueError(f"actions: each action once, got {list(self.actions)}")
        if int(window) < 1:
            raise ValueError(f"window: expected >= 1 consecutive frames, got {window}")
        self.window = int(window)
        # calibrated alarms (`conditionnet calibrate`): a window per action and phase; others use `window`
        self.windows = {a: {ph: int(k) for ph, k in w.items()} for a, w in (windows or {}).items()}
        bad = [(a, ph, k) for a, w in self.windows.items() for ph, k in w.items() if k < 1]
        if bad:
            raise ValueError(f"windows: expected >= 1 consecutive frames, got {bad[0]}")
        self.min_confidence = check_min_confidence(min_confidence)
        self._predict = _as_predict(model)
        self.index = {a: i for i, a in enumerate(self.actions)}
        self.predecessors = self._check_predecessors(predecessors)
        self.on_event = on_event
        self.latest: dict[str, int] = {}
        self.latest_probs: np.ndarray | None = None
        self.done: set[str] = set()
        self.blocked: set[str] = set()
        self.effect_failed: set[str] = set()  # an attempt's effect check failed: its next attempt is a retry
        self.anomalies: list[Anomaly] = []
        self.unverified: list[Unverified] = []
        self.attempts: dict[int, _Attempt] = {}
        self.current: _Attempt | None = None
        self.frames = 0
        self.frames_uncertain = 0  # frames of a checked phase whose answer for the running action was uncertain
        self._reported = 0  # anomalies already in a FrameEvent
        self._reported_unverified = 0

    def window_for(self, action: str, phase: str | None) -> int:
        """Consecutive mismatching frames that make an anomaly in this action's phase."""
        return self.windows.get(action, {}).get(phase, self.window) if phase is not None else self.window

    def _check_predecessors(self, predecessors) -> dict[str, tuple[str, ...]]:
        if predecessors is None:
            return {a: ((self.actions[i - 1],) if i > 0 else ()) for i, a in enumerate(self.actions)}
        unknown = [x for k, v in predecessors.items() for x in (k, *v) if x not in self.index]
        if unknown:
            raise ValueError(f"predecessors: {unknown[0]!r} is not a task action (task: {list(self.actions)})")
        return {a: tuple(predecessors.get(a, ())) for a in self.actions}

    # -- skill status callbacks -----------------------------------------------------------------------
    def skill_started(self, action: str) -> int:
        """A skill of `action` starts (its `pre` phase, unless `phase_changed` says otherwise); returns its attempt id."""
        action = self._check_action(action)
        if self.current is not None:
            self.skill_finished()
        att = self.new_attempt(action, repeat=action in self.effect_failed)
        att.phase = "pre"
        self.current = att
        return att.id

    def phase_changed(self, phase: str) -> Anomaly | None:
        """The running skill entered `phase`; returns the short-phase anomaly of the phase that ended, if any."""
        phase = check_phase(phase)
        if self.current is None:
            raise ValueError(f"phase_changed({phase!r}): no skill is running (call skill_started(action) first)")
        ended = self._end_phase(self.current)
        self.current.phase = phase
        return ended

    def skill_finished(self, success: bool | None = None) -> Anomaly | None:
        """The running skill ended. `success` is the robot's own verdict; None takes the monitor's: the effect
        holds unless its check failed (a skill that never reached `post` is neither done nor failed)."""
        att = self.current
        if att is None:
            return None
        ended = self._end_phase(att)
        self.current = None
        failed = "post" in att.anomaly_phases
        ok = (att.phase == "post" and not failed and "pre" not in att.anomaly_phases) if success is None else success
        if ok:
            self.done.add(att.action)
            self.effect_failed.discard(att.action)
            self.blocked.clear()  # progress: halted actions may be feasible again
        elif failed or (success is False and att.phase == "post"):
            self.effect_failed.add(att.action)
        return ended

    # -- frames ---------------------------------------------------------------------------------------
    def answer(self, row) -> int:
        """One action's answer from its (3,) probabilities: the class index, or UNCERTAIN_CLASS."""
        return answer(row, self.min_confidence)

    def infer(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, A, 3) probabilities of the task actions for frames (any size; see the module docstring)."""
        if self._predict is None:
            raise ValueError("this LiveMonitor has no model: pass probabilities to observe(), or a Predictor")
        frames = [check_frame(im) for im in images]
        out = np.asarray(self._predict(frames, list(self.actions)), dtype=np.float32)
        return out.reshape(len(frames), len(self.actions), len(CONDITION_CLASSES))

    def step(self, image, action: str | None = None, phase: str | None = None, frame: int | None = None) -> FrameEvent:
        """Run the model on one frame and judge it. `action`/`phase` say what the robot is doing; left out,
        the state from the skill callbacks holds (give both, or neither, per call)."""
        t0 = time.perf_counter()
        probs = self.infer([image])[0]
        return self.observe(probs, action, phase, frame, latency_ms=(time.perf_counter() - t0) * 1e3)

    def observe(
        self,
        probs,
        action: str | None = None,
        phase: str | None = None,
        frame: int | None = None,
        *,
        phase_length: int | None = None,
        latency_ms: float | None = None,
    ) -> FrameEvent:
        """Judge one frame's (A, 3) probabilities (in task action order). `phase_length`, when the phase's
        length is known (a recording), shortens the window for a phase shorter than it, as evaluation does."""
        probs = self._check_probs(probs)
        if action is not None or phase is not None:
            self._follow(action, phase)
        frame = self.frames if frame is None else int(frame)
        self.frames = max(self.frames, frame + 1)
        self._set_latest(probs)
        att, mismatches = self.current, 0
        if att is not None and att.phase is not None:
            mismatches = self._judge_frame(att, att.phase, probs, frame, phase_length)
        # also what the callbacks raised since the last frame (a phase that ended short), so a loop that
        # reads only the events sees every anomaly once
        event = self._event(frame, att, probs, tuple(self.anomalies[self._reported :]), mismatches, latency_ms)
        self._reported = len(self.anomalies)
        self._reported_unverified = len(self.unverified)
        if self.on_event is not None:
            self.on_event(event)
        return event

    def feasible(self) -> tuple[str, ...]:
        """Actions that could run next, by priority: not done, not blocked, not running, precondition predicted."""
        running = self.current.action if self.current is not None else None
        return tuple(
            a
            for a in self.actions
            if a not in self.done and a not in self.blocked and a != running and self.latest.get(a) == PRECONDITION
        )

    # -- the rule, per attempt (the sim monitor calls these with its own attempts) ---------------------
    def new_attempt(self, action: str, repeat: bool = False, attempt: int | None = None) -> _Attempt:
        att_id = len(self.attempts) if attempt is None else int(attempt)
        att = _Attempt(att_id, action, bool(repeat))
        self.attempts[att_id] = att
        return att

    def judge(self, attempt: int, phase: str, predicted: int, p_mismatch: float, frame: int) -> bool:
        """Feed one frame of `attempt` to its filter (`predicted`: a class or UNCERTAIN_CLASS, which the filter
        never sees); True when the rule fires on this frame (first time in this phase)."""
        att = self.attempts[attempt]
        att.phase = phase
        return self._update(att, phase, predicted, p_mismatch, frame, None) is not None

    def streak(self, attempt: int, phase: str) -> int:
        """The open mismatch streak of `attempt` in `phase` (0 in another phase, or before its first frame)."""
        filt = self.attempts[attempt].filter if attempt in self.attempts else None
        return filt.count if (filt is not None and filt.phase == phase) else 0

    def judged(self, attempt: int, phase: str) -> int:
        """Confident frames of `attempt` judged in `phase` so far (uncertain ones are not judged)."""
        att = self.attempts.get(attempt)
        return 0 if att is None else att.judged.get(phase, 0)

    def matched(self, attempt: int, phase: str) -> int:
        """Confident frames of `attempt` in `phase` that showed what the phase expects."""
        att = self.attempts.get(attempt)
        return 0 if att is None else att.matched.get(phase, 0)

    def uncertain(self, attempt: int, phase: str) -> int:
        """Frames of `attempt` in `phase` whose answer was uncertain."""
        att = self.attempts.get(attempt)
        return 0 if att is None else att.uncertain.get(phase, 0)

    def expectation(self, attempt: int, phase: str | None) -> str | None:
        att = self.attempts.get(attempt)
        return expectation(phase, att.repeat if att is not None else False)

    # -- internals ------------------------------------------------------------------------------------
    def _check_action(self, action: str) -> str:
        name = " ".join(str(action).split())
        if name not in self.index:
            raise ValueError(f"action: {action!r} is not a task action; use one of {list(self.actions)}")
        return name

    def _check_probs(self, probs) -> np.ndarray:
        arr = np.asarray(probs, dtype=np.float32)
        want = (len(self.actions), len(CONDITION_CLASSES))
        if arr.shape != want:
            raise ValueError(f"probs: expected shape {want} (task actions x {CONDITION_CLASSES}), got {arr.shape}")
        return arr

    def _follow(self, action: str | None, phase: str | None) -> None:
        """Move the skill state to (action, phase): a new attempt when the action changes or its phases restart."""
        if action is None or phase is None:
            raise ValueError("give both action and phase for a frame of a running skill (or neither: callbacks' state)")
        action, phase = self._check_action(action), check_phase(phase)
        cur = self.current
        restart = cur is not None and cur.phase is not None and PHASES.index(phase) < PHASES.index(cur.phase)
        if cur is None or cur.action != action or restart:
            self.skill_started(action)
        if self.current.phase != phase:
            self.phase_changed(phase)

    def _set_latest(self, probs: np.ndarray) -> None:
        self.latest_probs = probs
        self.latest = {a: self.answer(probs[i]) for i, a in enumerate(self.actions)}

    def _judge_frame(self, att: _Attempt, phase: str, probs: np.ndarray, frame: int, phase_length: int | None) -> int:
        row = probs[self.index[att.action]]
        if phase_length is not None:
            att.lengths[phase] = int(phase_length)
        pred = self.latest[att.action]
        self._update(att, phase, pred, _p_mismatch(row, phase, att.repeat), frame, phase_length)
        return self.streak(att.id, phase)

    def _update(self, att: _Attempt, phase, pred: int, p_mismatch: float, frame: int, phase_length) -> Anomaly | None:
        if pred == UNCERTAIN_CLASS and expected_class(phase) is not None:
            # unobserved for the rule: the streak neither grows nor breaks, nothing is judged
            att.uncertain[phase] = att.uncertain.get(phase, 0) + 1
            att.last_frame = frame
            self.frames_uncertain += 1
            return None
        filt = att.filter
        if filt is None:
            filt = att.filter = ConsecutiveMismatchFilter(self.window, repeat=att.repeat)
        filt.window = self.window_for(att.action, phase)
        before = filt.triggered and filt.phase == phase
        if filt.phase != phase:
            att.streak_probs = []
        fired = filt.update(phase, pred, phase_length)
        if expected_class(phase) is None:
            return None
        att.judged[phase] = att.judged.get(phase, 0) + 1
        if filt.count == 0:  # a confident frame that does not mismatch shows what the phase expects
            att.matched[phase] = att.matched.get(phase, 0) + 1
        att.last_frame = frame
        att.streak_probs = att.streak_probs + [p_mismatch] if filt.count else []
        if not fired or before:
            return None
        short = phase_length is not None and filt.count < filt.window
        return self._raise(att, phase, frame, "short-phase" if short else "consecutive", filt.count)

    def _end_phase(self, att: _Attempt) -> Anomaly | None:
        """The dataset rule for a phase shorter than the window: anomalous iff every one of its frames is a
        confident mismatch. Its length is the one given with its frames (a recording; the streak rule then
        already applied it, frame by frame), else the frames the model answered in it, uncertain ones included.
        A phase that ends without an anomaly and without a confident match is recorded as unverified."""
        phase, filt = att.phase, att.filter
        if phase is None or expected_class(phase) is None or phase in att.anomaly_phases:
            return None
        seen = att.judged.get(phase, 0) + att.uncertain.get(phase, 0)
        if seen == 0:
            return None
        length = att.lengths.get(phase, seen)
        window = self.window_for(att.action, phase)
        streak = filt.count if (filt is not None and filt.phase == phase) else 0
        if length < window and streak >= length:
            return self._raise(att, phase, att.last_frame, "short-phase", streak)
        if att.matched.get(phase, 0) == 0:
            self.unverified.append(
                Unverified(att.action, phase, att.id, att.last_frame, seen, att.uncertain.get(phase, 0))
            )
        return None

    def _raise(self, att: _Attempt, phase: str, frame: int, rule: str, streak: int) -> Anomaly:
        att.anomaly_phases.add(phase)
        redo: tuple[str, ...] = ()
        if phase == "pre":
            self.blocked.add(att.action)
            redo = tuple(
                p
                for p in self.predecessors.get(att.action, ())
                if p in self.done and self.latest.get(p) == PRECONDITION
            )
            self.done.difference_update(redo)
        confidence = float(np.mean(att.streak_probs)) if att.streak_probs else 0.0
        anomaly = Anomaly(
            att.action, phase, ANOMALY_KINDS[phase], frame, att.id, rule, streak, round(confidence, 4), redo
        )
        self.anomalies.append(anomaly)
        return anomaly

    def _event(self, frame: int, att, probs: np.ndarray, anomalies, mismatches: int, latency_ms) -> FrameEvent:
        phase = att.phase if att is not None else None
        return FrameEvent(
            frame=frame,
            action=att.action if att is not None else None,
            phase=phase,
            attempt=att.id if att is not None else None,
            probs={a: tuple(round(float(p), 4) for p in probs[i]) for i, a in enumerate(self.actions)},
            predicted={a: answer_name(c) for a, c in self.latest.items()},
            expected=expectation(phase, att.repeat) if att is not None else None,
            mismatches=mismatches,
            anomalies=anomalies,
            feasible=self.feasible(),
            latency_ms=None if latency_ms is None else round(float(latency_ms), 3),
            unverified=tuple(self.unverified[self._reported_unverified :]),
        )


def check_min_confidence(value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"min_confidence: expected a probability in [0, 1] (0: never uncertain), got {value}")
    return value


def answer(row, min_confidence: float = DEFAULT_MIN_CONFIDENCE) -> int:
    """The class index of the most probable class of a (3,) probability row, or UNCERTAIN_CLASS when its
    probability is below `min_confidence`."""
    row = np.asarray(row, dtype=np.float32)
    best = int(np.argmax(row))
    return best if float(row[best]) >= min_confidence else UNCERTAIN_CLASS


def answer_name(code: int) -> str:
    """`precondition`, `effect`, `unsatisfied` or `uncertain`."""
    return UNCERTAIN if code == UNCERTAIN_CLASS else CONDITION_CLASSES[code]


def check_phase(phase: str) -> str:
    if phase not in PHASES:
        raise ValueError(f"phase: {phase!r} is not a skill phase; use one of {', '.join(PHASES)}")
    return phase


def _p_mismatch(row: np.ndarray, phase: str | None, repeat: bool) -> float:
    """The probability that a frame mismatches what `phase` expects (the retry rule: that it shows the effect)."""
    expected = expected_class(phase)
    if expected is None:
        return 0.0
    if repeat and phase == "pre":
        return float(row[EFFECT])
    return float(1.0 - row[expected])


def mismatch_probability(row, phase: str | None, repeat: bool = False) -> float:
    """Public form of the confidence measure: P(the frame does not show what `phase` expects)."""
    return _p_mismatch(np.asarray(row, dtype=np.float32), phase, repeat)


__all__ = [
    "ANOMALY_KINDS",
    "DEFAULT_MIN_CONFIDENCE",
    "PHASES",
    "UNCERTAIN",
    "UNCERTAIN_CLASS",
    "Anomaly",
    "FrameEvent",
    "LiveMonitor",
    "Unverified",
    "answer",
    "answer_name",
    "check_frame",
    "check_phase",
    "check_min_confidence",
    "mismatch_probability",
]
