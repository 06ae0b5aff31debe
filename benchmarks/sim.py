"""Simulator throughput: render frames/s, physics ticks/s and demonstrations/minute on K workers.

    .venv/bin/python benchmarks/sim.py                 # 12 episodes on 2 workers, 224x224, 2 cameras
    .venv/bin/python benchmarks/sim.py --episodes 36   # = the quick preset

Prints the figures the README quotes and the projected wall time of the quick (36) and paper (544)
presets at the measured rate.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path


def render_rate(seconds: float = 4.0) -> tuple[float, str]:
    from conditionnet.sim import BartendingScene, SceneConfig

    with BartendingScene(SceneConfig(), seed=0) as scene:
        scene.render()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            n += len(scene.render())
        return n / (time.perf_counter() - t0), scene.renderer_name


def physics_rate(ticks: int = 60) -> float:
    from conditionnet.sim import BartendingScene, SceneConfig, SkillLibrary

    with BartendingScene(SceneConfig(), seed=0) as scene:
        t0 = time.perf_counter()
        n = 0
        for action in SkillLibrary.ACTIONS[:2]:  # pick up and pour (juice particles)
            skill = SkillLibrary().create(action, scene)
            for phase in ("pre", "core"):
                while not skill.motion(phase).step():
                    n += 1
        return n / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="keep the dataset here (default: a temporary folder)")
    args = ap.parse_args()

    from conditionnet.sim.generate import GenerateConfig, generate

    rps, renderer = render_rate()
    print(f"render: {rps:.1f} frames/s (one process, 224x224, {renderer} renderer, no shadows)")
    print(f"control ticks (physics + IK, no rendering): {physics_rate():.1f} ticks/s")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "bench"
        cfg = GenerateConfig(out=out, episodes=args.episodes, seed=args.seed, workers=args.workers, preview=False)
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        report = generate(cfg)
        wall = time.perf_counter() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU time of the (reaped) workers: what the run costs on cores nobody else is using
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    cams = len(cfg.scene.cameras)
    dpm = 60.0 * report.written / wall if wall > 0 else 0.0
    print(
        f"generate: {report.written} episodes, {report.frames} frames x {cams} cameras in {wall:.1f} s "
        f"on {args.workers} workers"
    )
    print(f"  demonstrations/minute: {dpm:.1f}")
    print(f"  rendered frames/s (all workers): {report.frames * cams / wall:.1f}")
    print(f"  outcomes: {dict(report.outcomes)}; failure kinds: {dict(report.kinds)}")
    if dpm > 0:
        print(f"  projected at this rate: quick preset (36) {36 / dpm:.1f} min, paper preset (544) {544 / dpm:.1f} min")
    if report.written and cpu > 0:
        per = cpu / report.written
        free = 60.0 * args.workers / per
        print(
            f"  worker CPU time: {per:.2f} s per demonstration -> on {args.workers} otherwise idle cores "
            f"{free:.1f} demos/min, paper preset {544 / free:.1f} min (load average now {os.getloadavg()[0]:.1f})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
