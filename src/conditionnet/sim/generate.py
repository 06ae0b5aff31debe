"""Generate a dataset of simulated demonstrations: deterministic per seed, resumable, multi-process.

Every episode's plan (action, failure kind and its random details) depends only on (seed, index), so
a rerun with the same seed writes the same episodes, skips the ones already on disk, and any number of
workers produce the same data. Each worker process owns one scene and one DatasetWriter on the shared
directory (episodes are committed atomically); the parent shows progress, then writes the split.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import os
import queue as queue_module
import signal
import time
import traceback
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import failures
from .config import SIMULATOR_VERSION, SceneConfig
from .episode import TASK, TASK_ORDERS, EpisodeSpec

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


@dataclass(frozen=True)
class GenerateConfig:
    out: Path
    episodes: int = 36  # single-action episodes
    seed: int = 0
    workers: int = 2
    suite: str = "bartending"
    task_episodes: int = 0  # whole-task episodes (all 6 actions in a row), written after the single-action ones
    success_rate: float = PAPER_SUCCESS_RATE
    scene: SceneConfig = field(default_factory=lambda: SceneConfig(renderer="tiny"))
    train_ratio: float = 0.7
    preview: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.episodes < 0 or self.task_episodes < 0 or self.episodes + self.task_episodes < 1:
            raise ValueError(
                f"episodes ({self.episodes}) and task_episodes ({self.task_episodes}) must be >= 0 "
                "with at least one episode in all"
            )
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not 0.0 <= self.success_rate <= 1.0:
            raise ValueError(f"success_rate must be in [0, 1], got {self.success_rate}")
        if self.suite != "bartending":
            raise ValueError(f"suite {self.suite!r} has no simulator; the built-in suite is 'bartending'")


def episode_id(cfg: GenerateConfig, index: int, whole_task: bool = False) -> str:
    kind = "task" if whole_task else "act"
    return f"bartending-{kind}-s{cfg.seed}-{index:05d}"


def episode_keys(cfg: GenerateConfig) -> list[tuple[int, bool]]:
    """(index, whole_task) of every episode of `cfg`, single-action ones first."""
    return [(i, False) for i in range(cfg.episodes)] + [(i, True) for i in range(cfg.task_episodes)]


def plan_episode(cfg: GenerateConfig, index: int, whole_task: bool = False) -> EpisodeSpec:
    """The spec of episode `index`; a pure function of (seed, index, whole_task, success_rate)."""
    rng = np.random.default_rng([int(cfg.seed), int(index), 1 if whole_task else 0])
    scene_seed = int(rng.integers(0, 2**31 - 1))
    # demonstrations differ in pace: approach 1.0-1.5 s, effect shown 0.9-1.3 s (>= 8 frames each)
    timing = {"approach_ticks": int(rng.integers(10, 16)), "effect_ticks": int(rng.integers(9, 14))}
    eid = episode_id(cfg, index, whole_task)
    if whole_task:
        # the chain order has its own stream (a failing episode's is set below)
        order = TASK_ORDERS[int(np.random.default_rng([int(cfg.seed), int(index), 2]).integers(0, len(TASK_ORDERS)))]
        # One injected failure per failing episode; later actions then run on whatever world is left.
        # Failing episodes are spread evenly over the indices at `fail_p` and take the catalogue's
        # (action, kind) pairs in turn, the second round in the other chain order, so each failure's
        # aftermath is shown once a preset has as many failing episodes as pairs.
        fail_p = min(1.0, (1.0 - cfg.success_rate) * 2.0)
        j = math.floor(index * fail_p)  # failing episodes before this index
        if math.floor((index + 1) * fail_p) > j:
            pairs = failures.TASK_FAILURES
            action, kind = pairs[j % len(pairs)]
            order = TASK_ORDERS[(j + j // len(pairs)) % len(TASK_ORDERS)]
            return EpisodeSpec(
                eid, scene_seed, order, order.index(action), failures.plan(action, kind, rng), params=timing
            )
        return EpisodeSpec(eid, scene_seed, order, params=timing)
    action = TASK[index % len(TASK)]
    # fail on the top end of the draw, so a larger share for one action adds failures and keeps the rest
    if rng.random() >= 1.0 - failures.failure_rate(action, 1.0 - cfg.success_rate, TASK):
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
            "simulator_version": SIMULATOR_VERSION,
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
        result = run_episode(spec, scene=scene, on_frame=ep.add_frame)
        for seg in result.segments:
            ep.add_segment(seg.to_segment())
        ep.conditions = {a: [CONDITION_CLASSES.index(c) for c in v] for a, v in result.conditions.items()}
        ep.extra.update(result.extra())
    return {
        "frames": result.num_frames,
        "segments": [(s.action, s.success, s.precondition_met, s.failure, s.intended_failure) for s in result.segments],
    }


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


def _worker(cfg: GenerateConfig, keys: list[tuple[int, bool]], queue) -> None:
    from .scene import BartendingScene

    # This process reports only through `queue`: send its fd 1 (where PyBullet's C code prints, and
    # whose buffered output may surface at any later flush) to /dev/null so it cannot garble the bar.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)

    try:
        writer = _writer(cfg)
        scene = BartendingScene(cfg.scene)
    except Exception:
        queue.put(("fatal", None, traceback.format_exc()))
        return
    try:
        for index, whole_task in keys:
            spec = plan_episode(cfg, index, whole_task)
            if writer.has_episode(spec.episode_id):
                stale = stale_episode(writer, spec)
                queue.put(("error", spec.episode_id, stale) if stale else ("skip", spec.episode_id, None))
                continue
            t0 = time.perf_counter()
            try:
                summary = write_episode(writer, spec, scene)
            except Exception:
                queue.put(("error", spec.episode_id, traceback.format_exc()))
                continue
            summary["seconds"] = time.perf_counter() - t0
            queue.put(("done", spec.episode_id, summary))
    except KeyboardInterrupt:
        pass  # the parent asked us to stop; the unfinished episode was discarded
    finally:
        scene.close()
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
    from tqdm import tqdm

    t0 = time.perf_counter()
    _writer(cfg)  # creates (or checks) dataset.json once, before workers race for it
    indices = episode_keys(cfg)
    workers = max(1, min(cfg.workers, len(indices)))
    chunks = [indices[w::workers] for w in range(workers)]  # interleaved: actions spread evenly
    report = GenerateReport()
    ctx = mp.get_context("spawn")  # a fresh interpreter: no inherited PyBullet/OpenGL state
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(cfg, chunk, queue), daemon=True) for chunk in chunks]
    for proc in procs:
        proc.start()
    bar = tqdm(total=len(indices), desc="sim generate", unit="episode", disable=not cfg.progress, smoothing=0.1)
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
            if kind == "exit":
                exited += 1
            elif kind == "fatal":
                exited += 1
                report.errors.append(("worker", payload))
                log.error("worker failed to start:\n%s", payload)
            elif kind == "skip":
                report.skipped += 1
                bar.update(1)
            elif kind == "error":
                report.errors.append((eid, payload))
                log.error("episode %s failed:\n%s", eid, payload)
                bar.update(1)
            else:
                report.written += 1
                report.frames += payload["frames"]
                for _action, ok, met, failure, _intended in payload["segments"]:
                    report.outcomes["success" if ok and met else "failure"] += 1
                    report.kinds[failure] += 1
                bar.update(1)
                bar.set_postfix(ok=report.outcomes["success"], fail=report.outcomes["failure"])
    except BaseException:
        # interrupted: ask the workers to stop the same way (their unfinished episode is discarded
        # by the writer), so a re-run resumes cleanly
        for proc in procs:
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGINT)
        raise
    finally:
        bar.close()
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
    report.seconds = time.perf_counter() - t0
    writer = _writer(cfg)
    report.split = writer.write_split(seed=cfg.seed, train_ratio=cfg.train_ratio)
    if cfg.preview and report.split and (report.split["train"] or report.split["val"]):
        from .preview import contact_sheet

        report.preview = contact_sheet(cfg.out, cfg.out / "preview.png")
    return report


def config_from_preset(preset: str | None, **overrides) -> GenerateConfig:
    """A GenerateConfig from a preset plus explicit values (None = not given).

    An explicit `episodes` or `task_episodes` replaces the preset's value (0 turns that kind off).
    """
    values: dict[str, Any] = {}
    if preset is not None:
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}")
        values.update(PRESETS[preset])
    values.update({k: v for k, v in overrides.items() if v is not None})
    return GenerateConfig(**values)


__all__ = ["GenerateConfig", "GenerateReport", "PRESETS", "config_from_preset", "generate", "plan_episode"]
