"""Monitoring scenarios on the simulated robot, each with its expected outcome as data, and the runner.

A scenario is the nominal bartending task plus perturbations fired at a phase tick of an action
(`Trigger`): a person pushes the arm during the pour, takes the bottle away, the cloth grasp misses, the
cup disappears, the bottle slips out of the hand. The expected outcome names which anomaly must be
detected (action, phase), what the decision must be, and how the task ends (finished, finished after a
recovery, or Idle with some actions never done).

`run_scenario(run_dir_or_None, scenario, out_dir, oracle=False, seed=0)` runs one and writes
events.jsonl, timeline.png, camera_overlay.mp4, summary.json and the tree text into `out_dir`;
`run_scenarios([...])` runs several and writes the one-line-per-scenario table (JSON + markdown).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

from conditionnet.anomaly import is_mismatch
from conditionnet.datasets.format import CONDITION_CLASSES
from conditionnet.fileio import write_text_atomic

from .monitor import Monitor, MonitorConfig, MonitorRun, Trigger, write_jsonl
from .world import Perturbation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExpectedOutcome:
    anomalies: tuple[tuple[str, str], ...] = ()  # (action, phase) that must be detected, in order
    decision: str | None = None  # substring of the first anomaly's decision
    next_action: str | None = None  # what the tree runs after the first anomaly ("Idle" for none)
    # what it runs instead when next_action had already been done before the anomaly (the tree took
    # the other chain first), e.g. "Idle": nothing feasible is left
    next_action_if_done: str | None = None
    task_result: str = "finished"
    not_done: tuple[str, ...] = ()  # actions that must stay undone (e.g. pour without a cup)


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    description: str
    triggers: tuple[Trigger, ...] = ()
    expected: ExpectedOutcome = ExpectedOutcome()


POUR, PICK_BOTTLE, PICK_CLOTH = "pour juice into cup", "pick up bottle", "pick up cloth"

SCENARIOS: dict[str, ScenarioSpec] = {s.name: s for s in (
    ScenarioSpec(
        "nominal", "the bartending task without disturbance",
        expected=ExpectedOutcome(task_result="finished"),
    ),
    ScenarioSpec(
        "push_spill", "a person pushes the arm sideways in the middle of the pour: juice lands on the table",
        (Trigger(Perturbation("push_arm", {"force": (0.0, 45.0, 0.0), "ticks": 10}), POUR, "core", 7),),
        ExpectedOutcome(((POUR, "post"),), decision="wipe spill", next_action="place bottle on table",
                        task_result="finished_with_recovery"),
    ),
    ScenarioSpec(
        "bottle_removed", "a person takes the bottle away while the arm approaches it",
        (Trigger(Perturbation("remove_object", {"name": "bottle"}), PICK_BOTTLE, "pre", 4),),
        ExpectedOutcome(((PICK_BOTTLE, "pre"),), decision="halt pick up bottle", next_action=PICK_CLOTH,
                        next_action_if_done="Idle", task_result="idle", not_done=(PICK_BOTTLE, POUR, "place bottle on table")),
    ),
    ScenarioSpec(
        "cloth_grasp_fail", "the first cloth grasp closes above the cloth (the paper's example): re-pick",
        (Trigger(Perturbation("offset_next_grasp", {"offset": (0.0, 0.0, 0.05)}), PICK_CLOTH, "pre", 0),),
        ExpectedOutcome(((PICK_CLOTH, "post"),), decision="re-grasp cloth", next_action=PICK_CLOTH,
                        task_result="finished_with_recovery"),
    ),
    ScenarioSpec(
        "cup_missing", "a person takes the cup away while the bottle is carried to it",
        (Trigger(Perturbation("remove_object", {"name": "cup"}), POUR, "pre", 3),),
        ExpectedOutcome(((POUR, "pre"),), decision="halt pour", next_action="place bottle on table",
                        task_result="idle", not_done=(POUR,)),
    ),
    ScenarioSpec(
        "drop_carrying", "the lifted bottle slips out of the hand as the carry to the cup begins: re-grasp, then pour",
        (Trigger(Perturbation("drop_held"), POUR, "pre", 0),),
        ExpectedOutcome(((POUR, "pre"),), decision="redo pick up bottle", next_action=PICK_BOTTLE,
                        task_result="finished_with_recovery"),
    ),
)}


def scenario_names() -> tuple[str, ...]:
    return tuple(SCENARIOS)


def get_scenario(name: str) -> ScenarioSpec:
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)} or 'all'")
    return SCENARIOS[name]


# -- evaluation of a run against its expectation -------------------------------------------------------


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
        problems.append(f"{len(false_alarms)} unexpected anomaly(ies): {[(a['action'], a['phase']) for a in false_alarms]}")
    if matched:
        first = matched[0]
        if exp.decision and exp.decision not in first.decision:
            problems.append(f"decision {first.decision!r} does not contain {exp.decision!r}")
        if exp.next_action:
            want = exp.next_action
            if exp.next_action_if_done is not None and any(
                    e["event"] == "done" and e["action"] == want and e["tick"] < first.tick for e in run.tree_log):
                want = exp.next_action_if_done
            nxt = next_action_after(run, first.tick)
            if nxt != want:
                problems.append(f"after the anomaly the tree ran {nxt!r}, expected {want!r}")
    if run.task_result != exp.task_result:
        problems.append(f"task result {run.task_result!r}, expected {exp.task_result!r}")
    for a in exp.not_done:
        if a in run.done:
            problems.append(f"{a!r} was done, expected it not to be")
    return not problems, problems, false_alarms


# -- running -------------------------------------------------------------------------------------------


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
    files: dict[str, str] = field(default_factory=dict)

    def row(self) -> dict:
        """The one-line summary (what the lead tabulates)."""
        keys = ("scenario", "source", "seed", "passed", "anomaly_frame", "perturbation_frame",
                "detection_delay_frames", "decision", "next_action", "task_result", "expected_task_result",
                "false_alarms", "false_alarms_real", "truth_agreement", "frames", "frames_dropped",
                "frames_skipped", "latency_ms_median")
        return {k: getattr(self, k) for k in keys}


def truth_check(results: Sequence[dict]) -> tuple[float | None, dict[tuple[int, int], dict]]:
    """Model against sim on a run's evaluated frames.

    Returns the agreement over checked frames (the running action's predicted class equals the sim's
    measured one; None without measurements), and per (frame, attempt) of every checked frame the sim's
    label and whether the sim, too, calls it a mismatch.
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


def _percentile(values: Sequence[float], q: float) -> float | None:
    import numpy as np

    return round(float(np.percentile(values, q)), 2) if len(values) else None


def _suite():
    try:
        from conditionnet.suites import load_suite

        return load_suite("bartending")
    except Exception:  # suite package absent or invalid: fall back to the simulator's task order
        return None


def task_actions() -> tuple[str, ...]:
    """The bartending task order: `task` of the suite file when present, else the skill library's order."""
    suite = _suite()
    if suite is not None and getattr(suite, "task", None):
        return tuple(suite.task)
    from .world import BARTENDING_ACTIONS

    return BARTENDING_ACTIONS


def task_predecessors(actions: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """For each action, the actions whose effect is its precondition (the suite's pre/post relations);
    a pre-phase halt checks them for a lost effect (dropped bottle -> redo pick up bottle)."""
    suite = _suite()
    if suite is not None and hasattr(suite, "pre_equivalents"):
        return {a: tuple(x for x in suite.pre_equivalents(a) if x in actions) for a in actions}
    return {a: ((actions[i - 1],) if i > 0 else ()) for i, a in enumerate(actions)}


def training_renderer(run_dir: str | os.PathLike | None) -> str:
    """The sim renderer of the run's training data ("tiny", the generator's default, when unknown).

    The model only knows the images it was trained on: TinyRenderer and EGL frames differ in background,
    lighting and shading enough to flip predictions, so the monitor's camera must draw like the dataset.
    """
    if run_dir is None:
        return "tiny"
    try:
        data_dir = json.loads(Path(run_dir, "train_summary.json").read_text(encoding="utf-8"))["data_dir"]
        meta = json.loads(Path(data_dir, "dataset.json").read_text(encoding="utf-8"))
        renderer = meta["extra"]["scene"]["renderer"]
    except (OSError, ValueError, KeyError, TypeError):  # moved data, imported data, older runs
        return "tiny"
    return renderer if renderer in ("tiny", "egl", "auto") else "tiny"


def run_scenario(
    run_dir: str | os.PathLike | None,
    scenario: str | ScenarioSpec,
    out_dir: str | os.PathLike | None,
    oracle: bool = False,
    seed: int = 0,
    *,
    config: MonitorConfig | None = None,
    image_size: tuple[int, int] = (224, 224),
    camera: str = "front",
    video: bool = True,
    timeline: bool = True,
    world=None,
    source=None,
    progress: bool = False,
    renderer: str | None = None,
    precision: str = "auto",
) -> ScenarioResult:
    """Run one scenario on the simulator and write its artefacts to `out_dir` (None: write nothing).

    `run_dir` is a trained run (model.safetensors + config) or None together with `oracle=True`.
    `world`/`source` may be given to reuse objects (tests use the symbolic world); by default a fresh
    `SimWorld(seed)` and an `OracleSource` or `ModelSource(run_dir)`. `renderer` (tiny/egl/auto) draws
    the sim camera; None uses the renderer the run's training data was generated with (`training_renderer`).
    `precision`: the model's compute precision (conditionnet.precision; auto: the hardware decides).
    """
    spec = get_scenario(scenario) if isinstance(scenario, str) else scenario
    if run_dir is None and not oracle and source is None:
        raise ValueError("run_scenario needs a run directory, or oracle=True")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    actions = task_actions() if world is None else tuple(world.actions)
    if source is None:
        from .sources import ModelSource, OracleSource

        source = OracleSource(actions) if oracle else ModelSource.from_run(run_dir, actions, precision)
    want_pixels = source.needs_image or (video and out is not None)
    own_world = world is None
    if world is None:
        from .simworld import SimWorld, SimWorldConfig

        if renderer is None:
            renderer = training_renderer(None if oracle else run_dir)
        world = SimWorld(seed=seed, actions=actions, config=SimWorldConfig(
            image_size=image_size, camera=camera, renderer=renderer))
    if config is None:
        # the oracle answers instantly; the model's latency is its measured inference time
        config = MonitorConfig(latency_s=0.0 if source.name == "oracle" else None)
    # pixels for the video; the monitor renders the other frames only when the source evaluates them
    config = MonitorConfig(**{**asdict(config), "render": bool(video and out is not None)})

    events: list[dict] = []
    writer = None
    if video and out is not None and want_pixels:
        from .video import OverlayVideoWriter

        writer = OverlayVideoWriter(out / "camera_overlay.mp4", fps=world.fps, actions=actions)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc=spec.name, unit="tick", leave=False)

    def on_event(e: dict) -> None:
        events.append(e)
        if bar is not None:
            bar.update(1)

    def on_frame(image, info) -> None:
        if writer is not None and image is not None:
            writer.write(image, info)

    t0 = time.perf_counter()
    try:
        mon = Monitor(world, source, config, triggers=spec.triggers, on_event=on_event,
                      predecessors=task_predecessors(actions),
                      on_frame=on_frame if writer is not None else None)
        run = mon.run()
    finally:
        if writer is not None:
            writer.close()
        if bar is not None:
            bar.close()
        if own_world:
            world.close()
    wall = time.perf_counter() - t0

    passed, problems, false_alarms = check_outcome(spec, run)
    pert_frame = next((e["frame"] for e in events if e.get("perturbation")), None)
    wanted = set(spec.expected.anomalies)
    first = next((a for a in run.anomalies if (a.action, a.phase) in wanted), None)
    lat = [x for x in run.latency_ms if x is not None]
    agreement, truth = truth_check(run.results)
    anomalies = []
    for a in run.anomalies:
        seen = truth.get((a.frame, a.attempt))
        anomalies.append({**asdict(a), "measured": seen["measured"] if seen else None,
                          "sim_mismatch": seen["sim_mismatch"] if seen else None})
    real = sum(1 for f in false_alarms if (truth.get((f["frame"], f["attempt"])) or {}).get("sim_mismatch"))
    result = ScenarioResult(
        scenario=spec.name, source=source.name, seed=seed, passed=passed, problems=problems,
        task_result=run.task_result, expected_task_result=spec.expected.task_result,
        perturbation_frame=pert_frame,
        anomaly_frame=first.frame if first else None,
        detection_delay_frames=(first.frame - pert_frame) if (first and pert_frame is not None) else None,
        decision=first.decision if first else (run.anomalies[0].decision if run.anomalies else None),
        next_action=next_action_after(run, first.tick) if first else None,
        false_alarms=len(false_alarms), anomalies=anomalies,
        done=run.done, not_done=[a for a in actions if a not in run.done],
        frames=run.frames_captured, frames_evaluated=run.frames_evaluated, frames_dropped=run.frames_dropped,
        frames_skipped=run.frames_skipped,
        latency_ms_median=_percentile(lat, 50), latency_ms_p95=_percentile(lat, 95), wall_s=round(wall, 2),
        truth_agreement=agreement, false_alarms_real=real,
    )
    if out is not None:
        write_jsonl(out / "events.jsonl", events)
        result.files["events"] = str(out / "events.jsonl")
        if writer is not None:
            result.files["video"] = str(out / "camera_overlay.mp4")
        if timeline:
            from .timeline import plot_timeline

            plot_timeline(run, out / "timeline.png", title=f"{spec.name} ({source.name})",
                          perturbation_frames=[e["frame"] for e in events if e.get("perturbation")])
            result.files["timeline"] = str(out / "timeline.png")
        from .bt import render_tree

        result.files.update({f"tree_{k}": v for k, v in render_tree(mon.tree, out).items() if k != "text"})
        _write_json(out / "summary.json", asdict(result))
    return result


def _write_json(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, default=str) + "\n")


_TRUTH_NOTE = ("\n*model = sim*: share of the checked (pre/post) frames on which the answer for the running "
               "action equals the sim's measurement; a false alarm is *real* when the sim, too, measured a "
               "mismatch at its frame.\n")


def _share(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _false_alarms(r: ScenarioResult) -> str:
    """The count, and how many of them the sim confirms (the world really was off, just not as the
    scenario planned)."""
    return f"{r.false_alarms} ({r.false_alarms_real} real)" if r.false_alarms_real else str(r.false_alarms)


_FRAMES_NOTE = ("*skipped*: frames no node of the tree reads (core motion; idle with no precondition to check), "
                "never evaluated, out of all frames; *dropped*: frames the tree needed that came while the "
                "evaluator was still busy, out of the frames not skipped.\n")


def summary_markdown(results: Sequence[ScenarioResult]) -> str:
    head = ("| scenario | source | anomaly (frame) | perturbed at | delay | decision | next | task result | "
            "expected | false alarms | model = sim | skipped | dropped | pass |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        anomaly = "none" if r.anomaly_frame is None else str(r.anomaly_frame)
        lines.append(
            f"| {r.scenario} | {r.source} | {anomaly} | {r.perturbation_frame if r.perturbation_frame is not None else '-'} | "
            f"{r.detection_delay_frames if r.detection_delay_frames is not None else '-'} | {r.decision or '-'} | "
            f"{r.next_action or '-'} | {r.task_result} | {r.expected_task_result} | {_false_alarms(r)} | "
            f"{_share(r.truth_agreement)} | {r.frames_skipped}/{r.frames} | "
            f"{r.frames_dropped}/{r.frames - r.frames_skipped} | {'yes' if r.passed else 'NO'} |"
        )
    return "\n".join(lines) + "\n" + _TRUTH_NOTE + "\n" + _FRAMES_NOTE


def _load_model_once(run_dir, oracle: bool, kwargs: dict) -> None:
    """Put a ModelSource into `kwargs` unless one is given (or the oracle or a test world is used), so
    several scenario runs share one loaded model."""
    if not oracle and kwargs.get("source") is None and kwargs.get("world") is None:
        from .sources import ModelSource

        kwargs["source"] = ModelSource.from_run(run_dir, task_actions(), kwargs.get("precision", "auto"))


def run_scenarios(run_dir, names: Sequence[str], out_dir, oracle: bool = False, seed: int = 0,
                  **kwargs) -> list[ScenarioResult]:
    """Run several scenarios (each into out_dir/<name>/) and write summary.json + summary.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _load_model_once(run_dir, oracle, kwargs)
    results = []
    for name in names:
        res = run_scenario(run_dir, name, out / name, oracle=oracle, seed=seed, **kwargs)
        log.info("%s: %s (%s)", name, "pass" if res.passed else "FAIL", "; ".join(res.problems) or res.task_result)
        results.append(res)
        _write_json(out / "summary.json", [r.row() for r in results])  # rewritten after each: resumable view
        write_text_atomic(out / "summary.md", summary_markdown(results))
    return results


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def _false_alarms_sum(rs: Sequence[ScenarioResult]) -> str:
    n, real = sum(r.false_alarms for r in rs), sum(r.false_alarms_real for r in rs)
    return f"{n} ({real} real)" if real else str(n)


def pass_rate_markdown(results: Sequence[ScenarioResult]) -> str:
    """One line per scenario over every seed run: how often it reached its expected outcome, and why not."""
    head = ("| scenario | seeds | passed | failed seeds | expected anomaly detected | median delay | false alarms "
            "| model = sim |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    by_name: dict[str, list[ScenarioResult]] = {}
    for r in results:
        by_name.setdefault(r.scenario, []).append(r)
    for name, rs in by_name.items():
        expects = bool(SCENARIOS[name].expected.anomalies) if name in SCENARIOS else any(r.anomaly_frame is not None for r in rs)
        detected = [r for r in rs if r.anomaly_frame is not None]
        delays = sorted(r.detection_delay_frames for r in rs if r.detection_delay_frames is not None)
        delay = f"{delays[len(delays) // 2]}" if delays else "-"
        failed = ", ".join(str(r.seed) for r in rs if not r.passed) or "-"
        lines.append(
            f"| {name} | {len(rs)} | {sum(r.passed for r in rs)}/{len(rs)} | {failed} | "
            f"{f'{len(detected)}/{len(rs)}' if expects else '-'} | {delay} | {_false_alarms_sum(rs)} | "
            f"{_share(_mean([r.truth_agreement for r in rs]))} |"
        )
    total = sum(r.passed for r in results)
    return ("\n".join(lines) + f"\n\n{total}/{len(results)} scenario runs reached their expected outcome.\n"
            + _TRUTH_NOTE)


def run_seeds(run_dir, names: Sequence[str], out_dir, seeds: Sequence[int], oracle: bool = False,
              **kwargs) -> list[ScenarioResult]:
    """Every scenario on every scene seed (out_dir/seed-<s>/<name>/), then pass_rate.md and summary.json.

    One seed is one scene (layout, colours, light, camera jitter); a pass rate over several says more
    about a model than one scene does.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _load_model_once(run_dir, oracle, kwargs)
    results: list[ScenarioResult] = []
    for seed in seeds:
        results += run_scenarios(run_dir, names, out / f"seed-{seed}", oracle=oracle, seed=seed, **kwargs)
        _write_json(out / "summary.json", [r.row() for r in results])
        write_text_atomic(out / "pass_rate.md", pass_rate_markdown(results))
    return results
