"""Rerun recordings (.rrd) of monitored runs and reviewed episodes, written from the events they already produce.

    conditionnet monitor --oracle --scenario cup_missing --out out/monitor --rerun out/cup_missing.rrd
    conditionnet review --run RUN --data DATA --out out/review --rerun out/review.rrd
    rerun out/cup_missing.rrd            # on a machine with the viewer (pip install rerun-sdk)

A `RerunRecording` is fed by the monitor's events.jsonl rows (`monitor_event`) and camera frames (`image`,
from `Monitor`'s `on_frame`), or by `LiveMonitor` FrameEvents (`frame_event`) and a review's segments
(`review_episode`). Everything is logged on the `frame` timeline (the capture frame; the monitor's tick), and
on `time` (seconds, frame / fps) when the fps is known. Entity paths:

    camera                      the camera frame (JPEG-encoded)
    probs/<action>/<class>      P(precondition), P(effect), P(unsatisfied) of each task action, at the frame's capture
    mismatches                  the running action's open mismatch streak after each judged frame
    events/phase                text log: the running action and phase, whenever they change
    events/anomaly              text log (WARN): each alarm with its rule and, in the monitor, the tree's decision
    events/perturbation         text log (WARN, monitor): a scenario perturbation applied
    events/tree                 text log (monitor): the tree's commits, successes, recoveries and failures
    events/segment              text log (review): each segment's verdict and label, at its last frame
    events/uncertain            text log: a judged frame whose answer was uncertain; (WARN) a phase left unverified
    tree/node                   text document (monitor): the tree's running node, logged when it changes

The file is written through a file sink only (`RecordingStream.save`): no viewer is spawned and no port is
opened, so a recording can be made on a headless machine or in CI. rerun-sdk is imported when a recording is
opened, never with this module (the monitor's core stays importable without it).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conditionnet.datasets.format import CONDITION_CLASSES

from .live import UNCERTAIN

INSTALL_HINT = "pip install 'conditionnet[rerun]'"
APPLICATION_ID = "conditionnet"
# one colour per condition class in every probability plot: precondition blue, effect green, unsatisfied red
CLASS_COLOURS = {"precondition": (31, 119, 180), "effect": (44, 160, 44), "unsatisfied": (214, 39, 40)}
JPEG_QUALITY = 90  # a raw 224 px RGB frame is 150 kB; 3000 monitor ticks would make a 450 MB file


class RerunMissingError(ImportError):
    """rerun-sdk is not installed."""


def import_rerun():
    """The `rerun` module, or RerunMissingError saying how to install it."""
    try:
        import rerun
    except ImportError as exc:
        raise RerunMissingError(f"rerun recordings need rerun-sdk: {INSTALL_HINT} ({exc})") from exc
    return rerun


def recording_path(path: str | os.PathLike, part: str | None) -> Path:
    """`path` itself for one run; `<stem>-<part><suffix>` beside it when one option covers several runs."""
    p = Path(path)
    if part is None:
        return p
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in str(part))
    return p.with_name(f"{p.stem}-{safe}{p.suffix or '.rrd'}")


def entity(*parts: str) -> str:
    """An entity path from raw parts; action sentences contain spaces, which rerun needs escaped."""
    rr = import_rerun()
    return "/".join(rr.escape_entity_path_part(str(p)) for p in parts)


class RerunRecording:
    """One recording stream saved to `path`; see the module docstring for what goes where.

    `actions` are the task actions in priority order (one probability plot each), `name` the recording's
    name in the viewer, `fps` the camera rate for the `time` timeline (None: the `frame` timeline only).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        actions: Sequence[str],
        *,
        name: str | None = None,
        fps: float | None = None,
    ):
        rr = import_rerun()
        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.actions = tuple(actions)
        self.fps = float(fps) if fps else None
        self._probs = {a: [entity("probs", a, c) for c in CONDITION_CLASSES] for a in self.actions}
        self._node: str | None = None
        self._phase: tuple | None = None
        self._closed = False
        # a fresh recording id per file: the process-wide default id would merge two runs of one process
        import uuid

        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        self.rec.save(self.path, default_blueprint=self._blueprint())
        if name:
            self.rec.send_recording_name(name)
        for paths in self._probs.values():
            for cls, p in zip(CONDITION_CLASSES, paths):
                self.rec.log(p, rr.SeriesLines(colors=[CLASS_COLOURS[cls]], names=[cls], widths=[1.5]), static=True)
        self.rec.log("mismatches", rr.SeriesLines(colors=[(90, 90, 90)], names=["mismatch streak"]), static=True)

    def _blueprint(self):
        """Camera beside one probability plot per action, the event log under them, the running node."""
        rrb = self._rr.blueprint
        plots = [
            rrb.TimeSeriesView(
                origin=entity("probs", a), name=a, axis_y=rrb.archetypes.ScalarAxis(range=(0.0, 1.0), zoom_lock=True)
            )
            for a in self.actions
        ]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial2DView(origin="camera", name="camera"),
                    rrb.TextDocumentView(origin="tree", name="running node"),
                    rrb.TimeSeriesView(origin="mismatches", name="mismatch streak"),
                    row_shares=[4, 1, 2],
                ),
                rrb.Vertical(rrb.Grid(*plots), rrb.TextLogView(origin="events", name="events"), row_shares=[3, 2]),
                column_shares=[2, 3],
            ),
            collapse_panels=True,
        )

    # -- what one frame holds ------------------------------------------------------------------------
    def _at(self, frame: int) -> None:
        self.rec.set_time("frame", sequence=int(frame))
        if self.fps:
            self.rec.set_time("time", duration=int(frame) / self.fps)

    def image(self, frame: int, image: np.ndarray | None) -> None:
        """The camera frame captured at `frame` (None: nothing rendered, nothing logged)."""
        if image is None:
            return
        self._at(frame)
        self.rec.log("camera", self._rr.Image(np.ascontiguousarray(image)).compress(jpeg_quality=JPEG_QUALITY))

    def probabilities(self, frame: int, probs: Mapping[str, Sequence[float]]) -> None:
        """action -> (P(precondition), P(effect), P(unsatisfied)) of the frame captured at `frame`."""
        self._at(frame)
        for action, row in probs.items():
            for p, value in zip(self._probs[action], row):
                self.rec.log(p, self._rr.Scalars(float(value)))

    def uncertain(self, frame: int, action: str) -> None:
        """The running action's answer at `frame` was no class with enough probability: the rule skipped it."""
        self.text(frame, "events/uncertain", f"uncertain: {action} (neither a match nor a mismatch)")

    def mismatches(self, frame: int, streak: int) -> None:
        self._at(frame)
        self.rec.log("mismatches", self._rr.Scalars(float(streak)))

    def text(self, frame: int, path: str, text: str, level: str = "INFO") -> None:
        self._at(frame)
        self.rec.log(path, self._rr.TextLog(text, level=level))

    def phase(self, frame: int, action: str | None, phase: str | None, detail: str = "") -> None:
        """Log the running action and phase when they differ from the last ones logged."""
        key = (action, phase, detail)
        if key == self._phase:
            return
        self._phase = key
        what = f"{action}: {phase}" if action is not None else "idle (no action running)"
        self.text(frame, "events/phase", what + (f" ({detail})" if detail else ""))

    def node(self, frame: int, name: str | None) -> None:
        """The tree's running node, logged when it changes (the viewer shows the latest at any frame)."""
        if name == self._node:
            return
        self._node = name
        self._at(frame)
        self.rec.log("tree/node", self._rr.TextDocument(name or "(none)"))

    # -- the monitor: events.jsonl rows --------------------------------------------------------------
    def monitor_event(self, event: Mapping[str, Any]) -> None:
        """One row of the monitor's events.jsonl (`Monitor`'s `on_event`): the tick's state and the results
        that arrived during it (logged at their capture frames, which are earlier when inference is slow)."""
        frame = int(event["frame"])
        self.node(frame, event.get("node"))
        attempt = event.get("attempt")
        role = event.get("role")
        detail = (
            f"attempt {attempt}" + (f", {role}" if role and role != "nominal" else "") if attempt is not None else ""
        )
        self.phase(frame, event.get("action"), event.get("phase"), detail)
        for kind in event.get("perturbation") or ():
            self.text(frame, "events/perturbation", f"perturbation: {kind}", "WARN")
        for entry in event.get("tree") or ():
            extra = f" ({entry['recovery']})" if entry.get("recovery") else ""
            self.text(frame, "events/tree", f"{entry.get('event')}: {entry.get('action')}{extra}")
        for result in event.get("results") or ():
            if "probs" in result:
                self.probabilities(int(result["frame"]), result["probs"])
                if result.get("attempt") is not None and result.get("expected") is not None:
                    self.mismatches(int(result["frame"]), int(result.get("mismatches") or 0))
                    if result.get("predicted") == UNCERTAIN:
                        self.uncertain(int(result["frame"]), result["action"])
            anomaly = result.get("anomaly")
            if anomaly:
                self.text(int(anomaly["frame"]), "events/anomaly", monitor_anomaly_text(anomaly), "WARN")

    # -- LiveMonitor and the review -------------------------------------------------------------------
    def frame_event(self, event, anomalies: bool = True) -> None:
        """A `LiveMonitor` FrameEvent: its probabilities, the open streak and (with `anomalies`) its alarms."""
        self.probabilities(event.frame, event.probs)
        if event.action is not None and event.expected is not None:
            self.mismatches(event.frame, event.mismatches)
            if event.predicted.get(event.action) == UNCERTAIN:
                self.uncertain(event.frame, event.action)
        for u in event.unverified:
            self.text(
                u.frame,
                "events/uncertain",
                f"{u.phase} of {u.action} unverified: {u.uncertain} of {u.frames} frames uncertain",
                "WARN",
            )
        for a in event.anomalies if anomalies else ():
            self.text(a.frame, "events/anomaly", live_anomaly_text(a), "WARN")

    def review_episode(self, episode, frame_events: Iterable = (), frames: Iterable[np.ndarray] = ()) -> None:
        """A reviewed episode (`review.EpisodeReview`): the FrameEvents its replay produced, its camera
        frames, and per segment the phases the dataset gives, its alarm and its verdict.

        Alarms come from the segments, not the FrameEvents: a segment whose post phase ends shorter than the
        window fires when the next segment starts, so the episode's last one reaches no FrameEvent.
        """
        for ev in frame_events:
            self.frame_event(ev, anomalies=False)
        for index, image in enumerate(frames):
            self.image(index, image)
        for s in episode.segments:
            for ph in ("pre", "core", "post"):
                start, end = getattr(s, ph)
                if end > start:
                    self._phase = None  # consecutive segments of one action are separate attempts
                    self.phase(start, s.action, ph, f"segment {s.index}")
            if s.alarm_frame is not None:
                text = f"{s.verdict}: {s.action} (segment {s.index}, {s.alarm_rule}, confidence {s.confidence:.2f})"
                self.text(s.alarm_frame, "events/anomaly", text, "WARN")
            last = max(end for _, end in (s.pre, s.core, s.post)) - 1
            text = f"segment {s.index} {s.action}: {s.verdict}"
            if s.label is not None:
                text += (
                    f"; label {s.label}" + {True: "", False: " (disagrees)", None: " (not scored: uncertain)"}[s.agrees]
                )
            level = "INFO" if s.verdict == "nominal" and s.agrees is not False else "WARN"
            self.text(max(last, 0), "events/segment", text, level)

    def close(self) -> None:
        """Flush everything to the file and close it (the footer makes it a complete .rrd)."""
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> RerunRecording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def monitor_anomaly_text(anomaly: Mapping[str, Any]) -> str:
    """An `AnomalyEvent` (as a dict) for the event log: what fired, on which rule, and the tree's decision."""
    kind = "precondition violated" if anomaly.get("phase") == "pre" else "effect failed"
    return (
        f"{kind}: {anomaly.get('action')} (attempt {anomaly.get('attempt')}, {anomaly.get('rule')}, "
        f"decided at tick {anomaly.get('tick')}) -> {anomaly.get('decision')}"
    )


def live_anomaly_text(a) -> str:
    """A `live.Anomaly` for the event log."""
    text = f"{a.kind}: {a.action} (attempt {a.attempt}, {a.rule}, confidence {a.confidence:.2f})"
    return text + (f"; effect lost, redo {', '.join(a.redo)}" if a.redo else "")


def write_review_recording(
    path: str | os.PathLike,
    actions: Sequence[str],
    episode,
    frame_events: Iterable,
    frames: Iterable[np.ndarray],
    *,
    fps: float | None = None,
    name: str | None = None,
) -> Path:
    """One reviewed episode as a recording at `path`; returns the path."""
    with RerunRecording(path, actions, name=name or f"review {episode.episode}", fps=fps) as rec:
        rec.review_episode(episode, frame_events, frames)
    return rec.path
