"""Running scenarios: one (`run_scenario`: the monitor on a world, then events.jsonl, timeline.png,
camera_overlay.mp4, summary.json and the tree into its folder, and with `rerun=` a rerun recording), several
(`run_scenarios`: summary.json and summary.md over them) and each on several scene seeds (`run_seeds`:
pass_rate.md)."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from conditionnet.fileio import write_text_atomic
from conditionnet.suites import Suite, load_suite

from .monitor import Monitor, MonitorConfig, MonitorRun, write_jsonl
from .outcome import ScenarioResult, score_run
from .scenarios import ScenarioSpec, get_scenario
from .summary import pass_rate_markdown, summary_markdown
from .world import BARTENDING

log = logging.getLogger(__name__)


def task_suite(suite: Suite | str | os.PathLike | None = None, world=None) -> Suite:
    """`suite` (a Suite, a packaged name or a suite file); None: the world's suite, else the bartending
    suite the simulator runs."""
    if suite is None:
        suite = getattr(world, "suite", None) or BARTENDING
    return suite if isinstance(suite, Suite) else load_suite(suite)


def task_actions(suite: Suite | str | os.PathLike | None = None) -> tuple[str, ...]:
    """The task order (`task`) of the suite: the tree's priorities."""
    return task_suite(suite).task


def task_predecessors(
    actions: Sequence[str], suite: Suite | str | os.PathLike | None = None
) -> dict[str, tuple[str, ...]]:
    """For each action, the actions whose effect is its precondition (`Suite.predecessors`); a pre-phase
    halt checks them for a lost effect (a dropped object: redo its pick-up)."""
    return task_suite(suite).predecessors(actions)


def training_dataset_header(run_dir: str | os.PathLike) -> dict | None:
    """The dataset.json of the run's training data (None: an unfinished or shipped run, or moved data)."""
    from conditionnet.pretrained import resolve_run

    try:
        data_dir = json.loads(Path(resolve_run(run_dir), "train_summary.json").read_text(encoding="utf-8"))["data_dir"]
        return json.loads(Path(data_dir, "dataset.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def trained_suite(run_dir: str | os.PathLike) -> str | None:
    """The suite a run was trained on: a shipped model's card, else its training data's dataset.json."""
    from conditionnet.pretrained import read_metrics

    shipped = read_metrics(run_dir).get("trained_on", {}).get("suite")
    if shipped:
        return str(shipped)
    header = training_dataset_header(run_dir)
    return str(header["suite"]) if isinstance(header, dict) and "suite" in header else None


def training_renderer(run_dir: str | os.PathLike | None) -> str:
    """The sim renderer of the run's training data ("tiny", the generator's default, when unknown).

    The model only knows the images it was trained on: TinyRenderer and EGL frames differ in background,
    lighting and shading enough to flip predictions, so the monitor's camera must draw like the dataset.
    """
    if run_dir is None:
        return "tiny"
    from conditionnet.pretrained import read_metrics

    shipped = read_metrics(run_dir).get("trained_on", {}).get("renderer")  # a shipped model records it
    if shipped in ("tiny", "egl", "auto"):
        return shipped
    try:
        renderer = training_dataset_header(run_dir)["extra"]["scene"]["renderer"]  # type: ignore[index]
    except (KeyError, TypeError):  # moved data, imported data, older runs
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
    suite: Suite | str | os.PathLike | None = None,
    rerun: str | os.PathLike | None = None,
) -> ScenarioResult:
    """Run one scenario on the simulator and write its artefacts to `out_dir` (None: write nothing).

    `run_dir` is a trained run (model.safetensors + config) or None together with `oracle=True`.
    `world`/`source` may be given to reuse objects (tests use the symbolic world); by default a fresh
    `SimWorld(seed)` and an `OracleSource` or `ModelSource(run_dir)`. `renderer` (tiny/egl/auto) draws
    the sim camera; None uses the renderer the run's training data was generated with (`training_renderer`).
    `precision`: the model's compute precision (conditionnet.precision; auto: the hardware decides).
    `suite`: the task (its scenarios, order and predecessors); None: the world's suite, else bartending.
    `rerun`: write a rerun recording (.rrd) of the run there (`monitor/recording.py`; needs rerun-sdk).
    """
    task = task_suite(suite, world)
    spec = get_scenario(scenario, task) if isinstance(scenario, str) else scenario
    if run_dir is None and not oracle and source is None:
        raise ValueError("run_scenario needs a run directory, or oracle=True")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    actions = task.task if world is None else tuple(world.actions)
    if source is None:
        source = _default_source(run_dir, actions, oracle, precision)
    want_pixels = source.needs_image or (video and out is not None)
    own_world = world is None
    if world is None:
        world = _sim_world(task, None if oracle else run_dir, seed, actions, image_size, camera, renderer)
    config = _run_config(config, source.name, render=bool(video and out is not None) or rerun is not None)
    recording = None
    if rerun is not None:
        from .recording import RerunRecording

        recording = RerunRecording(rerun, actions, name=f"{spec.name} ({source.name}, seed {seed})", fps=world.fps)

    writer = None
    if video and out is not None and want_pixels:
        from .video import OverlayVideoWriter

        writer = OverlayVideoWriter(out / "camera_overlay.mp4", fps=world.fps, actions=actions)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc=spec.name, unit="tick", leave=False)
    t0 = time.perf_counter()
    try:
        mon, run, events = _run_monitor(world, source, config, spec, task.predecessors(actions), writer, bar, recording)
    finally:
        if writer is not None:
            writer.close()
        if recording is not None:
            recording.close()
        if bar is not None:
            bar.close()
        if own_world:
            world.close()
    result = score_run(spec, run, events, source.name, seed, actions, time.perf_counter() - t0)
    if recording is not None:
        result.files["rerun"] = str(recording.path)
    if out is not None:
        _write_artefacts(out, spec, source.name, run, events, mon, result, writer is not None, timeline)
    return result


def _default_source(run_dir, actions: Sequence[str], oracle: bool, precision: str):
    from .condition_sources import ModelSource, OracleSource

    return OracleSource(actions) if oracle else ModelSource.from_run(run_dir, actions, precision)


def _sim_world(
    suite: Suite,
    trained_on: str | os.PathLike | None,
    seed: int,
    actions: Sequence[str],
    image_size: tuple[int, int],
    camera: str,
    renderer: str | None,
):
    """A fresh SimWorld; `renderer` None draws like the training data of the run `trained_on`."""
    from .simworld import SimWorldConfig, sim_world  # ValueError for a suite without a simulator

    if renderer is None:
        renderer = training_renderer(trained_on)
    return sim_world(suite, seed, SimWorldConfig(image_size=image_size, camera=camera, renderer=renderer), actions)


def _run_config(config: MonitorConfig | None, source_name: str, render: bool) -> MonitorConfig:
    if config is None:
        # the oracle answers instantly; the model's latency is its measured inference time
        config = MonitorConfig(latency_s=0.0 if source_name == "oracle" else None)
    # pixels for the video; the monitor renders the other frames only when the source evaluates them
    return MonitorConfig(**{**asdict(config), "render": render})


def _run_monitor(
    world,
    source,
    config: MonitorConfig,
    spec: ScenarioSpec,
    predecessors: dict[str, tuple[str, ...]],
    writer,
    bar,
    recording=None,
) -> tuple[Monitor, MonitorRun, list[dict]]:
    """The monitor's run of one scenario, every event kept (and counted on `bar`), every frame to `writer`;
    events and frames also to the rerun `recording`."""
    events: list[dict] = []

    def on_event(e: dict) -> None:
        events.append(e)
        if recording is not None:
            recording.monitor_event(e)
        if bar is not None:
            bar.update(1)

    def on_frame(image, info) -> None:
        if writer is not None and image is not None:
            writer.write(image, info)
        if recording is not None:
            recording.image(info["frame"], image)

    mon = Monitor(
        world,
        source,
        config,
        triggers=spec.triggers,
        on_event=on_event,
        predecessors=predecessors,
        on_frame=on_frame if writer is not None or recording is not None else None,
    )
    return mon, mon.run(), events


def _write_artefacts(
    out: Path,
    spec: ScenarioSpec,
    source_name: str,
    run: MonitorRun,
    events: list[dict],
    mon: Monitor,
    result: ScenarioResult,
    video_written: bool,
    timeline: bool,
) -> None:
    """events.jsonl, timeline.png, the tree and summary.json (the video is already written); their paths
    go into `result.files`."""
    write_jsonl(out / "events.jsonl", events)
    result.files["events"] = str(out / "events.jsonl")
    if video_written:
        result.files["video"] = str(out / "camera_overlay.mp4")
    if timeline:
        from .timeline import plot_timeline

        plot_timeline(
            run,
            out / "timeline.png",
            title=f"{spec.name} ({source_name})",
            perturbation_frames=[e["frame"] for e in events if e.get("perturbation")],
        )
        result.files["timeline"] = str(out / "timeline.png")
    from .bt import render_tree

    result.files.update({f"tree_{k}": v for k, v in render_tree(mon.tree, out).items() if k != "text"})
    _write_json(out / "summary.json", asdict(result))


def _write_json(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, default=str) + "\n")


def _load_model_once(run_dir, oracle: bool, kwargs: dict) -> None:
    """Put a ModelSource into `kwargs` unless one is given (or the oracle or a test world is used), so
    several scenario runs share one loaded model."""
    if not oracle and kwargs.get("source") is None and kwargs.get("world") is None:
        from .condition_sources import ModelSource

        actions = task_actions(kwargs.get("suite"))
        kwargs["source"] = ModelSource.from_run(run_dir, actions, kwargs.get("precision", "auto"))


def run_scenarios(
    run_dir, names: Sequence[str], out_dir, oracle: bool = False, seed: int = 0, resume: bool = False, **kwargs
) -> list[ScenarioResult]:
    """Run several scenarios (each into out_dir/<name>/) and write summary.json + summary.md.

    With `rerun=FILE.rrd` each scenario is recorded to FILE-<name>.rrd (`recording.recording_path`). With
    `resume`, a scenario whose folder already holds the summary.json of a finished run of it (same
    scenario, seed and source) is read back instead of run again: the caller vouches that the model and
    settings are the ones that wrote it."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not (resume and _all_finished([(out / name, name, seed) for name in names], oracle)):
        _load_model_once(run_dir, oracle, kwargs)
    rerun = kwargs.pop("rerun", None)
    results = []
    for name in names:
        if rerun is not None:
            from .recording import recording_path

            kwargs["rerun"] = recording_path(rerun, name)
        done = _finished_result(out / name, name, seed, oracle) if resume else None
        res = done or run_scenario(run_dir, name, out / name, oracle=oracle, seed=seed, **kwargs)
        log.info("%s: %s (%s)", name, "pass" if res.passed else "FAIL", "; ".join(res.problems) or res.task_result)
        results.append(res)
        _write_json(out / "summary.json", [r.row() for r in results])  # rewritten after each: resumable view
        write_text_atomic(out / "summary.md", summary_markdown(results))
    return results


def _all_finished(runs: Sequence[tuple[Path, str, int]], oracle: bool) -> bool:
    """Whether every (folder, scenario, seed) holds a finished run, so resuming needs no model loaded."""
    return all(_finished_result(folder, name, seed, oracle) is not None for folder, name, seed in runs)


def _finished_result(folder: Path, name: str, seed: int, oracle: bool) -> ScenarioResult | None:
    """The ScenarioResult a finished run left in `folder` (its summary.json), if it is this scenario's."""
    path = folder / "summary.json"
    try:
        result = ScenarioResult(**json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError):
        return None  # absent, cut short or of another format: run it again
    source = "oracle" if oracle else "model"
    return result if (result.scenario, result.seed, result.source) == (name, seed, source) else None


def run_seeds(
    run_dir, names: Sequence[str], out_dir, seeds: Sequence[int], oracle: bool = False, **kwargs
) -> list[ScenarioResult]:
    """Every scenario on every scene seed (out_dir/seed-<s>/<name>/), then pass_rate.md and summary.json.

    One seed is one scene (layout, colours, light, camera jitter); a pass rate over several says more
    about a model than one scene does. With `rerun=FILE.rrd` each run is recorded to FILE-seed-<s>-<name>.rrd.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = [(out / f"seed-{seed}" / name, name, seed) for seed in seeds for name in names]
    if not (kwargs.get("resume") and _all_finished(runs, oracle)):
        _load_model_once(run_dir, oracle, kwargs)  # once for all seeds
    rerun = kwargs.pop("rerun", None)
    results: list[ScenarioResult] = []
    for seed in seeds:
        if rerun is not None:
            from .recording import recording_path

            kwargs["rerun"] = recording_path(rerun, f"seed-{seed}")
        results += run_scenarios(run_dir, names, out / f"seed-{seed}", oracle=oracle, seed=seed, **kwargs)
        _write_json(out / "summary.json", [r.row() for r in results])
        write_text_atomic(out / "pass_rate.md", pass_rate_markdown(results))
    return results
