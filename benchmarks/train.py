"""Training throughput (triplets/s) of the default ConditionNET on this CPU, and the implied wall time.

    .venv/bin/python benchmarks/train.py                    # default model, synthetic 257 x 384 tokens
    .venv/bin/python benchmarks/train.py --data DIR          # a real dataset with its feature cache
    .venv/bin/python benchmarks/train.py --threads 1 --amp fp32 --steps 20

It trains `--steps` steps of the default config (width 384, depth 2 + 2, batch 32, bf16 autocast) and
reports the steady-state rate (the first steps, which include warm-up, are excluded), then the wall
time of a full default run: 40 epochs over `--units` (segment, camera) units (paper preset: ~380
training segments x 2 cameras), plus the per-epoch validation triplets.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=None, help="dataset with a feature cache (default: generated toy + synthetic tokens)")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=2, help="steps excluded from the rate")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    ap.add_argument("--amp", choices=("bf16", "fp32"), default="bf16")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--units", type=int, default=760, help="training units of the run to extrapolate to")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("overrides", nargs="*", help="extra config overrides (key=value)")
    args = ap.parse_args(argv)

    import torch

    from conditionnet.training import loop
    from conditionnet.training.config import load_config
    from conditionnet.training.toy import write_toy_dataset

    if args.threads:
        torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="cn-bench-"))
    overrides = [f"amp={args.amp}", f"data.batch_size={args.batch_size}", "progress=false", "data.val_triplets=0",
                 "log_every_steps=1", f"stop_after_steps={args.steps}", "checkpoint_every_steps=100000",
                 f"num_threads={args.threads}", *args.overrides]
    if args.data is None:
        # enough units that the benchmark never wraps an epoch; tokens are synthetic at the real size
        data = write_toy_dataset(tmp / "toy", episodes=max(8, args.batch_size * (args.steps + 1) // 3 + 1),
                                 size=32, cameras=("front", "side"), phase_frames=4)
        overrides += ["features.source=synthetic", "features.text_encoder=hash"]
    else:
        data = Path(args.data)
    cfg = load_config(None, overrides)
    run = tmp / "run"
    t0 = time.perf_counter()
    loop.train(cfg, data, run)
    setup_and_run = time.perf_counter() - t0
    with open(run / "logs" / "train.csv", newline="") as fh:
        import csv

        rows = list(csv.DictReader(fh))
    # triplets_per_s in the log is cumulative; recover per-step times from it
    cum_rate = [float(r["triplets_per_s"]) for r in rows]
    cum_time = [(i + 1) * args.batch_size / r for i, r in enumerate(cum_rate)]
    steady = (cum_time[-1] - cum_time[args.warmup - 1]) if args.warmup > 0 else cum_time[-1]
    n_steady = len(cum_time) - args.warmup
    step_s = steady / max(1, n_steady)
    tps = args.batch_size / step_s
    probe_ms = probe(args.amp)
    load = os.getloadavg()[0]
    steps_per_epoch = math.ceil(args.units / args.batch_size)
    total_steps = steps_per_epoch * args.epochs
    est = total_steps * step_s
    result = {
        "device": "cpu", "threads": torch.get_num_threads(), "amp": args.amp, "batch_size": args.batch_size,
        "seconds_per_step": step_s, "triplets_per_second": tps,
        "run_units": args.units, "epochs": args.epochs, "steps": total_steps,
        "estimated_wall_seconds": est, "estimated_wall_minutes": est / 60,
        "benchmark_seconds": setup_and_run, "data": str(data),
        # the probe (2-layer width-384 forward over 6 x 257 tokens) and the load average say whether
        # other jobs shared the cores; a loaded machine's figures are lower bounds, not to be rescaled
        "probe_ms": probe_ms, "load_average_1min": load,
    }
    print(f"ConditionNET default ({args.amp}, {result['threads']} thread(s), batch {args.batch_size}): "
          f"{step_s:.2f} s/step, {tps:.1f} triplets/s")
    print(f"full default run: {args.epochs} epochs x {steps_per_epoch} steps ({args.units} units) "
          f"= {total_steps} steps ≈ {est / 60:.1f} min of training (+ feature cache, validation)")
    print(f"probe {probe_ms:.1f} ms, 1-min load average {load:.1f}"
          + (" - other jobs shared the cores: these are lower bounds, rerun on an idle machine"
             if load > 1.5 * max(1, result["threads"]) else ""))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def probe(amp: str) -> float:
    """Median ms of the DESIGN §9 probe: 2-layer width-384 encoder forward over 6 x 257 tokens."""
    import statistics
    from contextlib import nullcontext

    import torch

    from conditionnet.models.conditionnet import ConditionNetConfig
    from conditionnet.models.conditionnet.modeling_conditionnet import Encoder

    enc = Encoder(ConditionNetConfig(dropout=0.0), 2).eval()
    x = torch.randn(6, 257, 384)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if amp == "bf16" else nullcontext()
    times = []
    with torch.no_grad(), ctx:
        for i in range(8):
            t = time.perf_counter()
            enc(x)
            if i >= 2:
                times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


if __name__ == "__main__":
    sys.exit(main())
