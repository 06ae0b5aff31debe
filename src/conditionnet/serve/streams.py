"""Open monitoring streams: one `LiveMonitor` each, bounded in number, judged frame by frame in order."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict

from conditionnet.monitor.live import DEFAULT_MIN_CONFIDENCE, LiveMonitor

from .errors import RequestError
from .limits import ServeLimits


def clean_actions(actions: Sequence[str], limits: ServeLimits, where: str = "actions") -> list[str]:
    """Action sentences single-spaced; empty, too long or too many is a RequestError naming the entry."""
    if not actions:
        raise RequestError(f"{where}: give at least one action sentence")
    if len(actions) > limits.max_actions:
        raise RequestError(f"{where}: {len(actions)} actions exceed the limit of {limits.max_actions}", 413)
    out = []
    for i, a in enumerate(actions):
        text = " ".join(a.split())
        if not text:
            raise RequestError(
                f"{where}[{i}]: empty action sentence; write the action sentence, e.g. 'open the drawer'"
            )
        if len(text) > limits.max_action_chars:
            raise RequestError(f"{where}[{i}]: {len(text)} characters exceed the limit of {limits.max_action_chars}")
        out.append(text)
    return out


class Stream:
    """One robot's (or camera's) monitor; `arrive` and the registry run on the event loop, `judge` on the worker."""

    def __init__(self, stream_id: str, monitor: LiveMonitor, clock: Callable[[], float]):
        self.id, self.monitor, self.clock = stream_id, monitor, clock
        self.newest = -1  # the highest frame index that arrived
        self.judged = -1  # the last frame index judged
        self.last_used = clock()
        self.dropped = 0
        self.lock = threading.Lock()

    def arrive(self, frame: int | None) -> int | None:
        """The frame's index (the next one when the client gives none), or None when it is older than one seen."""
        self.last_used = self.clock()
        index = self.newest + 1 if frame is None else int(frame)
        if index <= self.newest:
            self.dropped += 1
            return None
        self.newest = index
        return index

    def check_action(self, action: str | None, phase: str | None) -> str | None:
        if action is None:
            if phase is not None:
                raise RequestError(
                    f"phase: {phase!r} given without an action; name the running action, or send neither"
                )
            return None
        name = " ".join(action.split())
        if name not in self.monitor.index:
            raise RequestError(
                f"action: {action!r} is not an action of this stream; use one of {list(self.monitor.actions)}"
            )
        if phase is None:
            raise RequestError("phase: the running action's phase is missing; send pre, core or post")
        return name

    def judge(self, image, action: str | None, phase: str | None, frame: int) -> dict:
        """Run on the worker: the model on the frame, then the rule (a frame without an action ends the running skill)."""
        if frame <= self.judged:
            return {"status": "dropped", "frame": frame, "reason": f"late: frame {self.judged} was already judged"}
        self.judged = frame
        t0 = time.perf_counter()
        probs = self.monitor.infer([image])[0]
        ms = (time.perf_counter() - t0) * 1e3
        with self.lock:  # state() reads the monitor from the event loop's thread
            if action is None:
                self.monitor.skill_finished()
            event = self.monitor.observe(probs, action, phase, frame, latency_ms=ms)
        return {"status": "evaluated", "frame": frame, "event": event.to_dict()}

    def state(self) -> dict:
        with self.lock:
            return self._state()

    def _state(self) -> dict:
        m = self.monitor
        return {
            "stream": self.id,
            "actions": list(m.actions),
            "window": m.window,
            "min_confidence": m.min_confidence,
            "frames_judged": self.judged + 1 if self.judged >= 0 else 0,
            "frames_uncertain": m.frames_uncertain,
            "newest_frame": self.newest,
            "dropped": self.dropped,
            "running": None if m.current is None else {"action": m.current.action, "phase": m.current.phase},
            "done": [a for a in m.actions if a in m.done],
            "blocked": [a for a in m.actions if a in m.blocked],
            "anomalies": [asdict(a) for a in m.anomalies],
            "unverified": [asdict(u) for u in m.unverified],
            "feasible": list(m.feasible()),
        }


class StreamRegistry:
    def __init__(self, model, limits: ServeLimits, clock: Callable[[], float] = time.monotonic):
        self.model, self.limits, self.clock = model, limits, clock
        self.streams: dict[str, Stream] = {}

    def create(
        self,
        actions: Sequence[str],
        window: int | None,
        predecessors: Mapping[str, Sequence[str]] | None,
        min_confidence: float | None = None,
    ):
        actions = clean_actions(actions, self.limits)
        self._make_room()
        confidence = DEFAULT_MIN_CONFIDENCE if min_confidence is None else min_confidence
        try:
            monitor = LiveMonitor(
                actions,
                self.model,
                window=window or self.limits.window,
                predecessors=predecessors,
                min_confidence=confidence,
            )
        except ValueError as exc:
            raise RequestError(str(exc)) from None
        stream = Stream(secrets.token_hex(8), monitor, self.clock)
        self.streams[stream.id] = stream
        return stream

    def _make_room(self) -> None:
        if len(self.streams) < self.limits.max_streams:
            return
        now = self.clock()
        idle = [s for s in self.streams.values() if now - s.last_used >= self.limits.stream_idle_s]
        if not idle:
            raise RequestError(
                f"streams: {len(self.streams)} open, the limit is {self.limits.max_streams}; "
                "DELETE /v1/streams/{id} one you no longer use",
                429,
            )
        del self.streams[min(idle, key=lambda s: s.last_used).id]

    def get(self, stream_id: str) -> Stream:
        stream = self.streams.get(stream_id)
        if stream is None:
            raise RequestError(f"stream {stream_id!r} does not exist (closed, or never opened); POST /v1/streams", 404)
        return stream

    def delete(self, stream_id: str) -> None:
        self.get(stream_id)
        del self.streams[stream_id]
