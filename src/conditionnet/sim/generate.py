"""Generate a dataset of simulated demonstrations: deterministic per seed, resumable, multi-process or on Ray.

Every episode's plan (action, failure kind and its random details) depends only on (seed, index), so
a rerun with the same seed writes the same episodes, skips the ones already on disk, and any number of
workers produce the same data. Each worker (a process of the pool, or a Ray actor on a local Ray or a
cluster) owns one scene and one DatasetWriter on the shared directory (episodes are committed atomically)
and runs one episode at a time (`EpisodeWorker`); the parent shows progress, then writes the split.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import os
import queue as queue_module
import shutil
import signal
import time
import traceback
from collections import Counter
from contextlib import closing, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import SceneConfig
from .episode import EpisodeSpec
from .simulators import SIMULATOR_NAMES, get_simulator, simulator_version

log = logging.getLogger(__name__)

#: (Im)PerfectPour: 406 successful of 544 demonstrations.
PAPER_SUCCESS_RATE = 406 / 544

PRESETS: dict[str, dict[str, Any]] = {
    # as many single-action demonstrations as (Im)PerfectPour, plus whole-task episodes: monitoring asks
    # about every action in worlds that earlier actions (or their failures) left, which single-action
    # episodes never show; 60 of them fail 30 times, every failure kind once and most in both chain orders
    "paper": {"episodes": 544, "task_episodes": 60},
    "quick": {"episodes": 36},  # 6 per action; minutes on a laptop, for the demo
}

#: Each simulated suite's presets. The tabletop suite's paper preset has the bartending one's size; its quick
#: preset shows each of its 8 actions 5 times.
SUITE_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "bartending": PRESETS,
    "tabletop": {"paper": {"episodes": 544, "task_episodes": 60}, "quick": {"episodes": 40}},
}


@dataclass(frozen=True)
class GenerateConfig:
    out: Path
    episodes: int = 36  # single-action episodes
    seed: int = 0
    workers: int = 2
    suite: str = "bartending"
    task_episodes: int = 0  # whole-task episodes (all the task's actions in a row), after the single-action ones
    success_rate: float = PAPER_SUCCESS_RATE
    scene: SceneConfig = field(default_factory=lambda: SceneConfig(renderer="tiny"))
    train_ratio: float = 0.7
    preview: bool = True
    progress: bool = True
    executor: str = "pool"  # "pool": processes of this machine; "ray": Ray actors (docs/scaling.md)
    address: str | None = None  # Ray cluster address; None: a local Ray (or the one this process joined)

    def __post_init__(self) -> None:
        if self.executor not in ("pool", "ray"):
            raise ValueError(f"executor must be 'pool' or 'ray', got {self.executor!r}")
        if self.address and self.executor != "ray":
            raise ValueError("a Ray address needs executor 'ray' (--executor ray)")
        if self.episodes < 0 or self.task_episodes < 0 or self.episodes + self.task_episodes < 1:
            raise ValueError(
                f"episodes ({self.episodes}) and task_episodes ({self.task_episodes}) must be >= 0 "
                "with at least one episode in all"
            )
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not 0.0 <= self.success_rate <= 1.0:
            raise ValueError(f"success_rate must be in [0, 1], got {self.success_rate}")
        if self.suite not in SIMULATOR_NAMES:
            raise ValueError(
                f"suite {self.suite!r} has no simulator; the simulated suites are {', '.join(SIMULATOR_NAMES)}"
            )


def episode_id(cfg: GenerateConfig, index: int, whole_task: bool = False) -> str:
    kind = "task" if whole_task else "act"
    return f"{cfg.suite}-{kind}-s{cfg.seed}-{index:05d}"


def episode_keys(cfg: GenerateConfig) -> list[tuple[int, bool]]:
    """(index, whole_task) of every episode of `cfg`, single-action ones first."""
    return [(i, False) for i in range(cfg.episodes)] + [(i, True) for i in range(cfg.task_episodes)]


def plan_episode(cfg: GenerateConfig, index: int, whole_task: bool = False) -> EpisodeSpec:
    """The spec of episode `index`; a pure function of (suite, seed, index, whole_task, success_rate)."""
    sim = get_simulator(cfg.suite)
    failures, task, task_orders = sim.failures, sim.task, sim.task_orders
    rng = np.random.default_rng([int(cfg.seed), int(index), 1 if whole_task else 0])
    scene_seed = int(rng.integers(0, 2**31 - 1))
    # demonstrations differ in pace: approach 1.0-1.5 s, effect shown 0.9-1.3 s (>= 8 frames each)
    timing = {"approach_ticks": int(rng.integers(10, 16)), "effect_ticks": int(rng.integers(9, 14))}
    eid = episode_id(cfg, index, whole_task)
    if whole_task:
        # the chain order has its own stream (a failing episode's is set below)
        order = task_orders[int(np.random.default_rng([int(cfg.seed), int(index), 2]).integers(0, len(task_orders)))]
        # One injected failure per failing episode; later actions then run on whatever world is left.
        # Failing episodes are spread evenly over the indices at `fail_p` and take the catalogue's
        # (action, kind) pairs in turn, the second round in the other chain order, so each failure's
        # aftermath is shown once a preset has as many failing episodes as pairs.
        fail_p = min(1.0, (1.0 - cfg.success_rate) * 2.0)
        j = math.floor(index * fail_p)  # failing episodes before this index
        if math.floor((index + 1) * fail_p) > j:
            pairs = failures.TASK_FAILURES
            action, kind = pairs[j % len(pairs)]
            order = task_orders[(j + j // len(pairs)) % len(task_orders)]
            return EpisodeSpec(
                eid, scene_seed, order, order.index(action), failures.plan(action, kind, rng), params=timing
            )
        return EpisodeSpec(eid, scene_seed, order, params=timing)
    action = task[index % len(task)]
    # fail on the top end of the draw, so a larger share for one action adds failures and keeps the rest
    if rng.random() >= 1.0 - failures.failure_rate(action, 1.0 - cfg.success_rate, task):
        kind = failures.draw_kind(action, rng)
        return EpisodeSpec(eid, scene_seed, (action,), 0, failures.plan(action, kind, rng), params=timing)
    return EpisodeSpec(eid, scene_seed, (action,), params=timing)


def _writer(cfg: GenerateConfig):
    from ..datasets import DatasetWriter

    sc = cfg.scene
    return DatasetWriter(
        cfg.out,
        suite=cfg.suite,
        fps=sc.fps,
        cameras=sc.cameras,
        image_size=sc.image_size,
        extra={
            "generator": "conditionnet.sim",
            "simulator_version": simulator_version(cfg.suite),
            "scene": _jsonable(asdict(sc)),
            "seed": cfg.seed,
            "task_episodes": cfg.task_episodes,
        },
    )


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def write_episode(writer, spec: EpisodeSpec, scene) -> dict[str, Any]:
    """Run `spec` in `scene`, streaming frames into `writer`; returns a small summary."""
    from ..datasets.format import CONDITION_CLASSES
    from .episode import run_episode

    with writer.episode(spec.episode_id) as ep:
        result = run_episode(spec, scene=scene, on_frame=ep.add_frame)  # the scene's simulator
        for seg in result.segments:
            ep.add_segment(seg.to_segment())
        ep.conditions = {a: [CONDITION_CLASSES.index(c) for c in v] for a, v in result.conditions.items()}
        ep.extra.update(result.extra())
    return {
        "frames": result.num_frames,
        "segments": [(s.action, s.success, s.precondition_met, s.failure, s.intended_failure) for s in result.segments],
    }


def check_resumable(writer, scene: SceneConfig | None = None) -> None:
    """Refuse to add episodes to a dataset another version of the simulator wrote, or one written with other
    scene settings than `scene` (looks, renderer, field of view, ...): ValueError naming the field.

    A dataset header without a version was written before versions were recorded: version "1". A setting the
    header lacks (added to SceneConfig later) counts as its default.
    """
    header = writer.root / "dataset.json"
    stored = str(writer.info.extra.get("simulator_version", "1"))
    installed = simulator_version(writer.info.suite)
    if stored != installed:
        raise ValueError(
            f"{header}: extra.simulator_version is {stored}, but the installed "
            f"{writer.info.suite} simulator is version {installed}; one dataset must not mix the two. "
            "Generate into a new --out directory."
        )
    on_disk = writer.info.extra.get("scene")
    if scene is None or not isinstance(on_disk, dict):
        return  # not written by the simulator: nothing to compare
    asked = _jsonable(asdict(scene))
    differences = _differences(on_disk, asked, _jsonable(asdict(type(scene)())))
    if differences:
        raise ValueError(
            f"{header}: the dataset was generated with other scene settings ({'; '.join(differences)}), and "
            "one dataset must not mix two. Resume with the options it was made with, or generate into a new --out "
            "directory."
        )


def _differences(on_disk: dict, asked: dict, default: dict, prefix: str = "") -> list[str]:
    """`extra.scene.<field>: X on disk, Y asked` for each setting of `asked` that `on_disk` holds otherwise."""
    out = []
    for key, value in asked.items():
        stored = on_disk.get(key, default.get(key))
        if isinstance(value, dict) and isinstance(stored, dict):
            out += _differences(stored, value, default.get(key) or {}, f"{prefix}{key}.")
        elif stored != value:
            out.append(f"extra.scene.{prefix}{key}: {stored!r} on disk, {value!r} asked")
    return out


def stale_episode(writer, spec: EpisodeSpec) -> str | None:
    """Why an episode already on disk is not the one `spec` plans (None: it is, or it has no spec).

    Resuming must not mix demonstrations of two simulator versions or settings in one dataset.
    """
    path = writer.episode_dir(spec.episode_id) / "episode.json"
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))["extra"]["spec"]
    except (OSError, ValueError, KeyError, TypeError):
        return None  # not written by the simulator, or unreadable: `conditionnet data validate` reports that
    planned = _jsonable(spec.to_json())
    if json.dumps(stored, sort_keys=True) == json.dumps(planned, sort_keys=True):
        return None
    fields = sorted(k for k in set(stored) | set(planned) if stored.get(k) != planned.get(k))
    return (
        f"{path}: extra.spec differs from what this simulator plans for this episode (field(s) "
        f"{', '.join(fields)}): the dataset was generated by another simulator version or with other "
        f"settings. Generate into a new --out directory, or delete {path.parent} to regenerate it."
    )


class EpisodeWorker:
    """One scene and one writer, reused for episode after episode: the body of a pool process and a Ray actor.

    `run` returns the message the parent records: ("done", id, summary), ("skip", id, None) or ("error", id,
    text); an episode's exception is caught and reported so the worker goes on with the next.
    """

    def __init__(self, cfg: GenerateConfig, on_ray: bool = False):
        if on_ray:
            from ..datasets.executors import check_visible

            check_visible(cfg.out / "dataset.json", "the dataset being generated")
        self.cfg = cfg
        self.writer = _writer(cfg)
        self.scene = get_simulator(cfg.suite).scene_class(cfg.scene)

    def run(self, index: int, whole_task: bool) -> tuple[str, str | None, Any]:
        spec = plan_episode(self.cfg, index, whole_task)
        if self.writer.has_episode(spec.episode_id):
            stale = stale_episode(self.writer, spec)
            return ("error", spec.episode_id, stale) if stale else ("skip", spec.episode_id, None)
        t0 = time.perf_counter()
        try:
            summary = write_episode(self.writer, spec, self.scene)
        except Exception:
            return ("error", spec.episode_id, traceback.format_exc())
        summary["seconds"] = time.perf_counter() - t0
        return ("done", spec.episode_id, summary)

    def close(self) -> None:
        self.scene.close()


def _worker(cfg: GenerateConfig, keys: list[tuple[int, bool]], queue) -> None:
    # This process reports only through `queue`: send its fd 1 (where PyBullet's C code prints, and
    # whose buffered output may surface at any later flush) to /dev/null so it cannot garble the bar.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)

    try:
        worker = EpisodeWorker(cfg)
    except Exception:
        queue.put(("fatal", None, traceback.format_exc()))
        return
    try:
        for index, whole_task in keys:
            queue.put(worker.run(index, whole_task))
    except KeyboardInterrupt:
        pass  # the parent asked us to stop; the unfinished episode was discarded
    finally:
        worker.close()
        queue.put(("exit", None, None))


@dataclass
class GenerateReport:
    written: int = 0
    skipped: int = 0
    errors: list[tuple[str, str]] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    outcomes: Counter = field(default_factory=Counter)
    kinds: Counter = field(default_factory=Counter)
    split: dict[str, Any] | None = None
    preview: Path | None = None

    @property
    def demos_per_minute(self) -> float:
        return 60.0 * self.written / self.seconds if self.seconds > 0 else 0.0


def generate(cfg: GenerateConfig) -> GenerateReport:
    """Write the episodes of `cfg` into `cfg.out` (skipping finished ones) and the split."""
    from ..datasets.progress import progress

    t0 = time.perf_counter()
    check_resumable(_writer(cfg), cfg.scene)  # creates (or checks) dataset.json once, before workers race for it
    indices = episode_keys(cfg)
    workers = max(1, min(cfg.workers, len(indices)))
    report = GenerateReport()
    bar = progress(total=len(indices), desc="sim generate", unit="episode", disable=not cfg.progress, smoothing=0.1)
    try:
        with _sigterm_raises():
            if cfg.executor == "ray":
                _run_ray(cfg, indices, workers, report, bar)
            else:
                _run_pool(cfg, indices, workers, report, bar)
    finally:
        bar.close()
    report.seconds = time.perf_counter() - t0
    writer = _writer(cfg)
    report.split = writer.write_split(seed=cfg.seed, train_ratio=cfg.train_ratio)
    if cfg.preview and report.split and (report.split["train"] or report.split["val"]):
        from .preview import contact_sheet

        report.preview = contact_sheet(cfg.out, cfg.out / "preview.png")
    return report


@contextmanager
def _sigterm_raises():
    """SIGTERM (`kill`, `timeout`, a job scheduler) raises SystemExit here while the workers run. Left at
    its default it ends this process at once, skipping the clean-up that stops the workers, so they go on
    writing episodes with no one to count them."""

    def _exit(signum, _frame):
        raise SystemExit(128 + signum)

    try:
        previous, installed = signal.signal(signal.SIGTERM, _exit), True
    except ValueError:  # not the main thread: signals cannot be handled here, keep the default
        previous, installed = None, False
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous)


def _record(report: GenerateReport, bar, kind: str, eid: str | None, payload) -> None:
    """Count one worker message ("fatal", "skip", "error" or "done") in the report and the bar."""
    if kind == "fatal":
        report.errors.append(("worker", payload))
        log.error("worker failed to start:\n%s", payload)
        return
    bar.update(1)
    if kind == "skip":
        report.skipped += 1
    elif kind == "error":
        report.errors.append((eid, payload))
        log.error("episode %s failed:\n%s", eid, payload)
    else:
        report.written += 1
        report.frames += payload["frames"]
        for _action, ok, met, failure, _intended in payload["segments"]:
            report.outcomes["success" if ok and met else "failure"] += 1
            report.kinds[failure] += 1
        bar.set_postfix(ok=report.outcomes["success"], fail=report.outcomes["failure"])


def _run_pool(cfg: GenerateConfig, indices, workers: int, report: GenerateReport, bar) -> None:
    chunks = [indices[w::workers] for w in range(workers)]  # interleaved: actions spread evenly
    ctx = mp.get_context("spawn")  # a fresh interpreter: no inherited PyBullet/OpenGL state
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(cfg, chunk, queue), daemon=True) for chunk in chunks]
    for proc in procs:
        proc.start()
    exited = 0
    try:
        while exited < len(procs):
            try:
                kind, eid, payload = queue.get(timeout=5.0)
            except queue_module.Empty:
                # a worker that died without saying so (killed, crashed in C) must not hang the parent
                if all(not proc.is_alive() for proc in procs):
                    break
                continue
            if kind in ("exit", "fatal"):
                exited += 1
            if kind != "exit":
                _record(report, bar, kind, eid, payload)
    except BaseException:
        # interrupted: ask the workers to stop the same way (their unfinished episode is discarded
        # by the writer), so a re-run resumes cleanly
        for proc in procs:
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGINT)
        raise
    finally:
        for proc in procs:
            proc.join(timeout=30)
            if proc.is_alive():  # pragma: no cover - a worker stuck in C code
                proc.terminate()
    crashed = [proc.exitcode for proc in procs if proc.exitcode not in (0, None)]
    if crashed:
        report.errors.append(
            (
                "worker",
                f"{len(crashed)} worker process(es) died, exit codes {crashed}; re-run the same command to resume",
            )
        )


def _run_ray(cfg: GenerateConfig, indices, workers: int, report: GenerateReport, bar) -> None:
    """The same episodes as Ray tasks: `workers` actors, each an EpisodeWorker (one CPU each)."""
    from ..datasets.executors import map_on_actors, ray_session

    with ray_session(cfg.address) as ray:
        actor_class = ray.remote(num_cpus=1)(EpisodeWorker)
        actors = [actor_class.remote(cfg, True) for _ in range(workers)]

        def discard(key: tuple[int, bool]) -> None:
            # an interrupted run kills its actors mid-episode: remove what they had begun, as the pool's writer does
            for tmp in (cfg.out / "episodes").glob(f".tmp-{episode_id(cfg, *key)}-*"):
                shutil.rmtree(tmp, ignore_errors=True)

        with closing(map_on_actors(ray, actors, "run", indices, on_abandon=discard)) as results:
            for (index, whole_task), result in results:
                if isinstance(result, BaseException):
                    result = ("error", episode_id(cfg, index, whole_task), f"Ray task failed: {result}")
                _record(report, bar, *result)


def config_from_preset(preset: str | None, **overrides) -> GenerateConfig:
    """A GenerateConfig from a preset plus explicit values (None = not given).

    An explicit `episodes` or `task_episodes` replaces the preset's value (0 turns that kind off). The
    presets are those of the `suite` override (`SUITE_PRESETS`; default bartending).
    """
    values: dict[str, Any] = {}
    if preset is not None:
        presets = SUITE_PRESETS.get(overrides.get("suite") or "bartending", PRESETS)
        if preset not in presets:
            raise ValueError(f"unknown preset {preset!r}; use one of {', '.join(presets)}")
        values.update(presets[preset])
    values.update({k: v for k, v in overrides.items() if v is not None})
    return GenerateConfig(**values)


__all__ = [
    "EpisodeWorker",
    "GenerateConfig",
    "GenerateReport",
    "PRESETS",
    "SUITE_PRESETS",
    "config_from_preset",
    "generate",
    "plan_episode",
]
