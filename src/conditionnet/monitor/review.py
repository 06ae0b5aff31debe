"""Review recorded episodes: replay them frame by frame through `LiveMonitor` with the dataset's segments.

For each episode the model runs once per frame that some segment checks (its `pre` and `post` frames; `core`
is not checked) for all task actions, in batches; then every segment is replayed in order as one skill
attempt (pre, core, post) through the live monitor's rule with the phase lengths the dataset gives, so a
segment's verdict is the one the robot's monitor would have reached, and (with `min_confidence` 0, where no
frame is uncertain) the one `conditionnet evaluate` scores: `precondition violated` (the rule fired in `pre`), `effect failed` (in `post`) or `nominal`. The
retry rule applies as on the robot: after a failed effect, the next segment of the same action counts its
`pre` frames as mismatching only when they show the effect. `windows` (calibrated alarms, action -> phase ->
window) replace the uniform `window` where they name the action and phase.

A frame whose answer for the segment's action is `uncertain` (its top class below `min_confidence`) is
neither a match nor a mismatch (`conditionnet.monitor.live`); a segment without an alarm where a checked
phase had no confident frame showing what it expects gets the verdict `uncertain`, not `nominal`, and is left
out of the verdict agreement (counted beside it).

With labels, each verdict is compared with the segment's own (`precondition_met` false: precondition
violated; `success` false: effect failed) and the agreement is scored with the evaluation's metrics, which
the caller passes in (`score`; this layer does not import `conditionnet.evaluation`).

`write_review` writes review.json, review.md (the flagged segments sorted by confidence first, for curating
a dataset) and one timeline PNG per episode (timelines/<episode>.png, the monitor's figure). `review_dataset(...,
rerun=FILE.rrd)` also writes a rerun recording per episode (`monitor/recording.py`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from conditionnet.datasets.format import CONDITION_CLASSES, PHASES
from conditionnet.fileio import write_text_atomic

from .live import DEFAULT_MIN_CONFIDENCE, UNCERTAIN, UNCERTAIN_CLASS, LiveMonitor

NOMINAL, PRE_VIOLATED, EFFECT_FAILED = "nominal", "precondition violated", "effect failed"
VERDICTS = (NOMINAL, PRE_VIOLATED, EFFECT_FAILED)  # what a label can say
ALARMS = (PRE_VIOLATED, EFFECT_FAILED)
ANOMALY_CLASSES = ("normal", "anomalous")  # the evaluation's names for the binary verdict
Score = Callable[[Sequence[int], Sequence[int], Sequence[str]], dict]


@dataclass
class SegmentReview:
    episode: str
    index: int
    action: str
    pre: tuple[int, int]
    core: tuple[int, int]
    post: tuple[int, int]
    verdict: str
    alarm_frame: int | None = None  # the frame on which the rule fired
    alarm_rule: str | None = None
    confidence: float | None = None  # mean P(not what the phase expects) over the firing streak
    label: str | None = None  # the verdict the dataset's labels give (None: not used)
    agrees: bool | None = None  # None: no labels, or an uncertain verdict
    predicted: dict[int, int] = field(default_factory=dict, repr=False)  # frame -> confident class of this action
    uncertain: list[int] = field(default_factory=list, repr=False)  # checked frames whose answer was uncertain
    unverified: tuple[str, ...] = ()  # checked phases no confident frame confirmed, without an alarm

    def row(self) -> dict:
        out = asdict(self)
        out.pop("predicted")
        out["uncertain"] = len(self.uncertain)
        out["unverified"] = list(self.unverified)
        return out


@dataclass
class EpisodeReview:
    episode: str
    num_frames: int
    segments: list[SegmentReview]
    timeline: str | None = None
    recording: str | None = None  # the episode's rerun recording (.rrd), when one was written


@dataclass
class Review:
    dataset: str
    run: str
    camera: str
    window: int
    actions: tuple[str, ...]
    labels: bool
    episodes: list[EpisodeReview]
    agreement: dict | None = None
    windows: dict[str, dict[str, int]] | None = None  # calibrated alarms: action -> phase -> window
    alarm: str | None = None  # where `windows` came from (None: `window` everywhere)
    min_confidence: float = DEFAULT_MIN_CONFIDENCE

    @property
    def segments(self) -> list[SegmentReview]:
        return [s for e in self.episodes for s in e.segments]

    def flagged(self) -> list[SegmentReview]:
        """Segments with an alarm, most confident first."""
        return sorted((s for s in self.segments if s.verdict in ALARMS), key=lambda s: -(s.confidence or 0.0))

    def uncertain(self) -> list[SegmentReview]:
        """Segments without an alarm that the model could not confirm (verdict `uncertain`)."""
        return [s for s in self.segments if s.verdict == UNCERTAIN]


def label_verdict(segment) -> str:
    if not segment.precondition_met:
        return PRE_VIOLATED
    return NOMINAL if segment.success else EFFECT_FAILED


def task_actions(ds, episodes: Sequence[str]) -> tuple[str, ...]:
    """Every action the episodes' segments name, in order of first appearance (the monitor's priority)."""
    return tuple(dict.fromkeys(seg.action for e in episodes for seg in ds.meta(e).segments))


def checked_frames(segments) -> list[int]:
    """Frames some segment judges (its pre and post frames), sorted."""
    return sorted({f for s in segments for name in ("pre", "post") for f in range(*getattr(s, name))})


def infer_episode(live: LiveMonitor, frames: Iterator[np.ndarray], wanted: Sequence[int], batch: int = 16, bar=None):
    """frame -> (A, 3) probabilities for the `wanted` frames of a frame stream, run in batches of one size."""
    want, out, pending = set(wanted), {}, []

    def flush():
        if pending:
            probs = live.infer([im for _, im in pending])
            out.update({f: p for (f, _), p in zip(pending, probs)})
            if bar is not None:
                bar.update(len(pending))
            pending.clear()

    for index, image in enumerate(frames):
        if index in want:
            if pending and pending[0][1].shape != image.shape:
                flush()
            pending.append((index, image))
            if len(pending) >= batch:
                flush()
        if index >= max(want, default=-1):
            break
    flush()
    return out


def replay_segment(live: LiveMonitor, episode: str, index: int, seg, probs: dict, labels: bool) -> SegmentReview:
    """One segment as one skill attempt: its pre, core and post frames through the live rule."""
    attempt = live.skill_started(seg.action)
    first, predicted, uncertain = None, {}, []
    for phase in PHASES:
        start, end = getattr(seg, phase)
        if end <= start:
            continue
        first = first or live.phase_changed(phase)
        for f in range(start, end):
            if phase == "core" or f not in probs:  # core is not checked; a frame past the video end is unseen
                continue
            ev = live.observe(probs[f], frame=f, phase_length=end - start)
            code = live.latest[seg.action]
            if code == UNCERTAIN_CLASS:
                uncertain.append(f)
            else:
                predicted[f] = code
            # an event also carries what the previous segment's end raised: keep this attempt's own
            first = first or next((a for a in ev.anomalies if a.attempt == attempt), None)
    ended = live.skill_finished()
    first = first or ended
    unverified = tuple(u.phase for u in live.unverified if u.attempt == attempt)
    review = SegmentReview(
        episode, index, seg.action, seg.pre, seg.core, seg.post, NOMINAL, predicted=predicted, uncertain=uncertain
    )
    if first is not None:
        review.verdict, review.alarm_frame = first.kind, first.frame
        review.alarm_rule, review.confidence = first.rule, first.confidence
    elif unverified:
        review.verdict, review.unverified = UNCERTAIN, unverified
    if labels:
        review.label = label_verdict(seg)
        review.agrees = None if review.verdict == UNCERTAIN else review.label == review.verdict
    return review


def review_episode(live: LiveMonitor, ds, episode: str, camera: str, labels: bool, batch: int, bar=None):
    meta = ds.meta(episode)
    probs = infer_episode(live, ds.iter_frames(episode, camera), checked_frames(meta.segments), batch, bar)
    segments = [replay_segment(live, episode, i, seg, probs, labels) for i, seg in enumerate(meta.segments)]
    return EpisodeReview(episode, meta.num_frames, segments)


def review_dataset(
    ds,
    model,
    episodes: Sequence[str] | None = None,
    *,
    camera: str | None = None,
    window: int = 8,
    windows: Mapping[str, Mapping[str, int]] | None = None,
    alarm: str | None = None,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    labels: bool = True,
    batch: int = 16,
    run_name: str = "",
    progress: bool = True,
    rerun: str | os.PathLike | None = None,
) -> Review:
    """Replay `episodes` (default all) of a `conditionnet.datasets.Dataset` through a LiveMonitor on `model`.

    `windows`: calibrated alarms (action -> phase -> window, `conditionnet calibrate`), `alarm` says where they
    came from; `min_confidence`: below it an answer is uncertain (0: never).
    `rerun`: write each episode's replay as a rerun recording: to that file for one episode, else to
    <stem>-<episode>.rrd beside it (`recording.recording_path`; needs rerun-sdk)."""
    episodes = list(ds.episode_ids if episodes is None else episodes)
    camera = camera or ds.info.cameras[0]
    if camera not in ds.info.cameras:
        raise ValueError(f"camera: {camera!r} is not a camera of {ds.root}; use one of {', '.join(ds.info.cameras)}")
    actions = task_actions(ds, episodes)
    if not actions:
        raise ValueError(f"{ds.root}: the episodes have no action segments to review")
    from tqdm import tqdm

    total = sum(len(checked_frames(ds.meta(e).segments)) for e in episodes)
    out = []
    with tqdm(total=total, desc="review", unit="frame", disable=not progress) as bar:
        for e in episodes:
            events: list = []  # the replay's FrameEvents, kept only for a recording
            live = LiveMonitor(
                actions,
                model,
                window=window,
                windows=windows,
                min_confidence=min_confidence,
                on_event=events.append if rerun is not None else None,
            )
            out.append(review_episode(live, ds, e, camera, labels, batch, bar))  # one robot run per episode
            if rerun is not None:
                from .recording import recording_path, write_review_recording

                path = recording_path(rerun, e if len(episodes) > 1 else None)
                frames = ds.iter_frames(e, camera)  # every frame, also those no segment checks
                write_review_recording(path, actions, out[-1], events, frames, fps=ds.meta(e).fps)
                out[-1].recording = str(path)
    calibrated = None if windows is None else {a: dict(w) for a, w in windows.items()}
    return Review(str(ds.root), run_name, camera, window, actions, labels, out, None, calibrated, alarm, min_confidence)


def score_review(review: Review, score: Score) -> dict:
    """The evaluation's metrics over the labelled segments: anomaly (binary), verdict (3 classes), condition (frames).

    Segments with the verdict `uncertain` and frames whose answer was uncertain are left out of the scores (they
    claim no verdict or class to compare) and counted beside them."""
    segs = [s for s in review.segments if s.verdict != UNCERTAIN]
    frames = [(lab, s.predicted[f]) for s in review.segments for f, lab in _frame_labels(s).items() if f in s.predicted]
    return {
        "anomaly": score(
            [int(s.label != NOMINAL) for s in segs], [int(s.verdict != NOMINAL) for s in segs], ANOMALY_CLASSES
        ),
        "verdict": score([VERDICTS.index(s.label) for s in segs], [VERDICTS.index(s.verdict) for s in segs], VERDICTS),
        "condition": score([t for t, _ in frames], [p for _, p in frames], CONDITION_CLASSES),
        "segments": len(segs),
        "agreeing": sum(bool(s.agrees) for s in segs),
        "uncertain_segments": len(review.segments) - len(segs),
        "uncertain_frames": sum(len(s.uncertain) for s in review.segments),
    }


def _frame_labels(s: SegmentReview) -> dict[int, int]:
    from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED

    pre = PRECONDITION if s.label != PRE_VIOLATED else UNSATISFIED
    post = EFFECT if s.label == NOMINAL else UNSATISFIED
    return {**{f: pre for f in range(*s.pre)}, **{f: post for f in range(*s.post)}}


# -- writing -----------------------------------------------------------------------------------------------


def write_review(review: Review, out_dir, score: Score | None = None, timelines: bool = True) -> dict[str, str]:
    """review.json, review.md and timelines/<episode>.png in `out_dir`; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if review.labels and score is not None:
        review.agreement = score_review(review, score)
    files = {}
    if timelines:
        for ep in review.episodes:
            ep.timeline = str(plot_episode(review, ep, out / "timelines" / f"{ep.episode}.png"))
    write_text_atomic(out / "review.json", json.dumps(review_json(review), indent=2) + "\n")
    write_text_atomic(out / "review.md", review_markdown(review))
    files.update({"json": str(out / "review.json"), "markdown": str(out / "review.md")})
    return files


def review_json(review: Review) -> dict:
    return {
        "dataset": review.dataset,
        "run": review.run,
        "camera": review.camera,
        "window": review.window,
        "alarm": review.alarm or "window",
        "windows": review.windows,
        "min_confidence": review.min_confidence,
        "actions": list(review.actions),
        "labels": review.labels,
        "counts": _counts(review),
        "agreement": review.agreement,
        "flagged": [s.row() for s in review.flagged()],
        "uncertain": [s.row() for s in review.uncertain()],
        "episodes": [
            {
                "episode": e.episode,
                "num_frames": e.num_frames,
                "timeline": e.timeline,
                "recording": e.recording,
                "segments": [s.row() for s in e.segments],
            }
            for e in review.episodes
        ],
    }


def _counts(review: Review) -> dict:
    segs = review.segments
    counts = {v: sum(s.verdict == v for s in segs) for v in (*VERDICTS, UNCERTAIN)}
    checked = sum(len(s.predicted) + len(s.uncertain) for s in segs)
    uncertain = sum(len(s.uncertain) for s in segs)
    frames = {
        "frames_checked": checked,
        "frames_uncertain": uncertain,
        "uncertain_share": round(uncertain / checked, 4) if checked else None,
    }
    return {"episodes": len(review.episodes), "segments": len(segs), **counts, **frames}


def _fmt(x) -> str:
    if x is None:
        return "-"
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def review_markdown(review: Review) -> str:
    c = _counts(review)
    rule = f"window {review.window}" if review.windows is None else f"calibrated windows ({review.alarm})"
    share = "" if c["uncertain_share"] is None else f" ({100 * c['uncertain_share']:.1f} %)"
    lines = [
        "# Review",
        "",
        f"Run `{review.run}` on `{review.dataset}`, camera `{review.camera}`, {rule}: "
        f"{c['episodes']} episode(s), {c['segments']} segment(s); {c[PRE_VIOLATED]} precondition violated, "
        f"{c[EFFECT_FAILED]} effect failed, {c[NOMINAL]} nominal, {c[UNCERTAIN]} uncertain.",
        "",
        f"Uncertain answers (top class below {review.min_confidence:g}): {c['frames_uncertain']} of "
        f"{c['frames_checked']} checked frames{share}; they are neither matches nor mismatches. A segment is "
        "`uncertain` when no alarm fired and a checked phase had no confident frame showing what it expects.",
        "",
    ]
    if review.windows is not None:
        lines += ["| action | pre window | post window |", "|---|---:|---:|"]
        lines += [f"| {a} | {w.get('pre', '-')} | {w.get('post', '-')} |" for a, w in review.windows.items()]
        lines.append("")
    lines += _agreement_md(review.agreement) + _flagged_md(review) + _uncertain_md(review) + _episodes_md(review)
    return "\n".join(lines) + "\n"


def _agreement_md(agreement: dict | None) -> list[str]:
    if not agreement:
        return ["Labels not used: no agreement scored.", ""]
    unscored = agreement.get("uncertain_segments", 0)
    lines = [
        f"## Agreement with the labels ({agreement['agreeing']} of {agreement['segments']} segment verdicts agree"
        + (f"; {unscored} uncertain segment(s) not scored" if unscored else "")
        + ")",
        "",
        "| level | accuracy | precision | recall | F1 | support |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in ("anomaly", "verdict", "condition"):
        m = agreement[name]
        row = " | ".join(_fmt(m[k]) for k in ("accuracy", "precision", "recall", "f1", "support"))
        lines.append(f"| {name} | {row} |")
    return lines + [
        "",
        "anomaly: normal / anomalous per segment; verdict: the 3 verdicts; condition: pre/post frames "
        "(uncertain answers are not scored).",
        "",
    ]


def _uncertain_md(review: Review) -> list[str]:
    segs = review.uncertain()
    if not segs:
        return []
    lines = [f"## Uncertain segments ({len(segs)})", ""]
    lines += [
        "| episode | segment | action | unconfirmed phases | uncertain frames | label |",
        "|---|---:|---|---|---:|---|",
    ]
    for s in segs:
        lines.append(
            f"| {s.episode} | {s.index} | {s.action} | {', '.join(s.unverified)} | {len(s.uncertain)} | {s.label or '-'} |"
        )
    return lines + [""]


def _flagged_md(review: Review) -> list[str]:
    flagged = review.flagged()
    lines = [f"## Flagged segments, most confident first ({len(flagged)})", ""]
    if not flagged:
        return lines + ["None.", ""]
    lines += [
        "| episode | segment | action | verdict | alarm frame | confidence | label |",
        "|---|---:|---|---|---:|---:|---|",
    ]
    for s in flagged:
        lines.append(
            f"| {s.episode} | {s.index} | {s.action} | {s.verdict} | {s.alarm_frame} | {_fmt(s.confidence)} | {s.label or '-'} |"
        )
    return lines + [""]


def _episodes_md(review: Review) -> list[str]:
    lines = ["## Episodes", ""]
    for e in review.episodes:
        lines += [f"### {e.episode} ({e.num_frames} frames)", ""]
        if e.timeline:
            lines += [f"![timeline](timelines/{Path(e.timeline).name})", ""]
        lines += [
            "| segment | action | pre | core | post | verdict | alarm frame | label | agrees |",
            "|---:|---|---|---|---|---|---:|---|---|",
        ]
        for s in e.segments:
            rng = [f"{a}-{b - 1}" if b > a else "-" for a, b in (s.pre, s.core, s.post)]
            lines.append(
                f"| {s.index} | {s.action} | {' | '.join(rng)} | {s.verdict} | {_fmt(s.alarm_frame)} | {s.label or '-'} | {_fmt(s.agrees)} |"
            )
        lines.append("")
    return lines


@dataclass(frozen=True)
class _Alarm:
    frame: int
    decision: str


@dataclass
class _Timeline:
    """What `timeline.plot_timeline` reads from a MonitorRun, built from an episode's review."""

    actions: tuple[str, ...]
    frame_labels: list[dict]
    results: list[dict]
    anomalies: list[_Alarm]


def plot_episode(review: Review, ep: EpisodeReview, path: Path) -> Path:
    from .timeline import plot_timeline

    claimed: dict[int, dict] = {}
    for s in ep.segments:  # a frame shared by two segments (post of one, pre of the next) shows the first
        for phase in PHASES:
            for f in range(*getattr(s, phase)):
                claimed.setdefault(f, {"frame": f, "action": s.action, "phase": phase})
    labels = [claimed.get(f, {"frame": f, "action": None, "phase": None}) for f in range(ep.num_frames)]
    results = [{"frame": f, "predicted": CONDITION_CLASSES[c]} for s in ep.segments for f, c in s.predicted.items()]
    alarms = [_Alarm(s.alarm_frame, f"{s.verdict}: {s.action}") for s in ep.segments if s.alarm_frame is not None]
    data = _Timeline(review.actions, labels, results, alarms)
    return plot_timeline(data, path, title=f"{ep.episode} (review, {review.camera})")
