"""`conditionnet info RUN_DIR | pretrained:NAME | DATASET_DIR`: what a run, a shipped model or a dataset is.

A run: config, parameter counts, progress, metrics. A shipped model: its model card (README.md), and a
warning when it was trained on another simulator version than the installed one. A dataset: header, counts.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "info",
        help="describe a training run, a shipped model (pretrained:NAME: its card) or a dataset",
        description="For a run directory: model, parameter counts (trainable, and per timestep with the "
        "frozen backbone), training progress and evaluation metrics. For a dataset: its header and counts.",
    )
    p.add_argument(
        "path", help="run directory, pretrained:NAME (a shipped model: prints its card), or dataset directory"
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def backbone_parameters() -> int:
    """ViT-S/14 parameter count from its architecture alone (no weights needed)."""
    import torch

    from conditionnet.encoders import VisionTransformer, ViTConfig

    with torch.device("meta"):
        model = VisionTransformer(ViTConfig())
    return sum(p.numel() for p in model.parameters())


def run_info(run_dir: Path) -> dict:
    from conditionnet.runs import latest_checkpoint, load_run

    run = load_run(run_dir)
    cfg = run.config
    trainable = sum(p.numel() for p in run.model.parameters() if p.requires_grad)
    summary_path = run_dir / "train_summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    backbone = summary.get("backbone_parameters") or backbone_parameters()
    latest = latest_checkpoint(run_dir)
    progress = None
    if latest is not None:
        progress = json.loads((latest / "state.json").read_text())
        progress = {k: progress[k] for k in ("epoch", "step_in_epoch", "global_step") if k in progress}
    info = {
        "run": str(run_dir),
        "model_type": cfg.model_type,
        "model": cfg.model.to_dict(),
        "parameters": {
            "trainable": trainable,
            "backbone_frozen": backbone,
            "per_timestep": trainable + backbone,  # the paper's ≈30M: what runs every frame, text encoder excluded
        },
        "finished": (run_dir / "model.safetensors").exists(),
        "progress": progress,
        "epochs": cfg.optim.epochs,
        "train_summary": summary,
        "text_encoder": cfg.features.text_encoder,
        "text_path": cfg.features.text_path,  # the encoder's folder or text adapter, "" for the installed one
        "text_weights": cfg.features.text_weights,
        "text_normaliser": cfg.features.text_normaliser,  # read in front of the encoder outside training, or ""
        "text_snap": cfg.features.text_snap,  # wordings given the embedding of the sentence they are read as
        "eval": {},
    }
    for name in ("eval", "eval-paraphrased"):
        path = run_dir / name / "metrics.json"
        if path.exists():
            m = json.loads(path.read_text())
            info["eval"][name] = {
                t: {k: m[t][k] for k in ("accuracy", "precision", "recall", "f1")}
                for t in ("anomaly_detection", "condition_learning")
            }
    return info


def shipped_model(name: str, as_json: bool) -> int:
    """Print a shipped model's card (or, with --json, its run info and metrics), warning when it is stale."""
    from conditionnet.pretrained import CARD, pretrained_dir, read_metrics, simulator_mismatch
    from conditionnet.sim.simulators import SIMULATOR_NAMES, simulator_version

    folder = pretrained_dir(name)
    suite = read_metrics(folder).get("trained_on", {}).get("suite", "bartending")
    installed = simulator_version(suite) if suite in SIMULATOR_NAMES else None
    stale = simulator_mismatch(folder, installed) if installed else None
    if as_json:
        info = run_info(folder) | {"card": read_metrics(folder), "simulator_installed": installed}
        print(json.dumps(info | {"warning": stale}, indent=2))
    else:
        print((folder / CARD).read_text(encoding="utf-8").rstrip())
        print(f"\n(files: {folder})")
    if stale:
        print(f"warning: {stale}", file=sys.stderr)
    return 0


def run(args) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.pretrained import PretrainedError, is_pretrained

    if is_pretrained(args.path):
        try:
            return shipped_model(args.path.split(":", 1)[1], args.json)
        except PretrainedError as exc:
            raise CLIError(str(exc)) from None
    path = Path(args.path)
    if (path / "config.yaml").exists():
        info = run_info(path)
        if args.json:
            print(json.dumps(info, indent=2))
            return 0
        m, p = info["model"], info["parameters"]
        variants = [
            k
            for k in ("use_state_transformer", "use_condition_transformer", "use_consistency_loss")
            if not m.get(k, True)
        ]
        print(
            f"run {info['run']}: {info['model_type']} width {m.get('width')} depth {m.get('state_depth')}+{m.get('condition_depth')}"
            + (f" (ablation: {', '.join(v.replace('use_', 'no ') for v in variants)})" if variants else "")
        )
        print(
            f"parameters: {p['trainable']:,} trainable; {p['backbone_frozen']:,} frozen backbone; "
            f"{p['per_timestep']:,} per timestep (≈{p['per_timestep'] / 1e6:.1f}M)"
        )
        s = info["train_summary"]
        state = "finished" if info["finished"] else f"in progress/stopped at {info['progress']}"
        print(
            f"training: {state}; {info['epochs']} epochs"
            + (f"; {s.get('triplets_per_second', 0):.1f} triplets/s" if s else "")
        )
        print(f"text encoder: {info['text_encoder']}" + (f" from {info['text_path']}" if info["text_path"] else ""))
        if info["text_normaliser"]:
            snapped = " (each wording snapped to the canonical sentence it is read as)" if info["text_snap"] else ""
            print(f"text normaliser: {info['text_normaliser']}{snapped}")
        for name, tasks in info["eval"].items():
            for task, v in tasks.items():
                print(f"{name} {task}: " + ", ".join(f"{k} {x:.3f}" for k, x in v.items()))
        return 0
    if (path / "dataset.json").exists():
        from conditionnet.datasets import Dataset

        ds = Dataset(path)
        segs = [s for _, _, s in ds.segments()]
        info = {
            "dataset": str(path),
            "suite": ds.info.suite,
            "episodes": len(ds),
            "segments": len(segs),
            "anomalous_segments": sum(s.anomalous for s in segs),
            "cameras": list(ds.info.cameras),
        }
        print(json.dumps(info, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in info.items()))
        return 0
    raise CLIError(f"{path}: neither a run (no config.yaml) nor a dataset (no dataset.json)")
