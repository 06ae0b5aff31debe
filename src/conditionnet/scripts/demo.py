"""`conditionnet demo`: the main job, end to end, with each stage timed."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="run the end-to-end demo and write a report")
    p.add_argument("--out", default="demo_out", help="output directory (default: demo_out)")
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stages: list[tuple[str, float]] = []

    t0 = time.perf_counter()
    from conditionnet.datasets.synthetic import make_synthetic_dataset
    from conditionnet.datasets.validate import validate_dataset

    data = make_synthetic_dataset(out / "synthetic", episodes=6, image_size=224) if not (
        out / "synthetic" / "dataset.json").exists() else out / "synthetic"
    errors = [p for p in validate_dataset(data) if p.severity == "error"]
    stages.append(("dataset", time.perf_counter() - t0))
    print(f"[demo] dataset {data}: {len(errors)} validation error(s)")
    for name, seconds in stages:
        print(f"[demo] stage {name}: {seconds:.1f} s")
    return 1 if errors else 0
