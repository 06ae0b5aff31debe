"""What a scenario run achieved, checked against its `ExpectedOutcome`: the anomalies it had to detect,
the decision, the action the tree ran next, the task result; anomalies beyond the expected ones are false
alarms. `score_run` turns a finished `MonitorRun` into the `ScenarioResult` the runner writes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

from conditionnet.anomaly import is_mismatch
from conditionnet.datasets.format import CONDITION_CLASSES

from .live import UNCERTAIN
from .monitor import MonitorRun

if TYPE_CHECKING:
    from .scenarios import ScenarioSpec


@dataclass
class ScenarioResult:
    scenario: str
    source: str  # oracle | model
    seed: int
    passed: bool
    problems: list[str]
    task_result: str
    expected_task_result: str
    perturbation_frame: int | None
    anomaly_frame: int | None  # first expected anomaly detected
    detection_delay_frames: int | None
    decision: str | None
    next_action: str | None
    false_alarms: int
    anomalies: list[dict]
    done: list[str]
    not_done: list[str]
    frames: int
    frames_evaluated: int
    frames_dropped: int  # needed by the tree, captured while the evaluator was busy
    frames_skipped: int  # read by no node of the tree (core motion, idle with nothing to check)
    latency_ms_median: float | None
    latency_ms_p95: float | None
    wall_s: float
    # how often the source's class for the running action equals the sim's measurement, over the
    # frames the tree checks (pre/post); None when the world was not measured
    truth_agreement: float | None = None
    false_alarms_real: int = 0  # false alarms at whose frame the sim also measured a mismatch
    expects_anomaly: bool = False  # the scenario's expectation lists an anomaly to detect
    frames_checked: int = 0  # evaluated frames of a checked phase (pre/post of the running action)
    frames_uncertain: int = 0  # of those, frames whose answer was uncertain (the rule skipped them)
    unverified: int = 0  # effect checks that accepted the effect without one confident effect frame
    files: dict[str, str] = field(default_factory=dict)

    def row(self) -> dict:
        """The one-line summary: one row of summary.md and pass_rate.md."""
        keys = (
            "scenario",
            "source",
            "seed",
            "passed",
            "anomaly_frame",
            "perturbation_frame",
            "detection_delay_frames",
            "decision",
            "next_action",
            "task_result",
            "expected_task_result",
            "false_alarms",
            "false_alarms_real",
            "truth_agreement",
            "frames",
            "frames_dropped",
            "frames_skipped",
            "frames_checked",
            "frames_uncertain",
            "unverified",
            "latency_ms_median",
        )
        return {k: getattr(self, k) for k in keys}


def next_action_after(run: MonitorRun, tick: int) -> str:
    for e in run.tree_log:
        if e["event"] == "start" and e["tick"] >= tick:
            return e["action"]
    return "Idle"


def check_outcome(spec: ScenarioSpec, run: MonitorRun) -> tuple[bool, list[str], list[dict]]:
    """(passed, reasons for failure, false alarms): anomalies beyond the expected ones are false alarms."""
    exp, problems = spec.expected, []
    detected = [(a.action, a.phase) for a in run.anomalies]
    remaining = list(run.anomalies)
    matched = []
    for want in exp.anomalies:
        hit = next((a for a in remaining if (a.action, a.phase) == want), None)
        if hit is None:
            problems.append(f"expected anomaly {want} not detected (detected: {detected})")
        else:
            matched.append(hit)
            remaining.remove(hit)
    false_alarms = [asdict(a) for a in remaining]
    if false_alarms:
        problems.append(
            f"{len(false_alarms)} unexpected anomaly(ies): {[(a['action'], a['phase']) for a in false_alarms]}"
        )
    if matched:
        problems += _first_anomaly_problems(spec, run, matched[0])
    if run.task_result != exp.task_result:
        problems.append(f"task result {run.task_result!r}, expected {exp.task_result!r}")
    for a in exp.not_done:
        if a in run.done:
            problems.append(f"{a!r} was done, expected it not to be")
    return not problems, problems, false_alarms


def _first_anomaly_problems(spec: ScenarioSpec, run: MonitorRun, first) -> list[str]:
    """What is wrong with the decision on the first expected anomaly and with the action run after it."""
    exp, problems = spec.expected, []
    if exp.decision and exp.decision not in first.decision:
        problems.append(f"decision {first.decision!r} does not contain {exp.decision!r}")
    if exp.next_action:
        want = exp.next_action
        if exp.next_action_if_done is not None and any(
            e["event"] == "done" and e["action"] == want and e["tick"] < first.tick for e in run.tree_log
        ):
            want = exp.next_action_if_done
        nxt = next_action_after(run, first.tick)
        if nxt != want:
            problems.append(f"after the anomaly the tree ran {nxt!r}, expected {want!r}")
    return problems


def truth_check(results: Sequence[dict]) -> tuple[float | None, dict[tuple[int, int], dict]]:
    """Model against sim on a run's evaluated frames.

    Returns the agreement over checked frames (the running action's predicted class equals the sim's
    measured one, which an `uncertain` answer never does; None without measurements), and per (frame,
    attempt) of every checked frame the sim's label and whether the sim, too, calls it a mismatch.
    """
    agree = total = 0
    per_frame: dict[tuple[int, int], dict] = {}
    for r in results:
        measured, expected = r.get("measured"), r.get("expected")
        if not measured or expected is None or r.get("predicted") is None:
            continue
        label = measured[r["action"]]
        total += 1
        agree += label == r["predicted"]
        # "not effect" is what a retry's pre phase expects: the filter's repeat rule
        mismatch = is_mismatch(r["phase"], CONDITION_CLASSES.index(label), repeat=expected == "not effect")
        per_frame[(r["frame"], r["attempt"])] = {"measured": label, "sim_mismatch": mismatch}
    return (round(agree / total, 4) if total else None), per_frame


def score_run(
    spec: ScenarioSpec,
    run: MonitorRun,
    events: Sequence[dict],
    source: str,
    seed: int,
    actions: Sequence[str],
    wall_s: float,
) -> ScenarioResult:
    """The result of one finished run: its check against the expectation, timing and the sim's view."""
    passed, problems, false_alarms = check_outcome(spec, run)
    pert_frame = next((e["frame"] for e in events if e.get("perturbation")), None)
    wanted = set(spec.expected.anomalies)
    first = next((a for a in run.anomalies if (a.action, a.phase) in wanted), None)
    lat = [x for x in run.latency_ms if x is not None]
    agreement, truth = truth_check(run.results)
    checked = [r for r in run.results if r.get("expected") is not None]
    real = sum(1 for f in false_alarms if (truth.get((f["frame"], f["attempt"])) or {}).get("sim_mismatch"))
    return ScenarioResult(
        scenario=spec.name,
        source=source,
        seed=seed,
        passed=passed,
        problems=problems,
        task_result=run.task_result,
        expected_task_result=spec.expected.task_result,
        expects_anomaly=bool(spec.expected.anomalies),
        perturbation_frame=pert_frame,
        anomaly_frame=first.frame if first else None,
        detection_delay_frames=(first.frame - pert_frame) if (first and pert_frame is not None) else None,
        decision=first.decision if first else (run.anomalies[0].decision if run.anomalies else None),
        next_action=next_action_after(run, first.tick) if first else None,
        false_alarms=len(false_alarms),
        anomalies=_anomalies_with_truth(run, truth),
        done=run.done,
        not_done=[a for a in actions if a not in run.done],
        frames=run.frames_captured,
        frames_evaluated=run.frames_evaluated,
        frames_dropped=run.frames_dropped,
        frames_skipped=run.frames_skipped,
        latency_ms_median=_percentile(lat, 50),
        latency_ms_p95=_percentile(lat, 95),
        wall_s=round(wall_s, 2),
        truth_agreement=agreement,
        false_alarms_real=real,
        frames_checked=len(checked),
        frames_uncertain=sum(r.get("predicted") == UNCERTAIN for r in checked),
        unverified=len(run.unverified),
    )


def _anomalies_with_truth(run: MonitorRun, truth: dict[tuple[int, int], dict]) -> list[dict]:
    """Every anomaly of the run with the sim's label at its frame and whether the sim saw a mismatch too."""
    anomalies = []
    for a in run.anomalies:
        seen = truth.get((a.frame, a.attempt))
        anomalies.append(
            {
                **asdict(a),
                "measured": seen["measured"] if seen else None,
                "sim_mismatch": seen["sim_mismatch"] if seen else None,
            }
        )
    return anomalies


def _percentile(values: Sequence[float], q: float) -> float | None:
    import numpy as np

    return round(float(np.percentile(values, q)), 2) if len(values) else None
