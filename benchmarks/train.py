"""Training throughput (triplets/s) of the default ConditionNET on this CPU, and the implied wall time.

    .venv/bin/python benchmarks/train.py                    # default model, synthetic 257 x 384 tokens
    .venv/bin/python benchmarks/train.py --data DIR          # a real dataset with its feature cache
    .venv/bin/python benchmarks/train.py --threads 1 --steps 20 --precisions fp32

It trains `--steps` steps of the default config (width 384, depth 2 + 2, batch 32) once per variant and
reports each steady-state rate (the first steps, which include warm-up, are excluded), then the wall time of
a full default run: 40 epochs over `--units` (segment, camera) units (paper preset: ~380 training segments x
2 cameras). Variants, timed one after the other in the same process:
- per precision (`--precisions`, default fp32 and bf16; bf16 only where the CPU has native bf16 unless
  asked for by name, since emulated bf16 is ~7x slower and the policy never picks it there);
- `before` vs `after` for the exact training-step wins (`--compare`, on by default): `before` is the
  default implementation's optimiser (`optim.fused=false`), `after` today's defaults.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

# the exact wins measured by --compare: (name, overrides that turn them off)
BEFORE = ("before (AdamW for-loop)", ["optim.fused=false"])


def _steady_step_seconds(run: Path, batch_size: int, warmup: int) -> float:
    with open(run / "logs" / "train.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # triplets_per_s in the log is cumulative; recover per-step times from it
    cum_time = [(i + 1) * batch_size / float(r["triplets_per_s"]) for i, r in enumerate(rows)]
    steady = (cum_time[-1] - cum_time[warmup - 1]) if warmup > 0 else cum_time[-1]
    return steady / max(1, len(cum_time) - warmup)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--data", default=None, help="dataset with a feature cache (default: generated toy + synthetic tokens)"
    )
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=2, help="steps excluded from the rate")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: one per physical core)")
    ap.add_argument(
        "--precisions",
        nargs="+",
        default=None,
        choices=("fp32", "bf16"),
        help="training precisions to time (default: fp32, and bf16 where native)",
    )
    ap.add_argument("--no-compare", action="store_true", help="skip the before/after comparison")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--units", type=int, default=760, help="training units of the run to extrapolate to")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("overrides", nargs="*", help="extra config overrides (key=value)")
    args = ap.parse_args(argv)

    from conditionnet.hardware import configure_openmp

    configure_openmp()
    import torch

    from conditionnet.hardware import configure_threads, cpu_info
    from conditionnet.precision import choose_precision
    from conditionnet.runs.config import load_config
    from conditionnet.testing import write_toy_dataset
    from conditionnet.training import loop

    threads = configure_threads(args.threads)
    cpu = cpu_info()
    auto = choose_precision("auto", "cpu", purpose="training", cpu=cpu)
    precisions = args.precisions or (["fp32", "bf16"] if cpu.native_bf16 else ["fp32"])
    tmp = Path(tempfile.mkdtemp(prefix="cn-bench-"))
    common = [
        f"data.batch_size={args.batch_size}",
        "progress=false",
        "data.val_triplets=0",
        "log_every_steps=1",
        f"stop_after_steps={args.steps}",
        "checkpoint_every_steps=100000",
        f"num_threads={threads}",
    ]
    if args.data is None:
        # enough units that the benchmark never wraps an epoch; tokens are synthetic at the real size
        data = write_toy_dataset(
            tmp / "toy",
            episodes=max(8, args.batch_size * (args.steps + 1) // 3 + 1),
            size=32,
            cameras=("front", "side"),
            phase_frames=4,
        )
        common += ["features.source=synthetic", "features.text_encoder=hash"]
    else:
        data = Path(args.data)
    variants = [(f"after ({p})", [f"amp={p}"]) for p in precisions]
    if not args.no_compare:
        variants.insert(0, (f"{BEFORE[0][:-1]}, {auto.precision})", [f"amp={auto.precision}", *BEFORE[1]]))

    results = []
    for i, (name, extra) in enumerate(variants):
        cfg = load_config(None, [*common, *extra, *args.overrides])
        run = tmp / f"run{i}"
        t0 = time.perf_counter()
        loop.train(cfg, data, run)
        step_s = _steady_step_seconds(run, args.batch_size, args.warmup)
        results.append(
            {
                "variant": name,
                "overrides": extra,
                "seconds_per_step": step_s,
                "triplets_per_second": args.batch_size / step_s,
                "benchmark_seconds": time.perf_counter() - t0,
            }
        )
    steps_per_epoch = math.ceil(args.units / args.batch_size)
    total_steps = steps_per_epoch * args.epochs
    for r in results:
        r["estimated_wall_minutes"] = total_steps * r["seconds_per_step"] / 60
    load = os.getloadavg()[0]
    probes = {p: probe(p) for p in precisions}
    out = {
        "cpu": cpu.to_dict(),
        "machine": cpu.describe(),
        "policy": auto.to_dict(),
        "threads": threads,
        "batch_size": args.batch_size,
        "run_units": args.units,
        "epochs": args.epochs,
        "steps": total_steps,
        "variants": results,
        "data": str(data),
        # the probe (2-layer width-384 forward over 6 x 257 tokens) and the load average say whether
        # other jobs shared the cores; a loaded machine's figures are lower bounds, not to be rescaled
        "probe_ms": probes,
        "load_average_1min": load,
    }
    print(f"machine: {cpu.describe()}; torch {torch.__version__}, {threads} thread(s)")
    print(f"policy: auto -> {auto.precision} ({auto.reason})")
    print(
        f"full default run: {args.epochs} epochs x {steps_per_epoch} steps ({args.units} units) = {total_steps} steps"
    )
    print(f"{'variant':36s} {'s/step':>7s} {'triplets/s':>11s} {'run (min)':>10s}")
    for r in results:
        print(
            f"{r['variant']:36s} {r['seconds_per_step']:7.2f} {r['triplets_per_second']:11.1f} "
            f"{r['estimated_wall_minutes']:10.1f}"
        )
    if not args.no_compare and len(results) > 1:
        before = results[0]
        after = next(r for r in results[1:] if r["overrides"][0] == f"amp={auto.precision}")
        out["speedup"] = before["seconds_per_step"] / after["seconds_per_step"]
        print(f"after / before: {out['speedup']:.2f}x triplets/s ({auto.precision})")
    print(
        f"probe {', '.join(f'{p} {v:.1f} ms' for p, v in probes.items())}; 1-min load average {load:.1f}"
        + (
            " - other jobs shared the cores: these are lower bounds, rerun on an idle machine"
            if load > 1.5 * max(1, threads)
            else ""
        )
    )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def probe(precision: str) -> float:
    """Median ms of a fixed probe: a 2-layer width-384 encoder forward over 6 x 257 tokens."""
    import torch

    from conditionnet.models.conditionnet import ConditionNetConfig
    from conditionnet.models.conditionnet.modeling_conditionnet import Encoder
    from conditionnet.precision import autocast

    enc = Encoder(ConditionNetConfig(dropout=0.0), 2).eval()
    x = torch.randn(6, 257, 384)
    times = []
    with torch.no_grad(), autocast(precision):
        for i in range(8):
            t = time.perf_counter()
            enc(x)
            if i >= 2:
                times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


if __name__ == "__main__":
    sys.exit(main())
