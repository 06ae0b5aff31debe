"""Size and speed of every row on this CPU: parameters per timestep and ms per monitoring step.

A monitoring step is one camera frame checked against all task actions (`latency.actions`, 6 by default):
the frozen backbone runs once, then the row's per-frame modules for every action; text embeddings are
computed once per task and are not part of a step (nor of the parameter count, as in the paper).
bf16 is timed only where this CPU computes it natively (elsewhere it is emulated and never chosen by the
precision policy, so its time says nothing a user would see). Speed depends on the architecture, not on the weights, so models are built with random weights of the
real shapes (DINOv2 ViT-S/14, CLIP ViT-B/32, ViLT-B/32); no weights are needed to measure a row.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from conditionnet.hardware import configure_threads, cpu_info
from conditionnet.precision import autocast

from .config import ExperimentConfig, RowSpec


def _timings(step: Callable[[], object], runs: int, warmup: int, precision: str) -> dict:
    times = []
    with torch.inference_mode(), autocast(precision):
        for i in range(warmup + runs):
            t0 = time.perf_counter()
            step()
            if i >= warmup:
                times.append((time.perf_counter() - t0) * 1000.0)
    a = np.asarray(times)
    return {
        "median": float(np.median(a)),
        "p10": float(np.percentile(a, 10)),
        "p90": float(np.percentile(a, 90)),
        "mean": float(a.mean()),
        "std": float(a.std()),
    }


def _params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _backbone(tiny: bool, image_size: int):
    from conditionnet.encoders.vit import VisionTransformer, ViTConfig

    cfg = (
        ViTConfig(dim=32, depth=1, num_heads=2, pos_grid=4, image_size=56) if tiny else ViTConfig(image_size=image_size)
    )
    return VisionTransformer(cfg).eval(), cfg


def _triplet_step(row: RowSpec, s, actions: int):
    from dataclasses import asdict

    from conditionnet.models import build_model
    from conditionnet.runs.config import load_config

    backbone, vcfg = _backbone(s.tiny, s.image_size)
    model = load_config(None, row.overrides).model  # the row's model config: its class and model.* fields
    config_cls = type(model)
    given = {o.partition("=")[0].strip() for o in row.overrides}
    fields = {k: v for k, v in asdict(model).items() if f"model.{k}" in given}
    base = {"token_dim": vcfg.dim}
    if "num_patches" in {f for f in config_cls.__dataclass_fields__}:
        base["num_patches"] = vcfg.grid**2
    if "num_tokens" in {f for f in config_cls.__dataclass_fields__}:
        base["num_tokens"] = vcfg.num_tokens
    if s.tiny and "width" in config_cls.__dataclass_fields__:
        base.update(width=32, num_heads=2, head_hidden=32)
    model = build_model(config_cls(**{**base, **fields})).eval()
    text = torch.randn(actions, model.config.text_dim)
    x = torch.randn(1, 3, vcfg.image_size, vcfg.image_size)

    def step():
        return model.predict_frames(backbone(x), text)

    return step, _params(backbone) + _params(model), _params(backbone), ""


def _dino_frame_step(row: RowSpec, s, actions: int):
    from conditionnet.models.dino_mlp import DinoMLP, DinoMLPConfig

    backbone, vcfg = _backbone(s.tiny, s.image_size)
    model = DinoMLP(DinoMLPConfig(token_dim=vcfg.dim, num_tokens=vcfg.num_tokens)).eval()
    text = torch.randn(actions, model.config.text_dim)
    x = torch.randn(1, 3, vcfg.image_size, vcfg.image_size)
    return (lambda: model.predict_frames(backbone(x), text)), _params(backbone) + _params(model), _params(backbone), ""


def _clip_step(row: RowSpec, s, actions: int):
    from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

    from conditionnet.models.clip_mlp import ClipMLP, ClipMLPConfig

    vc = (
        CLIPVisionConfig(
            hidden_size=32,
            intermediate_size=64,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=32,
            patch_size=8,
            projection_dim=16,
        )
        if s.tiny
        else CLIPVisionConfig(projection_dim=512)
    )
    vision = CLIPVisionModelWithProjection(vc).eval()
    mlp = ClipMLP(ClipMLPConfig(image_dim=vc.projection_dim, text_dim=vc.projection_dim)).eval()
    text = torch.randn(actions, vc.projection_dim)
    x = torch.randn(1, 3, vc.image_size, vc.image_size)

    def step():
        emb = vision(pixel_values=x).image_embeds
        return mlp.classify(torch.nn.functional.normalize(emb, dim=-1), text)

    return step, _params(vision) + _params(mlp), _params(vision), "CLIP ViT-B/32 vision tower"


def _fino_step(row: RowSpec, s, actions: int, cfg: ExperimentConfig, paper: bool = False):
    from conditionnet.models.fino_net import FinoNet, FinoNetConfig

    f = cfg.fino
    if paper:
        mcfg = FinoNetConfig()
    elif s.tiny:
        mcfg = FinoNetConfig(image_size=40, filters=(4, 8, 8), head_hidden=16, num_frames=f.num_frames)
    else:
        mcfg = FinoNetConfig(
            image_size=f.image_size, filters=tuple(f.filters), head_hidden=f.head_hidden, num_frames=f.num_frames
        )
    model = FinoNet(mcfg).eval()
    x = torch.randn(1, mcfg.num_frames, 3, mcfg.image_size, mcfg.image_size)
    note = (
        f"one {mcfg.num_frames}-frame window at {mcfg.image_size} px, filters {list(mcfg.filters)}; "
        "not action-conditioned (1 pass for all actions)"
    )
    return (lambda: model(x)), _params(model), 0, note


def _vqa_step(row: RowSpec, s, actions: int):
    from transformers import ViltConfig, ViltForQuestionAnswering

    from conditionnet.models.tp_vqa import ground
    from conditionnet.suites import load_suite

    task = list(load_suite(s.suite).task)
    questions = sum(len(p) + len(e) for p, e in (ground(a) for a in (task * 2)[:actions]))
    vc = (
        ViltConfig(
            hidden_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            intermediate_size=64,
            image_size=32,
            patch_size=8,
            num_labels=3,
        )
        if s.tiny
        else ViltConfig(num_labels=3129)
    )
    model = ViltForQuestionAnswering(vc).eval()
    side = 32 if s.tiny else 384
    ids = torch.randint(5, vc.vocab_size, (questions, 12))
    pixels = torch.randn(questions, 3, side, side)
    mask = torch.ones(questions, side, side, dtype=torch.long)

    def step():
        return model(input_ids=ids, attention_mask=torch.ones_like(ids), pixel_values=pixels, pixel_mask=mask).logits

    return step, _params(model), 0, f"ViLT-B/32 at {side} px, {questions} questions (one per predicate) per step"


def _signature(cfg: ExperimentConfig, rows: list[RowSpec]) -> str:
    data = {
        "latency": cfg.latency.__dict__,
        "fino": cfg.fino.__dict__,
        "rows": [(r.name, r.kind, r.overrides) for r in rows],
        "threads": torch.get_num_threads(),
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def measure_latency(out_dir: Path, cfg: ExperimentConfig, rows: list[RowSpec] | None = None, ctx=None) -> dict:
    """Measure every row once (reused from latency.json while the settings are unchanged)."""
    s = cfg.latency
    rows = list(rows if rows is not None else cfg.rows)
    path = Path(out_dir) / "latency.json"
    configure_threads(s.threads)
    sig = _signature(cfg, rows)
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if old.get("signature") == sig:
            return old
    cpu = cpu_info()
    torch.manual_seed(0)
    items = []
    plan = []
    seen: dict[tuple, int] = {}
    for row in rows:
        # Rows that differ only in training (w/o L_consistency, no paraphrases) share an architecture.
        arch = (
            row.kind,
            tuple(
                sorted(
                    o for o in row.overrides if o.startswith("model") and not o.startswith("model.use_consistency_loss")
                )
            ),
        )
        if arch in seen:
            plan[seen[arch]] = (plan[seen[arch]][0] + f" = {row.label}",) + plan[seen[arch]][1:]
            continue
        seen[arch] = len(plan)
        if row.kind == "triplet":
            plan.append((row.label, lambda r=row: _triplet_step(r, s, s.actions), s.runs))
        elif row.kind == "dino_frame":
            plan.append((row.label, lambda r=row: _dino_frame_step(r, s, s.actions), s.runs))
        elif row.kind == "clip_mlp":
            plan.append((row.label, lambda r=row: _clip_step(r, s, s.actions), s.runs))
        elif row.kind == "fino_net":
            plan.append((row.label, lambda r=row: _fino_step(r, s, s.actions, cfg), max(3, s.runs // 4)))
            if not s.tiny:
                plan.append(
                    (f"{row.label} (authors' size)", lambda r=row: _fino_step(r, s, s.actions, cfg, paper=True), -3)
                )
        elif row.kind == "tp_vqa":
            plan.append((row.label, lambda r=row: _vqa_step(r, s, s.actions), -3))
    for label, build, runs in plan:
        # Negative run counts mark steps of seconds (ViLT on 19 questions, FINO-Net at 224 px): one warm-up.
        warmup = s.warmup if runs > 0 else min(1, s.warmup)
        runs = abs(runs)
        try:
            step, n_params, n_backbone, note = build()
            item = {
                "label": label,
                "parameters": int(n_params),
                "backbone_parameters": int(n_backbone),
                "note": note,
                "runs": runs,
                "fp32": _timings(step, runs, warmup, "fp32"),
                "bf16": _timings(step, runs, warmup, "bf16") if cpu.native_bf16 else None,
            }
        except Exception as exc:  # noqa: BLE001 - one row's failure must not lose the others
            item = {"label": label, "error": f"{type(exc).__name__}: {exc}"}
        items.append(item)
    out = {
        "signature": sig,
        "actions": s.actions,
        "runs": s.runs,
        "threads": torch.get_num_threads(),
        "cpu": cpu.describe(),
        "cpu_info": cpu.to_dict(),
        "tiny": s.tiny,
        "rows": items,
    }
    from conditionnet.fileio import write_json_atomic

    write_json_atomic(path, out)
    return out
