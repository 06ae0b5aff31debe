"""`conditionnet data {validate,info,split,import}`: inspect and prepare datasets."""

from __future__ import annotations

import argparse
from collections import Counter


def register(subparsers) -> None:
    parser = subparsers.add_parser("data", help="validate, summarise, split or import datasets")
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)

    p = sub.add_parser("validate", help="check every episode; report problems; exit 1 if any error")
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--no-frames", action="store_true", help="check metadata only (do not decode videos)")
    p.set_defaults(func=_validate)

    p = sub.add_parser("info", help="counts per action, success/failure and failure kind")
    p.add_argument("dir", help="dataset directory")
    p.set_defaults(func=_info)

    p = sub.add_parser("split", help="write a seeded, stratified train/val split (split.json)")
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-ratio", type=float, default=0.7)
    p.set_defaults(func=_split)

    try:
        from conditionnet.importers.cli import add_import_parser
    except ModuleNotFoundError as exc:
        if not (exc.name or "").startswith("conditionnet.importers"):
            raise
    else:
        add_import_parser(sub)


def _validate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from conditionnet.datasets.validate import validate_dataset

    problems = validate_dataset(
        args.dir,
        check_frames=not args.no_frames,
        progress=lambda ids: tqdm(ids, desc="validate", unit="episode", leave=False),
    )
    errors = [p for p in problems if p.severity == "error"]
    for p in problems:
        print(p)
    warnings = len(problems) - len(errors)
    print(f"{args.dir}: {len(errors)} error(s), {warnings} warning(s)")
    return 1 if errors else 0


def _info(args: argparse.Namespace) -> int:
    from conditionnet.datasets import Dataset

    ds = Dataset(args.dir)
    per_action: Counter = Counter()
    outcome: Counter = Counter()
    kinds: Counter = Counter()
    frames = 0
    for eid in ds.episode_ids:
        meta = ds.meta(eid)
        frames += meta.num_frames
        for seg in meta.segments:
            ok = "success" if not seg.anomalous else "failure"
            per_action[(seg.action, ok)] += 1
            outcome[ok] += 1
            kinds[seg.failure] += 1
    info = ds.info
    print(f"dataset {ds.root}  suite={info.suite}  fps={info.fps:g}  cameras={','.join(info.cameras)}  "
          f"image={info.image_size[0]}x{info.image_size[1]}  format v{info.version}")
    print(f"episodes: {len(ds)}  frames per camera: {frames}  segments: {sum(outcome.values())}")
    print(f"success: {outcome['success']}  failure: {outcome['failure']}")
    print("\n| action | success | failure |\n|---|---:|---:|")
    for action in sorted({a for a, _ in per_action}):
        print(f"| {action} | {per_action[(action, 'success')]} | {per_action[(action, 'failure')]} |")
    print("\n| failure kind | segments |\n|---|---:|")
    for kind, n in sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"| {kind} | {n} |")
    try:
        split = ds.split()
        print(f"\nsplit (seed {split.get('seed')}): train {len(split['train'])}, val {len(split['val'])}")
    except FileNotFoundError:
        print("\nsplit: none (run `conditionnet data split DIR`)")
    return 0


def _split(args: argparse.Namespace) -> int:
    from conditionnet.datasets import Dataset, make_split, write_split

    ds = Dataset(args.dir)
    if len(ds) == 0:
        from conditionnet.cli import CLIError

        raise CLIError(f"{args.dir}: no episodes to split")
    split = make_split(ds, seed=args.seed, train_ratio=args.train_ratio)
    path = write_split(ds.root, split)
    print(f"wrote {path}: train {len(split['train'])}, val {len(split['val'])} (seed {args.seed})")
    return 0
