"""The anomaly rule (paper: evaluation and execution monitoring), in one torch-free place shared by
evaluation, the baselines' scoring and the monitor.

An anomaly is a sustained disagreement between the state the behaviour tree expects and the state
the model predicts: the `pre` phase expects `precondition`, the `post` (effect) phase expects `effect`,
and the `core` phase is ambiguous (pouring, wiping), so checking is suspended there. A single
mismatching frame is not enough: the paper filters false positives by requiring 8 *consecutive*
mismatching frames. A phase shorter than the window cannot reach 8, so there every one of its frames
must mismatch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from conditionnet.datasets.format import CONDITION_CLASSES, EFFECT, PRECONDITION

DEFAULT_WINDOW = 8

#: Below this probability of its most probable class an answer is `uncertain` (the monitor, review and
#: calibration leave it out of the rule). The probabilities are a softmax over the 3 classes, so the top one
#: is at least 1/3; under 0.5 the model gives more weight to "not this class" than to the class it names.
#: 0 turns the rule off (every answer is a class).
DEFAULT_MIN_CONFIDENCE = 0.5

#: The state each phase expects; `core` (and anything else) expects nothing.
EXPECTED_BY_PHASE: dict[str, int] = {"pre": PRECONDITION, "post": EFFECT}


def expected_class(phase: str | None) -> int | None:
    """The class a matching frame of `phase` shows (None in `core` and where nothing is checked)."""
    return EXPECTED_BY_PHASE.get(phase) if phase is not None else None


def _effect_only(phase: str | None, repeat: bool) -> bool:
    """The retry rule: a repeat attempt's `pre` frames mismatch only when they show the effect."""
    return repeat and phase == "pre"


def expectation(phase: str | None, repeat: bool = False) -> str | None:
    """What a matching frame of `phase` shows, in words (None where nothing is checked); `repeat` as in
    `ConsecutiveMismatchFilter`."""
    expected = expected_class(phase)
    if expected is None:
        return None
    return "not effect" if _effect_only(phase, repeat) else CONDITION_CLASSES[expected]


def is_mismatch(phase: str | None, label: int, repeat: bool = False) -> bool:
    """Whether a frame of `phase` showing `label` disagrees with what the phase expects (never in `core`)."""
    expected = expected_class(phase)
    if expected is None:
        return False
    return int(label) == EFFECT if _effect_only(phase, repeat) else int(label) != expected


class ConsecutiveMismatchFilter:
    """Streaming filter: fires once `window` consecutive frames of one phase mismatch.

    Call `update(phase, predicted)` once per frame, in order. The counter
    - counts a frame whose prediction differs from the phase's expected state,
    - drops to zero on a matching frame (mismatches must be consecutive, so flicker never accumulates),
    - is suspended (neither counts nor fires) in `core` or any phase without an expectation,
    - restarts when the phase changes (a new phase is judged on its own frames).
    `phase_length`, when known, shortens the window for phases shorter than it.

    `repeat=True` is for another attempt of an action whose effect check failed (a re-grasp): its `pre`
    frames mismatch only when they show the `effect`. The label rules call the
    aftermath of a failed attempt `unsatisfied` for that action, though the world is back in its
    pre-state, so a trained model says `unsatisfied` there, which is no reason to stop the retry.
    """

    def __init__(self, window: int = DEFAULT_WINDOW, repeat: bool = False):
        if int(window) < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window = int(window)
        self.repeat = bool(repeat)
        self.reset()

    def reset(self) -> None:
        self.phase: str | None = None
        self.count = 0
        self.triggered = False
        self.trigger_phase: str | None = None

    def expected(self, phase: str | None) -> int | None:
        return expected_class(phase)

    def expectation(self, phase: str | None) -> str | None:
        return expectation(phase, self.repeat)

    def update(self, phase: str | None, predicted: int, phase_length: int | None = None) -> bool:
        """Feed one frame; returns True while the current phase is judged anomalous."""
        if phase != self.phase:
            self.phase = phase
            self.count = 0
            self.triggered = False
        if self.expected(phase) is None:
            return False
        if is_mismatch(phase, predicted, self.repeat):
            self.count += 1
        else:
            self.count = 0
        window = self.window if phase_length is None else max(1, min(self.window, int(phase_length)))
        if self.count >= window:
            if not self.triggered:
                self.trigger_phase = phase
            self.triggered = True
        return self.triggered


@dataclass(frozen=True)
class SegmentAnomaly:
    """The verdict for one segment: anomalous or not, and where the filter first fired."""

    anomalous: bool
    phase: str | None = None
    frame: int | None = None


def _getter(predictions: Mapping[int, int] | Sequence[int]):
    if isinstance(predictions, Mapping):
        return predictions.get
    return lambda f: predictions[f] if 0 <= f < len(predictions) else None


def segment_anomaly(
    predictions: Mapping[int, int] | Sequence[int],
    pre: tuple[int, int],
    post: tuple[int, int],
    core: tuple[int, int] | None = None,
    window: int | Mapping[str, int] = DEFAULT_WINDOW,
) -> SegmentAnomaly:
    """Apply the rule over a segment's frames in order (pre, then core, then post).

    `predictions` maps a frame index to the predicted class (a sequence is indexed by frame);
    frames missing from it are skipped (treated as unobserved, they neither count nor break a run).
    `window` is one streak length for both checked phases, or one per phase (`{"pre": k, "post": k}`, as
    calibrated alarms give; a phase missing from it uses the default 8).
    """
    get = _getter(predictions)
    per_phase = window if isinstance(window, Mapping) else {"pre": window, "post": window}
    phases = [("pre", pre)] + ([("core", core)] if core is not None else []) + [("post", post)]
    for name, (start, end) in phases:
        length = max(0, end - start)
        filt = ConsecutiveMismatchFilter(per_phase.get(name, DEFAULT_WINDOW))
        for frame in range(start, end):
            pred = get(frame)
            if pred is None:
                continue
            if filt.update(name, int(pred), phase_length=length):
                return SegmentAnomaly(True, name, frame)
    return SegmentAnomaly(False)


def longest_mismatch_run(
    predictions: Mapping[int, int] | Sequence[int], phase: str, frames: tuple[int, int]
) -> tuple[int, int]:
    """(longest run of consecutive mismatching frames in the phase, the phase's length in frames).

    The quantity the rule thresholds: a window of k fires on this phase iff the run reaches min(k, length).
    Unobserved frames neither count nor break a run, as in `segment_anomaly`.
    """
    get = _getter(predictions)
    run = best = 0
    for frame in range(*frames):
        pred = get(frame)
        if pred is None:
            continue
        run = run + 1 if is_mismatch(phase, int(pred)) else 0
        best = max(best, run)
    return best, max(0, frames[1] - frames[0])


def segment_anomalous(
    predictions: Mapping[int, int] | Sequence[int],
    segment=None,
    *,
    pre: tuple[int, int] | None = None,
    post: tuple[int, int] | None = None,
    core: tuple[int, int] | None = None,
    window: int = DEFAULT_WINDOW,
) -> bool:
    """True if the rule flags the segment; pass a `Segment` (anything with .pre/.core/.post) or ranges."""
    if segment is not None:
        pre, core, post = segment.pre, segment.core, segment.post
    if pre is None or post is None:
        raise ValueError("segment_anomalous needs a segment or both pre= and post= frame ranges")
    return segment_anomaly(predictions, pre, post, core, window).anomalous
