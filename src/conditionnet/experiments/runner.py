"""`conditionnet experiments`: every row of the paper's Tables I-III, per seed, resumable row by row.

    OUT/paraphrases/{train,heldout}.yaml   the seeded partition of the paraphrase bank
    OUT/runs/<row>/seed<k>/               one run: the trainer's files, then metrics.json last
    OUT/runs/<row>/status.json            "not run: <reason>" for rows that cannot run here
    OUT/features/                         frozen features shared by the seeds of a row (CLIP)
    OUT/results.json, tables.md, f1.png, latency.json

A run counts as done when its metrics.json exists (written atomically, after scoring); re-running
skips it. A triplet run interrupted during training resumes from its last checkpoint. Every row is
scored by the same code (`conditionnet.evaluation.scoring`): frame-level condition metrics over pre and
post frames, the 8-frame anomaly rule per (segment, camera), weighted averages.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from conditionnet.datasets import Dataset
from conditionnet.evaluation.scoring import UnitPrediction, predict_frame_model, score_units
from conditionnet.fileio import write_json_atomic
from conditionnet.precision import autocast, resolve_precision
from conditionnet.training.frame import FrameFeatures, FrameTrainConfig, TextTable, dataset_units, train_frame_model

from .config import METRICS, STATUS, ExperimentConfig, RowSpec, seeds_for
from .paraphrase_split import BankSplit, heldout_sentence, split_bank, write_bank

log = logging.getLogger(__name__)


class RowNotRun(Exception):
    """This row cannot run on this machine (missing weights); the message is shown in the tables."""


@dataclass
class ExperimentContext:
    """Everything the rows share: dataset, split, paraphrase partition, lazily loaded encoders."""

    data_dir: Path
    out_dir: Path
    cfg: ExperimentConfig
    text_encoder_override: object | None = None  # tests inject a tiny encoder
    ds: Dataset = field(init=False)
    split: dict = field(init=False)
    bank: BankSplit | None = field(init=False, default=None)
    train_bank_path: Path | None = field(init=False, default=None)
    _text_encoder: object | None = field(init=False, default=None)
    _token_source: object | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.ds = Dataset(self.data_dir)
        try:
            self.split = self.ds.split()
        except FileNotFoundError:
            from conditionnet.datasets import make_split

            self.split = make_split(self.ds, seed=0)
            log.warning("%s has no split.json; using a seeded 70/30 split (not written to the dataset)", self.data_dir)
        from conditionnet.text.paraphrases import load_paraphrase_bank

        bank = load_paraphrase_bank(self.cfg.paraphrase_bank or self.ds.info.suite)
        if bank is not None:
            self.bank = split_bank(bank, self.cfg.paraphrase_holdout, self.cfg.paraphrase_split_seed)
            self.train_bank_path = write_bank(self.bank.train, self.out_dir / "paraphrases" / "train.yaml")
            write_bank(self.bank.eval, self.out_dir / "paraphrases" / "heldout.yaml")

    # -- data -----------------------------------------------------------------------------------
    def units(self, part: str):
        return dataset_units(self.ds, self.split[part], self.cfg.cameras or None)

    @staticmethod
    def unit_key(unit) -> str:
        eid, i, _, _ = unit
        return f"{eid}/{i}"  # one paraphrase per segment, shared by its cameras (as `conditionnet evaluate`)

    def heldout_text(self, unit) -> str:
        """The unit's validation paraphrase, disjoint from training wordings (the same for every row)."""
        action = unit[3].action
        if self.bank is None:
            return action
        return heldout_sentence(self.bank.eval, action, self.unit_key(unit))

    def train_variants(
        self, actions: Sequence[str], paraphrase: bool, max_per_action: int = 256
    ) -> dict[str, list[str]]:
        rng = np.random.default_rng(0)
        if not paraphrase or self.bank is None:
            return {a: [a] for a in actions}
        return {a: self.bank.train.enumerate(a, max_per_action, rng) for a in actions}

    # -- encoders -------------------------------------------------------------------------------
    def feature_overrides(self) -> list[str]:
        """The experiment's feature settings as trainer overrides, so every row sees the same inputs."""
        c = self.cfg
        out = [
            f"features.source={c.features}",
            f"features.text_encoder={c.text_encoder}",
            f"features.image_dtype={c.image_dtype}",
        ]
        if c.text_path:
            out.append(f"features.text_path={c.text_path}")
        if c.image_weights:
            out.append(f"features.image_weights={c.image_weights}")
        if c.cameras:
            out.append(f"data.cameras=[{','.join(c.cameras)}]")
        return out

    def train_config(self, overrides: Sequence[str]):
        """The trainer's config for a row: experiment train_config, feature settings, shared and
        per-model overrides, then the row's own (a row's `model_type=` selects that model's config)."""
        from conditionnet.runs.config import load_config, override_value

        model_type = str(override_value(overrides, "model_type", "conditionnet"))
        per_model = list(self.cfg.model_overrides.get(model_type, []))
        return load_config(
            self.cfg.train_config or None,
            [*self.feature_overrides(), *self.cfg.train_overrides, *per_model, *overrides],
        )

    def text_encoder(self):
        if self.text_encoder_override is not None:
            return self.text_encoder_override
        if self._text_encoder is None:
            from conditionnet.features.loading import load_text_encoder_for

            self._text_encoder = load_text_encoder_for(self.train_config([]), training=True)
        return self._text_encoder

    def token_source(self):
        if self._token_source is None:
            from conditionnet.features.loading import open_token_source

            self._token_source = open_token_source(self.train_config([]), self.data_dir, self.ds)
        return self._token_source


# ---- per-kind executors: (ctx, row, seed, run_dir) -> {"canonical": scores, "paraphrased": scores | None, ...}


def _score_both(
    ctx: ExperimentContext, row: RowSpec, predict: Callable[[list, Callable | None], list[UnitPrediction]]
) -> dict:
    units = ctx.units("val")
    out = {"canonical": score_units(predict(units, None), ctx.cfg.window)}
    out["paraphrased"] = score_units(predict(units, ctx.heldout_text), ctx.cfg.window) if row.paraphrased_eval else None
    return out


@torch.inference_mode()
def predict_triplet_model(model, units, source, encode_text, text_for=None, amp: str = "auto") -> list[UnitPrediction]:
    """`model.predict_frames(tokens, text)` on every labelled frame of each unit (the registry interface)."""
    precision = resolve_precision(amp, "cpu")
    out = []
    for unit in units:
        eid, i, cam, seg = unit
        frames = sorted(seg.frame_labels())
        tokens = torch.stack([torch.as_tensor(source.tokens(eid, cam, f)) for f in frames]).float()
        text = encode_text([text_for(unit) if text_for else seg.action]).float()
        with autocast(precision):
            logits = model.predict_frames(tokens, text)[:, 0]
        out.append(UnitPrediction(eid, i, cam, seg, dict(zip(frames, logits.float().argmax(-1).tolist()))))
    return out


def run_triplet(ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path) -> dict:
    from conditionnet.training.loop import train

    overrides = [*row.overrides, f"seed={seed}"]
    if row.paraphrase and ctx.train_bank_path is not None:
        overrides.append(f"data.paraphrase_bank={ctx.train_bank_path}")
    cfg = ctx.train_config(overrides)
    if not (run_dir / "model.safetensors").exists():
        resume = (run_dir / "config.yaml").exists()
        # The row's scoring below reads the same token source (one feature cache for every row).
        train(
            cfg,
            ctx.data_dir,
            run_dir,
            resume=resume,
            token_source=ctx.token_source(),
            text_encoder=ctx.text_encoder_override,
        )
    from conditionnet.evaluation import evaluate_run
    from conditionnet.runs import load_run

    run = load_run(run_dir)
    txt = ctx.text_encoder()
    source = ctx.token_source()
    # Canonical text: exactly `conditionnet evaluate RUN` (its report, confusion matrices, timelines
    # land in RUN/eval). Held-out paraphrases: the same scoring on the runner's disjoint wordings.
    official = evaluate_run(
        run_dir,
        ctx.data_dir,
        text="canonical",
        token_source=source,
        text_encoder=txt,
        progress=False,
        timelines=ctx.cfg.eval_timelines,
    )
    scores = {"canonical": {"anomaly": official["anomaly_detection"], "condition": official["condition_learning"]}}
    if row.paraphrased_eval:
        preds = predict_triplet_model(run.model, ctx.units("val"), source, txt.encode, ctx.heldout_text)
        scores["paraphrased"] = score_units(preds, ctx.cfg.window)
    else:
        scores["paraphrased"] = None
    scores["parameters"] = run.model.num_parameters() if hasattr(run.model, "num_parameters") else None
    return scores


def _frame_row(
    ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path, model, features: FrameFeatures, encode_text
) -> dict:
    s = ctx.cfg.frame
    train_units, val_units = ctx.units("train"), ctx.units("val")
    actions = sorted({u[3].action for u in train_units + val_units})
    variants = ctx.train_variants(actions, row.paraphrase)
    sentences = [*actions, *(v for vs in variants.values() for v in vs)]
    if row.paraphrased_eval:
        sentences += [ctx.heldout_text(u) for u in val_units]
    texts = TextTable(encode_text, sentences)
    tcfg = FrameTrainConfig(
        epochs=s.epochs,
        batch_segments=s.batch_segments,
        lr=s.lr,
        weight_decay=s.weight_decay,
        max_steps=s.max_steps or None,
        seed=seed,
    )
    history = train_frame_model(model, train_units, features, texts, variants, tcfg)
    from conditionnet.training.checkpoints import save_safetensors_atomic

    save_safetensors_atomic(
        model.state_dict(),
        run_dir / "model.safetensors",
        {"model_type": model.config.model_type, "config": json.dumps(model.config.to_dict())},
    )
    write_json_atomic(run_dir / "train_log.json", {"config": tcfg.to_dict(), "history": history[-50:]})
    scores = _score_both(ctx, row, lambda units, tf: predict_frame_model(model, units, features, texts, tf))
    scores["parameters"] = model.num_parameters()
    return scores


def run_dino_frame(ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path) -> dict:
    from conditionnet.models.dino_mlp import DinoMLP, DinoMLPConfig

    source = ctx.token_source()
    units = ctx.units("train") + ctx.units("val")
    keys = sorted({(u[0], u[2], f) for u in units for f in u[3].frame_labels()})
    feats = torch.stack([torch.as_tensor(source.tokens(e, c, f))[0] for e, c, f in keys]).float()
    features = FrameFeatures({k: i for i, k in enumerate(keys)}, feats, {"name": "dinov2_cls"})
    txt = ctx.text_encoder()
    s = ctx.cfg.frame
    torch.manual_seed(seed)
    model = DinoMLP(
        DinoMLPConfig(token_dim=features.dim, text_dim=txt.dim, hidden=s.hidden, depth=s.depth, dropout=s.dropout)
    )
    return _frame_row(ctx, row, seed, run_dir, model, features, txt.encode)


def run_clip_mlp(ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path) -> dict:
    from conditionnet.encoders.clip import ClipFeatures, find_clip
    from conditionnet.models.clip_mlp import ClipMLP, ClipMLPConfig

    path, reason = find_clip(ctx.cfg.clip_path or None)
    if path is None:
        raise RowNotRun(reason)
    clip = ClipFeatures(path)
    units = ctx.units("train") + ctx.units("val")
    digest = "".join(c if c.isalnum() else "_" for c in str(path.resolve()))[-60:]
    features = FrameFeatures.build(
        ctx.ds,
        units,
        clip.encode_images,
        name=f"clip:{path.resolve()}",
        cache=ctx.out_dir / "features" / f"clip_{digest}.safetensors",
    )
    s = ctx.cfg.frame
    torch.manual_seed(seed)
    model = ClipMLP(
        ClipMLPConfig(image_dim=clip.dim, text_dim=clip.dim, hidden=s.hidden, depth=s.depth, dropout=s.dropout)
    )
    return _frame_row(ctx, row, seed, run_dir, model, features, clip.encode_text)


def run_fino_net(ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path) -> dict:
    import random

    from conditionnet.evaluation.scoring import predict_fino_net
    from conditionnet.models.fino_net import FinoNet, FinoNetConfig
    from conditionnet.training.checkpoints import save_safetensors_atomic
    from conditionnet.training.fino_net import FinoTrainConfig, load_windows, train_fino_net

    f = ctx.cfg.fino
    mcfg = FinoNetConfig(
        image_size=f.image_size,
        filters=tuple(f.filters),
        head_hidden=f.head_hidden,
        dropout=f.dropout,
        num_frames=f.num_frames,
    )
    tcfg = FinoTrainConfig(epochs=f.epochs, batch_size=f.batch_size, lr=f.lr, max_steps=f.max_steps or None, seed=seed)
    cams = ctx.cfg.cameras or None
    # Training windows take one random position per bin (the authors sample frames randomly inside
    # the segment's thirds); validation windows are the bin centres, identical for every seed.
    train_w = load_windows(ctx.ds, ctx.split["train"], mcfg, cams, rng=random.Random(seed))
    val_w = load_windows(ctx.ds, ctx.split["val"], mcfg, cams)
    val_keys = {(u[0], u[1], u[2]) for u in ctx.units("val")}
    val_w = [w for w in val_w if (w.episode_id, w.segment_index, w.camera) in val_keys]  # same units as every row
    torch.manual_seed(seed)
    model = FinoNet(mcfg)
    history = train_fino_net(model, train_w, tcfg)
    save_safetensors_atomic(
        model.state_dict(),
        run_dir / "model.safetensors",
        {"model_type": "fino_net", "config": json.dumps(mcfg.to_dict())},
    )
    write_json_atomic(run_dir / "train_log.json", {"config": tcfg.to_dict(), "history": history[-50:]})
    canonical = score_units(predict_fino_net(model, val_w, tcfg), ctx.cfg.window, condition=False)
    # Not conditioned on text, so paraphrased validation text cannot change its verdicts.
    return {
        "canonical": canonical,
        "paraphrased": canonical if row.paraphrased_eval else None,
        "parameters": model.num_parameters(),
    }


def run_tp_vqa(ctx: ExperimentContext, row: RowSpec, seed: int, run_dir: Path) -> dict:
    from conditionnet.encoders.vqa import find_vqa
    from conditionnet.evaluation.scoring import predict_tp_vqa
    from conditionnet.models.tp_vqa import VQAAnswerer, ground

    path, reason = find_vqa(ctx.cfg.vqa_path or None)
    if path is None:
        raise RowNotRun(reason)
    units = ctx.units("val")
    unknown = sorted({u[3].action for u in units if _no_skill(ground, u[3].action)})
    if unknown:
        raise RowNotRun(f"no TP-VQA skill template for action(s) {', '.join(unknown)} (add them to tp_vqa.SKILLS)")
    answerer = VQAAnswerer(path)
    canonical = score_units(predict_tp_vqa(ctx.ds, units, answerer), ctx.cfg.window)
    return {
        "canonical": canonical,
        "paraphrased": None,
        "parameters": answerer.num_parameters(),
        "vqa_model": str(path),
    }


def _no_skill(ground, action: str) -> bool:
    try:
        ground(action)
        return False
    except ValueError:
        return True


EXECUTORS: dict[str, Callable[[ExperimentContext, RowSpec, int, Path], dict]] = {
    "triplet": run_triplet,
    "dino_frame": run_dino_frame,
    "clip_mlp": run_clip_mlp,
    "fino_net": run_fino_net,
    "tp_vqa": run_tp_vqa,
}


# ---- the loop --------------------------------------------------------------------------------------


def run_experiments(
    data_dir: str | Path,
    out_dir: str | Path,
    cfg: ExperimentConfig,
    only: Sequence[str] | None = None,
    text_encoder=None,
    executors: dict | None = None,
) -> dict:
    """Run (or resume) every row x seed, then write results.json, tables.md, the plot and the latency table."""
    from tqdm.auto import tqdm

    from .tables import collect_results, write_outputs

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "experiment_config.json", {"data": str(data_dir), **cfg.to_dict()})
    ctx = ExperimentContext(Path(data_dir), out_dir, cfg, text_encoder_override=text_encoder)
    executors = {**EXECUTORS, **(executors or {})}
    rows = [r for r in cfg.rows if not only or r.name in only]
    if only:
        missing = sorted(set(only) - {r.name for r in cfg.rows})
        if missing:
            raise ValueError(
                f"--rows: unknown row(s) {', '.join(missing)}; rows: {', '.join(r.name for r in cfg.rows)}"
            )
    # Seed-major: every row gets its first seed before any row gets its second, so a run cut short
    # (or a --tables-only pass in between) already covers every row.
    jobs = sorted(((r, s) for r in rows for s in seeds_for(r, cfg.seeds)), key=lambda job: job[1])
    bar = tqdm(jobs, desc="experiments", unit="run")
    not_run: set[str] = set()
    for row, seed in bar:
        bar.set_postfix_str(f"{row.name} seed {seed}")
        row_dir = out_dir / "runs" / row.name
        run_dir = row_dir / f"seed{seed}"
        if (run_dir / METRICS).exists() or row.name in not_run:
            continue
        run_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        try:
            scores = executors[row.kind](ctx, row, seed, run_dir)
        except RowNotRun as exc:
            # Re-checked on every invocation (weights may have been installed since), once per row.
            log.warning("row %s not run: %s", row.name, exc)
            write_json_atomic(row_dir / STATUS, {"status": "not_run", "reason": str(exc)})
            not_run.add(row.name)
            if not any(run_dir.iterdir()):
                run_dir.rmdir()
            continue
        except Exception as exc:  # noqa: BLE001 - one broken row must not stop a night-long run
            import traceback

            log.error("row %s seed %d failed: %s (traceback in %s)", row.name, seed, exc, row_dir / "error.log")
            (row_dir / "error.log").write_text(traceback.format_exc(), encoding="utf-8")
            write_json_atomic(row_dir / STATUS, {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"})
            not_run.add(row.name)
            continue
        (row_dir / STATUS).unlink(missing_ok=True)
        write_json_atomic(
            run_dir / METRICS,
            {
                "row": row.name,
                "label": row.label,
                "kind": row.kind,
                "seed": seed,
                "overrides": row.overrides,
                "wall_seconds": round(time.perf_counter() - t0, 2),
                **scores,
            },
        )
    results = collect_results(out_dir, cfg)
    latency = None
    if cfg.latency.enabled:
        from .latency import measure_latency

        latency = measure_latency(out_dir, cfg, rows=rows, ctx=ctx)
    write_outputs(out_dir, results, latency, cfg, data_dir=str(data_dir))
    return results
