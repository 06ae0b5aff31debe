"""Markdown tables of scenario results: one line per run (`summary_markdown`, summary.md) and one line per
scenario over several scene seeds (`pass_rate_markdown`, pass_rate.md)."""

from __future__ import annotations

from collections.abc import Sequence

from .outcome import ScenarioResult

_TRUTH_NOTE = (
    "\n*model = sim*: share of the checked (pre/post) frames on which the answer for the running "
    "action equals the sim's measurement; a false alarm is *real* when the sim, too, measured a "
    "mismatch at its frame.\n"
)

_FRAMES_NOTE = (
    "*skipped*: frames no node of the tree reads (core motion; idle with no precondition to check), "
    "never evaluated, out of all frames; *dropped*: frames the tree needed that came while the "
    "evaluator was still busy, out of the frames not skipped; *uncertain*: evaluated pre/post frames "
    "whose answer for the running action was no class with enough probability (neither a match nor a "
    "mismatch), out of the evaluated pre/post frames, and effect checks accepted without one confident "
    "effect frame (*unverified*).\n"
)


def _uncertain(r: ScenarioResult) -> str:
    cell = f"{r.frames_uncertain}/{r.frames_checked}"
    return cell + (f" ({r.unverified} unverified)" if r.unverified else "")


def _share(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _false_alarms(r: ScenarioResult) -> str:
    """The count, and how many of them the sim confirms (the world really was off, just not as the
    scenario planned)."""
    return f"{r.false_alarms} ({r.false_alarms_real} real)" if r.false_alarms_real else str(r.false_alarms)


def summary_markdown(results: Sequence[ScenarioResult]) -> str:
    head = (
        "| scenario | source | anomaly (frame) | perturbed at | delay | decision | next | task result | "
        "expected | false alarms | model = sim | skipped | dropped | uncertain | pass |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        anomaly = "none" if r.anomaly_frame is None else str(r.anomaly_frame)
        lines.append(
            f"| {r.scenario} | {r.source} | {anomaly} | {r.perturbation_frame if r.perturbation_frame is not None else '-'} | "
            f"{r.detection_delay_frames if r.detection_delay_frames is not None else '-'} | {r.decision or '-'} | "
            f"{r.next_action or '-'} | {r.task_result} | {r.expected_task_result} | {_false_alarms(r)} | "
            f"{_share(r.truth_agreement)} | {r.frames_skipped}/{r.frames} | "
            f"{r.frames_dropped}/{r.frames - r.frames_skipped} | {_uncertain(r)} | {'yes' if r.passed else 'NO'} |"
        )
    return "\n".join(lines) + "\n" + _TRUTH_NOTE + "\n" + _FRAMES_NOTE


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def _false_alarms_sum(rs: Sequence[ScenarioResult]) -> str:
    n, real = sum(r.false_alarms for r in rs), sum(r.false_alarms_real for r in rs)
    return f"{n} ({real} real)" if real else str(n)


def pass_rate_markdown(results: Sequence[ScenarioResult]) -> str:
    """One line per scenario over every seed run: how often it reached its expected outcome, and why not."""
    head = (
        "| scenario | seeds | passed | failed seeds | expected anomaly detected | median delay | false alarms "
        "| model = sim | uncertain |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    by_name: dict[str, list[ScenarioResult]] = {}
    for r in results:
        by_name.setdefault(r.scenario, []).append(r)
    for name, rs in by_name.items():
        lines.append(_pass_rate_line(name, rs))
    total = sum(r.passed for r in results)
    return (
        "\n".join(lines)
        + f"\n\n{total}/{len(results)} scenario runs reached their expected outcome.\n"
        + _TRUTH_NOTE
        + "*uncertain*: share of the evaluated pre/post frames whose answer for the running action was uncertain.\n"
    )


def _pass_rate_line(name: str, rs: Sequence[ScenarioResult]) -> str:
    expects = any(r.expects_anomaly for r in rs)
    detected = [r for r in rs if r.anomaly_frame is not None]
    delays = sorted(r.detection_delay_frames for r in rs if r.detection_delay_frames is not None)
    delay = f"{delays[len(delays) // 2]}" if delays else "-"
    failed = ", ".join(str(r.seed) for r in rs if not r.passed) or "-"
    checked = sum(r.frames_checked for r in rs)
    uncertain = _share(sum(r.frames_uncertain for r in rs) / checked if checked else None)
    unverified = sum(r.unverified for r in rs)
    return (
        f"| {name} | {len(rs)} | {sum(r.passed for r in rs)}/{len(rs)} | {failed} | "
        f"{f'{len(detected)}/{len(rs)}' if expects else '-'} | {delay} | {_false_alarms_sum(rs)} | "
        f"{_share(_mean([r.truth_agreement for r in rs]))} | "
        f"{uncertain}{f' ({unverified} unverified)' if unverified else ''} |"
    )
