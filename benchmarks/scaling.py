"""Episodes/min of `sim generate` and frames/s of `features` for the process pool and Ray, 1 and 2 workers.

    .venv/bin/python benchmarks/scaling.py [--episodes 6] [--image-size 224] [--feature-episodes 3] [--out DIR]

Generation: the same config (seed 0, `--episodes` single-action episodes, cameras front and side, TinyRenderer)
with `--executor pool` and `--executor ray`, 1 and 2 workers, each into a fresh folder; the Ray figures include
starting the local Ray, whose cost is also timed alone. Features: the first `--feature-episodes` episodes'
labelled frames with the fp32 DINOv2 ViT-S/14 backbone (torch runtime) in this process and on 1 and 2 Ray
actors (1 torch thread each). Every output is checked to be the same: datasets byte for byte, feature caches by
content (safetensors writes its metadata map in a random order). Prints a markdown table and the digests.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def digest_tree(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and "features" not in p.relative_to(root).parts:
            h.update(str(p.relative_to(root)).encode())
            h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def digest_cache(features: Path) -> str:
    from safetensors import safe_open
    from safetensors.numpy import load_file

    h = hashlib.sha256()
    for p in sorted(features.rglob("*")):
        rel = str(p.relative_to(features))
        if p.suffix == ".safetensors":
            with safe_open(str(p), framework="np") as f:
                meta = json.dumps(f.metadata(), sort_keys=True)
            arrays = load_file(p)
            h.update((rel + meta).encode())
            for k in sorted(arrays):
                h.update(arrays[k].tobytes())
        elif p.parent.name == "datasets":
            record = {k: v for k, v in json.loads(p.read_text()).items() if k != "updated"}
            h.update((rel + json.dumps(record, sort_keys=True)).encode())
        elif p.is_file() and not p.name.startswith("."):
            h.update(rel.encode() + p.read_bytes())
    return h.hexdigest()


def ray_start_seconds() -> float:
    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    ray.shutdown()
    return time.perf_counter() - t0


def bench_generate(args, work: Path) -> list[dict]:
    from conditionnet.sim.config import SceneConfig
    from conditionnet.sim.generate import GenerateConfig, generate

    rows = []
    scene = SceneConfig(image_size=(args.image_size, args.image_size), cameras=("front", "side"), renderer="tiny")
    for executor, workers in (("pool", 1), ("pool", 2), ("ray", 1), ("ray", 2)):
        out = work / f"gen-{executor}-{workers}"
        cfg = GenerateConfig(
            out=out, episodes=args.episodes, workers=workers, scene=scene, progress=False, executor=executor
        )
        report = generate(cfg)
        assert not report.errors, report.errors
        rows.append(
            {
                "executor": executor,
                "workers": workers,
                "episodes": report.written,
                "seconds": report.seconds,
                "per_min": report.demos_per_minute,
                "digest": digest_tree(out),
                "out": out,
            }
        )
        print(f"generate {executor} x{workers}: {report.seconds:.1f} s", file=sys.stderr, flush=True)
    return rows


def bench_features(args, data: Path) -> list[dict]:
    from conditionnet.datasets import Dataset
    from conditionnet.encoders import load_image_encoder
    from conditionnet.features import FeatureCache
    from conditionnet.features.cache import Executor
    from conditionnet.hardware import configure_threads

    threads = configure_threads(0)
    enc = load_image_encoder(dtype="fp32", image_size=224)
    eids = Dataset(data).episode_ids[: args.feature_episodes]
    rows = []
    for kind, workers in (("local", 1), ("ray", 1), ("ray", 2)):
        shutil.rmtree(data / "features", ignore_errors=True)
        t0 = time.perf_counter()
        cache = FeatureCache.build(
            data, enc, batch_size=16, progress=False, episode_ids=eids, executor=Executor(kind, workers=workers)
        )
        seconds = time.perf_counter() - t0
        frames = cache.build_stats.frames_encoded
        rows.append(
            {
                "executor": kind if kind == "ray" else f"local ({threads} threads)",
                "workers": workers,
                "frames": frames,
                "seconds": seconds,
                "fps": frames / seconds,
                "digest": digest_cache(data / "features"),
            }
        )
        print(f"features {kind} x{workers}: {seconds:.1f} s", file=sys.stderr, flush=True)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--feature-episodes", type=int, default=3)
    p.add_argument("--out", help="work folder (default: a temporary one, removed at the end)")
    args = p.parse_args()
    from conditionnet.hardware import cpu_info

    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="conditionnet-scaling-"))
    load = os.getloadavg()
    start = ray_start_seconds()
    gen = bench_generate(args, work)
    feats = bench_features(args, gen[0]["out"])
    print(f"CPU: {cpu_info().describe()}; load average before: {load[0]:.2f}; local Ray start + stop: {start:.1f} s")
    print("\n| generate | workers | episodes | seconds | episodes/min |\n|---|---:|---:|---:|---:|")
    for r in gen:
        print(f"| {r['executor']} | {r['workers']} | {r['episodes']} | {r['seconds']:.1f} | {r['per_min']:.1f} |")
    print("\n| features | workers | frames | seconds | frames/s |\n|---|---:|---:|---:|---:|")
    for r in feats:
        print(f"| {r['executor']} | {r['workers']} | {r['frames']} | {r['seconds']:.1f} | {r['fps']:.2f} |")
    same_gen = len({r["digest"] for r in gen}) == 1
    same_feat = len({r["digest"] for r in feats}) == 1
    print(f"\ndataset digest: {gen[0]['digest']} ({'identical' if same_gen else 'DIFFERENT'} in all 4 runs)")
    print(f"feature cache digest: {feats[0]['digest']} ({'identical' if same_feat else 'DIFFERENT'} in all 3 runs)")
    if not args.out:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if same_gen and same_feat else 1


if __name__ == "__main__":
    raise SystemExit(main())
