"""Calibrated alarms: streak lengths chosen so nominal segments raise a false alarm at most a rate α you pick.

The paper's rule fires when 8 consecutive frames of a checked phase (pre, post) mismatch. Here the window is
chosen per action and phase from a calibration set of *nominal* segments (precondition met, effect reached)
by split-conformal prediction:

- score of a nominal phase: its longest run of consecutive mismatching frames `r`; infinite when every
  frame mismatches (the rule then fires at any window, since a phase shorter than the window fires when
  all its frames mismatch). A window `k` fires on the phase iff its score is >= k.
- with `n` calibration scores and `q` their ceil((n+1)(1-α'))-th smallest, the window `k = q + 1` gives
  P(a new nominal phase fires) <= α' (Vovk et al.; Angelopoulos & Bates, "A gentle introduction to conformal
  prediction", 2021), when the new phase and the calibration phases are exchangeable: same model, same
  kind of scenes and cameras, the same action and phase.
- a segment has two checked phases, so each is calibrated at α' = α/2 (union bound): the chance that a
  nominal segment raises any alarm is at most α.
- where an action's phase has too few nominal samples for α' (n < 1/α' - 1), the phase's window is
  calibrated on that phase pooled over all actions (the guarantee then assumes exchangeability across
  actions, a stronger assumption, recorded in the file as "pooled"); with too few even pooled, that α
  cannot be calibrated and the command says how many nominal segments it needs.

The guarantee is marginal (on average over calibration sets) and holds per (segment, camera) stream; it
says nothing about scenes, cameras or wording unlike the calibration data (docs/monitoring.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from conditionnet.anomaly import DEFAULT_WINDOW, longest_mismatch_run

PHASES = ("pre", "post")
INFINITE = math.inf


class CalibrationError(ValueError):
    """Too little calibration data for the asked α, or a malformed calibration file; the message says which."""


@dataclass(frozen=True)
class PhaseScore:
    """One nominal (segment, camera) phase of the calibration set."""

    action: str
    phase: str
    score: float  # longest mismatch run, or INFINITE when every frame mismatched


def phase_scores(action: str, predicted: Mapping[int, int], segment) -> list[PhaseScore]:
    """The calibration scores of one nominal segment's checked phases from its frame predictions."""
    out = []
    for phase in PHASES:
        frames = getattr(segment, phase)
        run, length = longest_mismatch_run(predicted, phase, frames)
        if length:
            out.append(PhaseScore(action, phase, INFINITE if run >= length else float(run)))
    return out


def conformal_window(scores: list[float], alpha: float) -> int | None:
    """The smallest window k with P(score >= k) <= alpha for an exchangeable new score; None if n is too small."""
    n = len(scores)
    rank = conformal_rank(n, alpha)
    if rank > n:
        return None
    q = sorted(scores)[rank - 1]
    return None if q == INFINITE else int(q) + 1


def conformal_rank(n: int, alpha: float) -> int:
    """The rank (1-based) of the calibration score that bounds a new score's exceedance at alpha."""
    return math.ceil((n + 1) * (1 - alpha))


def needed_samples(alpha: float) -> int:
    return math.ceil(1 / alpha - 1)


def _why_uncalibrated(alpha: float, per_phase: float, phase: str, values: list[float]) -> str:
    """Why no window meets alpha: too few nominal phases, or too many that mismatch on every frame (no streak
    length tells those from an anomaly)."""
    n, needed = len(values), needed_samples(per_phase)
    head = f"alpha={alpha}: {n} nominal '{phase}' phases cannot calibrate alpha/2={per_phase:g}"
    fix = "calibrate on more nominal episodes or ask for a larger alpha"
    if n < needed:
        return f"{head} (need at least {needed}); {fix}"
    whole = sum(v == INFINITE for v in values)
    allowed = n - conformal_rank(n, per_phase)
    return (
        f"{head}: the model mismatches every frame of {whole} of them and at most {allowed} may, since no streak "
        f"length tells those from an anomaly; {fix}, or improve the model on these phases"
    )


def calibrate_windows(scores: Iterable[PhaseScore], alpha: float) -> dict:
    """Windows per action and phase for segment-level false-alarm rate <= alpha (see the module docstring)."""
    if not 0 < alpha < 1:
        raise CalibrationError(f"alpha must be in (0, 1), got {alpha}")
    per_phase = alpha / len(PHASES)
    scores = list(scores)
    pooled: dict[str, int] = {}
    for phase in PHASES:
        values = [s.score for s in scores if s.phase == phase]
        k = conformal_window(values, per_phase)
        if k is None:
            raise CalibrationError(_why_uncalibrated(alpha, per_phase, phase, values))
        pooled[phase] = k
    windows: dict[str, dict[str, int]] = {}
    sources: dict[str, dict[str, str]] = {}
    for action in sorted({s.action for s in scores}):
        windows[action], sources[action] = {}, {}
        for phase in PHASES:
            values = [s.score for s in scores if s.action == action and s.phase == phase]
            k = conformal_window(values, per_phase)
            windows[action][phase] = pooled[phase] if k is None else k
            sources[action][phase] = f"pooled ({len(values)} samples)" if k is None else f"own ({len(values)} samples)"
    return {"alpha": alpha, "alpha_per_phase": per_phase, "windows": windows, "pooled": pooled, "source": sources}


def windows_for(calibration: Mapping, action: str) -> dict[str, int]:
    """The per-phase windows of `action` from one α entry (the pooled ones for an action it did not see)."""
    return dict(calibration["windows"].get(action, calibration["pooled"]))


def default_windows() -> dict[str, int]:
    return {phase: DEFAULT_WINDOW for phase in PHASES}
