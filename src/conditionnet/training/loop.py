"""The training loop: `train(cfg, data_dir, run_dir)`; resumable, optionally data-parallel.

Run directory:
    config.yaml            the full typed config (model section included)
    split.json             the episode split used (copied from the dataset, or made here)
    model.safetensors      final weights (metadata: model_type, config JSON)
    checkpoints/           atomic resumable checkpoints (see checkpoints.py)
    logs/train.csv         per-step losses, lr, throughput; logs/val.csv per-epoch validation triplets
    logs/train.log         the text log
    train_summary.json     parameter counts, steps, wall time, triplets/s

Data-parallel: started by `torchrun` or `accelerate launch` (they set RANK / WORLD_SIZE / MASTER_ADDR),
each process trains on its own shard of every epoch through DistributedDataParallel (gloo on CPU);
rank 0 writes the run directory. `data.batch_size` is per process.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from conditionnet.datasets import Dataset, make_split
from conditionnet.features.loading import load_text_encoder_for, open_token_source
from conditionnet.fileio import write_json_atomic
from conditionnet.hardware import configure_threads, cpu_info
from conditionnet.models.losses import condition_loss
from conditionnet.precision import autocast, choose_precision
from conditionnet.runs import latest_checkpoint
from conditionnet.runs.config import TrainConfig, config_from_dict, config_to_dict, save_config

from . import checkpoints as ckpt
from .data import (
    TextTable,
    TripletSampler,
    collate,
    jitter_text,
    load_relations,
    make_units,
    repeat_failures,
)
from .losses import loss_weights_from_first_batch

log = logging.getLogger(__name__)

#: Keys that may differ when resuming (they change how the run is observed, not what it computes).
RUNTIME_KEYS = (
    "stop_after_steps",
    "progress",
    "num_threads",
    "log_every_steps",
    "checkpoint_every_steps",
    "keep_checkpoints",
)


class TrainingError(RuntimeError):
    """A run cannot start or continue; the message says why and what to do."""


@dataclass
class TrainResult:
    run_dir: Path
    global_step: int
    total_steps: int
    epochs_completed: int
    finished: bool
    triplets_per_second: float
    wall_seconds: float


# ---- helpers -------------------------------------------------------------------------------------


def lr_at(step: int, total_steps: int, warmup_steps: int, peak: float, min_ratio: float) -> float:
    """Linear warm-up to `peak`, then cosine annealing to `peak * min_ratio` at `total_steps`."""
    if warmup_steps > 0 and step < warmup_steps:
        return peak * (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
    progress = min(1.0, max(0.0, progress))
    return peak * (min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    """Decay matrices only: biases, norms, the cls token and the temperature are left alone (CLIP/nanoGPT)."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        (decay if p.dim() >= 2 and "cls_token" not in name else no_decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="gloo")
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _episodes_split(ds: Dataset, cfg: TrainConfig, run_dir: Path, resume: bool) -> dict:
    saved = run_dir / "split.json"
    if resume and saved.exists():
        return json.loads(saved.read_text())
    try:
        split = ds.split()
        split = {**split, "source": str(ds.root / "split.json")}
    except FileNotFoundError:
        split = {**make_split(ds, seed=cfg.data.split_seed), "source": "made by conditionnet train"}
        log.warning("%s has no split.json; using a seeded stratified split (seed %d)", ds.root, cfg.data.split_seed)
    known = set(ds.episode_ids)
    for part in ("train", "val"):
        missing = [e for e in split[part] if e not in known]
        if missing:
            raise TrainingError(f"split lists {len(missing)} {part} episode(s) not in {ds.root} (e.g. {missing[0]})")
    return split


class _CsvLog:
    """Append-only CSV; on resume, rows past the checkpoint's step are dropped so the log has no duplicates."""

    def __init__(self, path: Path, fields: list[str], truncate_after_step: int | None = None):
        self.path, self.fields = path, fields
        path.parent.mkdir(parents=True, exist_ok=True)
        if truncate_after_step is not None and path.exists():
            with open(path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= truncate_after_step]
            with open(path, "w", newline="") as fh:
                w = csv.DictWriter(fh, fields)
                w.writeheader()
                w.writerows(rows)
        elif not path.exists() or truncate_after_step is None:
            with open(path, "w", newline="") as fh:
                csv.DictWriter(fh, fields).writeheader()

    def write(self, row: dict) -> None:
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, self.fields).writerow({k: row.get(k, "") for k in self.fields})


# ---- the loop ----------------------------------------------------------------------------------


@dataclass
class _Session:
    """Everything one `train` call works with, built by the steps below and read by the loop."""

    cfg: TrainConfig
    data_dir: Path
    run_dir: Path
    rank: int
    world: int
    resume: bool
    latest: Path | None = None
    precision: object = None  # PrecisionChoice
    threads: int = 0
    cpu: object = None  # CpuInfo: read once, used for the precision, the threads and the summary
    train_units: list = field(default_factory=list)
    val_units: list = field(default_factory=list)
    split: dict = field(default_factory=dict)
    table: TextTable | None = None
    sampler: TripletSampler | None = None
    val_specs: list = field(default_factory=list)
    source: object = None
    model: torch.nn.Module | None = None
    optimizer: torch.optim.Optimizer | None = None
    state: dict = field(default_factory=dict)
    train_log: _CsvLog | None = None
    val_log: _CsvLog | None = None
    log_handler: logging.Handler | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def steps_per_epoch(self) -> int:
        return self.sampler.batches_per_epoch

    @property
    def total_steps(self) -> int:
        return self.steps_per_epoch * self.cfg.optim.epochs


def train(
    cfg: TrainConfig,
    data_dir: str | os.PathLike,
    run_dir: str | os.PathLike,
    resume: bool = False,
    token_source=None,
    text_encoder=None,
) -> TrainResult:
    """Train `cfg` on `data_dir` into `run_dir` (or continue it with `resume`); see the module docstring."""
    t_start = time.perf_counter()
    rank, world = dist_info()
    run = _Session(cfg, Path(data_dir), Path(run_dir), rank, world, resume)
    _reconcile_config(run)
    _set_compute(run)
    ds = _load_units(run)
    run.source = token_source if token_source is not None else open_token_source(run.cfg, run.data_dir, ds, views=True)
    run.source = _with_views(run, run.source)
    _build_text(run, ds, text_encoder)  # after the source: the sampler draws views only if it has them
    _build_model(run)
    _check_text_contrast(run)
    _open_run_dir(run)
    global_step, epoch, interrupted, tps = _run_epochs(run)
    _check_replicas(run)
    wall = time.perf_counter() - t_start
    if run.is_main:
        _finish(run, global_step, not interrupted, tps, wall)
    if world > 1:
        dist.barrier()
    return TrainResult(run.run_dir, global_step, run.total_steps, epoch, not interrupted, tps, wall)


def _with_views(run: _Session, source):
    """``source`` with the dataset's augmented views when the config asks for them and it has none yet
    (a cache handed in by the experiments runner); a source without views on disk cannot honour them."""
    if run.cfg.features.augment_views <= 0 or hasattr(source, "view_tokens"):
        return source
    if run.cfg.features.source == "synthetic":
        raise TrainingError("features.augment_views needs cached features (features.source=cache), not synthetic ones")
    from conditionnet.features.loading import open_views

    return open_views(run.cfg, run.data_dir, source)


def _reconcile_config(run: _Session) -> None:
    """On resume, the saved config wins (except `RUNTIME_KEYS`); a new run refuses a directory that holds one."""
    run.latest = latest_checkpoint(run.run_dir)
    if run.resume:
        if not (run.run_dir / "config.yaml").exists():
            raise TrainingError(f"{run.run_dir}: nothing to resume (no config.yaml); start it without --resume")
        import yaml

        path = run.run_dir / "config.yaml"
        saved = config_from_dict(yaml.safe_load(path.read_text()), str(path))
        new, old = config_to_dict(run.cfg), config_to_dict(saved)
        changed = [k for k in old if k not in RUNTIME_KEYS and old[k] != new[k]]
        if changed and new != config_to_dict(TrainConfig()):  # default cfg = "use the saved one"
            log.warning("resume uses the run's saved config; ignoring changes to: %s", ", ".join(changed))
        run.cfg = replace(saved, **{k: getattr(run.cfg, k) for k in RUNTIME_KEYS})
    elif run.latest is not None or (run.run_dir / "model.safetensors").exists():
        raise TrainingError(f"{run.run_dir} already holds a run; pass --resume to continue it or choose another --out")


def _set_compute(run: _Session) -> None:
    run.cpu = cpu_info()
    run.threads = configure_threads(run.cfg.num_threads, cpu=run.cpu)
    run.precision = choose_precision(run.cfg.amp, "cpu", purpose="training", cpu=run.cpu)
    log.info(
        "training precision: %s (asked %s: %s); %d thread(s); CPU: %s",
        run.precision.precision,
        run.cfg.amp,
        run.precision.reason,
        run.threads,
        run.cpu.describe(),
    )


def _load_units(run: _Session) -> Dataset:
    ds = Dataset(run.data_dir)
    run.split = _episodes_split(ds, run.cfg, run.run_dir, run.resume)
    data = run.cfg.data
    run.train_units = make_units(ds, run.split["train"], data.cameras or None, per_camera=data.unit == "segment_camera")
    run.val_units = make_units(ds, run.split["val"], data.cameras or None)
    return ds


def _build_text(run: _Session, ds: Dataset, text_encoder) -> None:
    """Embed every sentence the sampler can draw (actions, relations, paraphrases) once; build the sampler."""
    cfg = run.cfg
    txt = text_encoder if text_encoder is not None else load_text_encoder_for(cfg, training=True)
    if text_encoder is None and not cfg.features.text_weights:
        cfg.features = replace(cfg.features, text_weights=txt.cache_key)  # checked wherever the run is read
    if hasattr(cfg.model, "text_dim") and txt.dim != cfg.model.text_dim:
        if run.resume:
            raise TrainingError(
                f"text encoder gives {txt.dim}-d embeddings, the run was trained with {cfg.model.text_dim}"
            )
        log.info("model.text_dim set to %d to match text encoder %s", txt.dim, getattr(txt, "name", "?"))
        cfg.model = replace(cfg.model, text_dim=txt.dim)
    actions = {u.segment.action for u in run.train_units + run.val_units}
    if cfg.data.other_action_prob > 0:
        actions |= {a for u in run.train_units for a in u.conditions}
    suite = ds.info.suite
    relations = load_relations(cfg.data.relations or suite) if cfg.data.swap_prob > 0 else load_relations(None)
    relations_actions = relations.actions() if any(a in actions for a in relations.actions()) else set()
    bank = _paraphrase_bank(cfg, suite, txt, actions, relations_actions)
    run.table = TextTable(actions | relations_actions, bank, cfg.data.max_paraphrases_per_action, seed=cfg.seed)
    run.table.embed(txt)
    log.info(
        "text: %d actions, %d unique sentences embedded (%s)",
        len(run.table.actions),
        len(run.table.strings),
        getattr(txt, "source", "?"),
    )
    run.sampler = TripletSampler(
        repeat_failures(run.train_units, cfg.data.failure_repeat),
        run.table,
        cfg.data.batch_size,
        cfg.seed,
        cfg.data.swap_prob,
        relations,
        cfg.data.paraphrase and bank is not None,
        run.rank,
        run.world,
        cfg.data.other_action_prob,
        cfg.features.augment_views,
        cfg.features.augment_prob,
        cfg.data.hard_negative_prob,
    )
    run.val_specs = run.sampler.fixed_triplets(run.val_units, cfg.data.val_triplets, cfg.seed)


def _paraphrase_bank(cfg: TrainConfig, suite: str, txt, actions: set, relations_actions: set):
    """The suite's paraphrase bank with the meaning check applied, or None without paraphrasing."""
    if not cfg.data.paraphrase:
        return None
    from conditionnet.text import load_paraphrase_bank

    bank = load_paraphrase_bank(cfg.data.paraphrase_bank or suite)
    if bank is not None:
        bank = bank.checked(
            txt, sorted(actions | relations_actions), cfg.data.min_cosine_verb, cfg.data.min_cosine_object
        )
        bank.warn_uncovered(sorted(actions))
    return bank


def _build_model(run: _Session) -> None:
    """Model (identical initial weights on every rank), optimiser, and the checkpoint's state on resume."""
    from conditionnet.models import build_model

    torch.manual_seed(run.cfg.seed)
    run.model = build_model(run.cfg.model)
    run.optimizer = make_optimizer(run.model, run.cfg)
    run.state = {"epoch": 0, "step_in_epoch": 0, "global_step": 0, "loss_weights": None, "world_size": run.world}
    if run.resume and run.latest is not None:
        run.state = ckpt.load_checkpoint(run.latest, run.model, run.optimizer)
        if run.state.get("world_size", 1) != run.world:
            raise TrainingError(
                f"{run.latest}: saved with {run.state.get('world_size')} process(es), resuming with {run.world}; "
                "resume with the same number of processes for an exact continuation"
            )
        log.info("resuming from %s (epoch %d, step %d)", run.latest, run.state["epoch"], run.state["global_step"])
    elif run.resume:
        log.warning("%s: no checkpoint yet; starting from scratch", run.run_dir)


def _check_text_contrast(run: _Session) -> None:
    """data.text_contrast needs a model with a text projection that reads it, and paraphrases to contrast."""
    if run.cfg.data.text_contrast <= 0:
        return
    if not getattr(run.model, "supports_text_contrast", False):
        raise TrainingError(
            f"data.text_contrast: model_type {run.cfg.model_type!r} has no paraphrase-contrastive loss "
            "(only conditionnet); set data.text_contrast=0"
        )
    if all(len(run.table.paraphrases[a]) < 2 for a in run.table.actions):
        raise TrainingError(
            "data.text_contrast: no action has a paraphrase to contrast (data.paraphrase is off or the bank "
            "covers none of the dataset's actions); set data.paraphrase=true with a bank, or data.text_contrast=0"
        )


def _open_run_dir(run: _Session) -> None:
    """Rank 0 writes config.yaml, split.json and the logs (CSV rows past a resumed checkpoint are dropped)."""
    cfg, resumed_at = run.cfg, (run.state["global_step"] if run.resume else None)
    if run.is_main:
        run.run_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, run.run_dir / "config.yaml")
        write_json_atomic(run.run_dir / "split.json", run.split)
        (run.run_dir / "logs").mkdir(exist_ok=True)
        run.log_handler = logging.FileHandler(run.run_dir / "logs" / "train.log")
        run.log_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logging.getLogger("conditionnet").addHandler(run.log_handler)
        run.train_log = _CsvLog(run.run_dir / "logs" / "train.csv", TRAIN_LOG_FIELDS, resumed_at)
        run.val_log = _CsvLog(
            run.run_dir / "logs" / "val.csv", ["step", "epoch", "val_loss", "val_accuracy"], resumed_at
        )
    n_params = run.model.num_parameters()
    backbone = _backbone_parameters(run.source)
    log.info(
        "model %s: %s trainable parameters%s; %d train units (%d val), %d steps/epoch x %d epochs, %d process(es)",
        cfg.model_type,
        f"{n_params:,}",
        f", {n_params + backbone:,} per timestep with the backbone" if backbone else "",
        len(run.train_units),
        len(run.val_units),
        run.steps_per_epoch,
        cfg.optim.epochs,
        run.world,
    )


TRAIN_LOG_FIELDS = [
    "step",
    "epoch",
    "lr",
    "loss",
    "loss_condition",
    "loss_consistency",
    "loss_text_contrast",
    "accuracy",
    "logit_scale",
    "triplets_per_s",
]


def _backbone_parameters(source) -> int | None:
    return getattr(source, "encoder_info", {}).get("num_parameters") if hasattr(source, "encoder_info") else None


def _save(run: _Session, epoch: int, step_in_epoch: int, global_step: int) -> None:
    run.state.update(epoch=epoch, step_in_epoch=step_in_epoch, global_step=global_step, world_size=run.world)
    if run.is_main:
        ckpt.save_checkpoint(
            run.run_dir,
            run.model,
            run.optimizer,
            {k: v for k, v in run.state.items() if k != "optimizer"},
            keep=run.cfg.keep_checkpoints,
        )
    if run.world > 1:
        dist.barrier()


def _run_epochs(run: _Session) -> tuple[int, int, bool, float]:
    """The epochs from the saved position: (global step, epoch reached, interrupted by stop_after_steps, triplets/s)."""
    from tqdm.auto import tqdm

    cfg = run.cfg
    ddp = torch.nn.parallel.DistributedDataParallel(run.model) if run.world > 1 else run.model
    global_step = int(run.state["global_step"])
    bar = tqdm(
        total=run.total_steps,
        initial=global_step,
        desc="train",
        unit="step",
        disable=not (cfg.progress and run.is_main),
    )
    timer = [0, 0.0]  # triplets, seconds (steady-state throughput of this call)
    interrupted = False
    epoch = int(run.state["epoch"])
    try:
        while epoch < cfg.optim.epochs and not interrupted:
            ddp.train()
            first = int(run.state["step_in_epoch"]) if epoch == int(run.state["epoch"]) else 0
            for step in range(first, run.steps_per_epoch):
                global_step = _train_step(run, ddp, epoch, step, global_step, timer, bar)
                if global_step % max(1, cfg.checkpoint_every_steps) == 0 and step + 1 < run.steps_per_epoch:
                    _save(run, epoch, step + 1, global_step)
                if cfg.stop_after_steps and cfg.stop_after_steps <= global_step < run.total_steps:
                    last = step + 1 >= run.steps_per_epoch
                    _save(run, epoch + 1 if last else epoch, 0 if last else step + 1, global_step)
                    interrupted = True
                    break
            if interrupted:
                break
            _validate(run, epoch, global_step)
            epoch += 1
            _save(run, epoch, 0, global_step)
    finally:
        bar.close()
    return global_step, epoch, interrupted, timer[0] / timer[1] if timer[1] > 0 else 0.0


def _train_step(run: _Session, ddp, epoch: int, step: int, global_step: int, timer: list, bar) -> int:
    """One optimiser step on the sampler's batch (epoch, step); returns the new global step."""
    cfg = run.cfg
    t0 = time.perf_counter()
    specs = run.sampler.batch(epoch, step)
    batch = collate(specs, run.source, run.table)
    # Dropout and text noise are functions of (seed, step, rank): resuming needs no RNG state.
    step_seed = cfg.seed * 1_000_003 + global_step * 101 + run.rank
    if cfg.data.text_noise > 0:  # a generator of its own, so dropout is the same as without noise
        gen = torch.Generator().manual_seed(step_seed + 0x7E47)
        batch["text"] = jitter_text(batch["text"], cfg.data.text_noise, gen)
    if cfg.data.text_contrast > 0:  # a generator of its own too: the triplets are those of a run without it
        rows, labels = run.table.contrast_batch(cfg.data.text_contrast, np.random.default_rng([step_seed, 0x7C5]))
        batch["contrast_text"] = run.table.embeddings[torch.from_numpy(rows)]
        batch["contrast_labels"] = torch.from_numpy(labels)
    lr = lr_at(
        global_step,
        run.total_steps,
        int(round(cfg.optim.warmup_epochs * run.steps_per_epoch)),
        cfg.optim.lr,
        cfg.optim.min_lr_ratio,
    )
    for group in run.optimizer.param_groups:
        group["lr"] = lr
    torch.manual_seed(step_seed)
    with autocast(run.precision.precision):
        out = ddp(batch)
    l_cond = condition_loss(out["logits"], batch["labels"])
    aux = {k: v.float() for k, v in out.get("aux_losses", {}).items()}
    weights = _loss_weights(run, l_cond, aux)
    loss = weights.get("condition", 1.0) * l_cond
    for k, v in aux.items():
        loss = loss + weights.get(k, 1.0) * v
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if cfg.optim.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), cfg.optim.grad_clip)
    run.optimizer.step()
    global_step += 1
    timer[0] += len(specs) * run.world
    timer[1] += time.perf_counter() - t0
    bar.update(1)
    if run.is_main and (global_step % cfg.log_every_steps == 0 or global_step == 1):
        row = _log_row(global_step, epoch, lr, loss, l_cond, aux, out, batch, timer)
        run.train_log.write(row)
        bar.set_postfix(loss=row["loss"], acc=row["accuracy"], tps=row["triplets_per_s"])
    return global_step


def _loss_weights(run: _Session, l_cond: torch.Tensor, aux: dict) -> dict:
    """α, β: each loss equals 1 on the first batch where it is non-zero (averaged over ranks), then fixed.

    E.g. a first batch with < 2 successful triplets has a zero consistency loss; its weight is fixed later.
    """
    weights = run.state.get("loss_weights")
    names = ["condition", *aux]
    if weights is not None and all(n in weights for n in names):
        return weights
    values = torch.tensor([l_cond.item()] + [v.item() for v in aux.values()])
    if run.world > 1:
        dist.all_reduce(values)
        values /= run.world
    weights = dict(weights or {})
    observed = dict(zip(names, values.tolist()))
    computed = loss_weights_from_first_batch(observed)
    fresh = {n: computed[n] for n, v in observed.items() if n not in weights and v > 1e-8}
    if fresh:
        weights.update(fresh)
        log.info("loss weights fixed: %s", fresh)
    run.state["loss_weights"] = weights
    return weights


def _log_row(global_step, epoch, lr, loss, l_cond, aux, out, batch, timer) -> dict:
    labels = batch["labels"].reshape(-1)
    pred = out["logits"].detach().reshape(-1, out["logits"].shape[-1]).argmax(-1)
    valid = labels >= 0
    acc = float((pred[valid] == labels[valid]).float().mean()) if valid.any() else float("nan")
    return {
        "step": global_step,
        "epoch": epoch,
        "lr": f"{lr:.6g}",
        "loss": f"{loss.item():.5f}",
        "loss_condition": f"{l_cond.item():.5f}",
        "loss_consistency": f"{aux['consistency'].item():.5f}" if "consistency" in aux else "",
        "loss_text_contrast": f"{aux['text_contrast'].item():.5f}" if "text_contrast" in aux else "",
        "accuracy": f"{acc:.4f}",
        "logit_scale": f"{float(out['logit_scale']):.3f}" if "logit_scale" in out else "",
        "triplets_per_s": f"{timer[0] / max(timer[1], 1e-9):.2f}",
    }


def _validate(run: _Session, epoch: int, global_step: int) -> None:
    if run.is_main and run.val_specs:
        vl, va = evaluate_triplets(run.model, run.val_specs, run.source, run.table, run.precision.precision)
        run.val_log.write({"step": global_step, "epoch": epoch, "val_loss": f"{vl:.5f}", "val_accuracy": f"{va:.4f}"})
        log.info("epoch %d: val loss %.4f, val accuracy %.3f", epoch + 1, vl, va)


def _check_replicas(run: _Session) -> None:
    """Data-parallel replicas must hold identical weights; record every rank's checksum to prove it."""
    if run.world <= 1:
        return
    checksum = torch.tensor(
        [float(sum(p.detach().double().sum() for p in run.model.parameters()))], dtype=torch.float64
    )
    gathered = [torch.zeros_like(checksum) for _ in range(run.world)]
    dist.all_gather(gathered, checksum)
    sums = [float(g.item()) for g in gathered]
    if run.is_main:
        write_json_atomic(run.run_dir / "ddp_sync.json", {"world_size": run.world, "param_checksums": sums})
    if len(set(sums)) != 1:
        raise TrainingError(f"data-parallel replicas diverged: parameter checksums {sums}")


def _finish(run: _Session, global_step: int, finished: bool, tps: float, wall: float) -> None:
    """model.safetensors (when finished) and train_summary.json; detach the run's log file."""
    if finished:
        save_final_model(run.model, run.cfg, run.run_dir / "model.safetensors")
    n_params = run.model.num_parameters()
    backbone = _backbone_parameters(run.source)
    summary = {
        "finished": finished,
        "data_dir": str(run.data_dir.resolve()),
        "global_step": global_step,
        "total_steps": run.total_steps,
        "steps_per_epoch": run.steps_per_epoch,
        "epochs": run.cfg.optim.epochs,
        "world_size": run.world,
        "train_units": len(run.train_units),
        "val_units": len(run.val_units),
        "trainable_parameters": n_params,
        "backbone_parameters": backbone,
        "per_timestep_parameters": n_params + backbone if backbone else None,
        "triplets_per_second": tps,
        "wall_seconds_this_session": wall,
        "loss_weights": run.state.get("loss_weights"),
        "text_sentences": len(run.table.strings),
        "precision": run.precision.to_dict(),
        "threads": run.threads,
        "cpu": run.cpu.to_dict(),
    }
    write_json_atomic(run.run_dir / "train_summary.json", summary)
    log.info(
        "%s after %d steps; %.1f triplets/s; %.1f s", "finished" if finished else "stopped", global_step, tps, wall
    )
    logging.getLogger("conditionnet").removeHandler(run.log_handler)
    run.log_handler.close()


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW over the decay / no-decay groups; the fused kernel where torch has one for these parameters."""
    kwargs = dict(lr=cfg.optim.lr, betas=tuple(cfg.optim.betas), eps=cfg.optim.eps)
    if cfg.optim.fused:
        try:
            return torch.optim.AdamW(param_groups(model, cfg.optim.weight_decay), fused=True, **kwargs)
        except (RuntimeError, TypeError) as exc:  # a device or dtype without the fused kernel
            log.info("fused AdamW unavailable here (%s); using the default implementation", exc)
    return torch.optim.AdamW(param_groups(model, cfg.optim.weight_decay), **kwargs)


@torch.no_grad()
def evaluate_triplets(
    model, specs, source, table, precision: str = "fp32", batch_size: int = 64
) -> tuple[float, float]:
    """Mean condition loss and accuracy over fixed triplets (canonical text, no augmentation)."""
    was_training = model.training
    model.eval()
    losses, correct, count = [], 0, 0
    for i in range(0, len(specs), batch_size):
        batch = collate(specs[i : i + batch_size], source, table)
        with autocast(precision):
            logits = model(batch)["logits"].float()
        losses.append(condition_loss(logits, batch["labels"]).item() * len(specs[i : i + batch_size]))
        labels = batch["labels"].reshape(-1)
        pred = logits.reshape(-1, logits.shape[-1]).argmax(-1)
        valid = labels >= 0
        correct += int((pred[valid] == labels[valid]).sum())
        count += int(valid.sum())
    model.train(was_training)
    return sum(losses) / max(1, len(specs)), correct / max(1, count)


def save_final_model(model: torch.nn.Module, cfg: TrainConfig, path: Path) -> None:
    metadata = {"format": "conditionnet-model", "model_type": cfg.model_type, "config": json.dumps(cfg.model.to_dict())}
    ckpt.save_safetensors_atomic(model.state_dict(), path, metadata)
