"""Frames/s of the frozen DINOv2 ViT-S/14 image encoder on this machine, fp32 vs bf16 autocast.

    .venv/bin/python benchmarks/encode.py                  # batch sizes 1 and 8, a few seconds each
    .venv/bin/python benchmarks/encode.py --batch-sizes 1 8 32 --seconds 10 --threads 2

Times `forward_preprocessed` (the backbone only; frames are already 224x224 and normalised), after
warm-up, and reports the median over repeated timed calls. Preprocessing cost is printed separately.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def _time(fn, seconds: float, min_iters: int = 3) -> list[float]:
    times = []
    start = time.perf_counter()
    while len(times) < min_iters or time.perf_counter() - start < seconds:
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def _cpu_summary() -> str:
    """CPU model and the bf16 matrix units that decide how much bf16 helps (AMX >> AVX512-BF16 > none)."""
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        return "cpu unknown"
    model = next((l.split(":", 1)[1].strip() for l in text.splitlines() if l.startswith("model name")), "?")
    flags = set(next((l.split(":", 1)[1].split() for l in text.splitlines() if l.startswith("flags")), []))
    units = [name for name in ("amx_bf16", "avx512_bf16") if name in flags] or ["no bf16 units"]
    return f"{model} ({', '.join(units)})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--dtypes", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    ap.add_argument("--seconds", type=float, default=4.0, help="timed seconds per configuration")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    ap.add_argument("--weights", default=None, help="explicit weights (default: the documented source order)")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from conditionnet.encoders import ImageEncoder, load_image_encoder

    if args.threads:
        torch.set_num_threads(args.threads)
    base = load_image_encoder(weights=args.weights, dtype="fp32", device=args.device)
    print(f"encoder: {base.name} from {base.source}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, {_cpu_summary()}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.2f} on {os.cpu_count()} cores (figures are only meaningful on an idle machine)")

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (max(args.batch_sizes), 224, 224, 3), dtype=np.uint8)
    big = rng.integers(0, 256, (8, 480, 640, 3), dtype=np.uint8)
    t = statistics.median(_time(lambda: base.preprocess(images[:8]), 1.0))
    t_big = statistics.median(_time(lambda: base.preprocess(big), 1.0))
    print(f"preprocess: {8 / t:.0f} frames/s at 224x224 (passthrough), {8 / t_big:.0f} frames/s from 640x480")

    print(f"{'dtype':>5} {'batch':>5} {'ms/frame':>9} {'frames/s':>9}")
    results = {}
    for dtype in args.dtypes:
        enc = ImageEncoder(base.model, base.source, dtype=dtype, device=args.device)
        for bs in args.batch_sizes:
            x = enc.preprocess(images[:bs])
            enc.forward_preprocessed(x)  # warm-up: kernel selection, bf16 weight casts
            med = statistics.median(_time(lambda: enc.forward_preprocessed(x), args.seconds))
            results[(dtype, bs)] = bs / med
            print(f"{dtype:>5} {bs:>5} {1000 * med / bs:>9.1f} {bs / med:>9.2f}")
    for bs in args.batch_sizes:
        if ("fp32", bs) in results and ("bf16", bs) in results:
            print(f"batch {bs}: bf16 is {results[('bf16', bs)] / results[('fp32', bs)]:.2f}x fp32")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
