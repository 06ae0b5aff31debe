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
from dataclasses import dataclass, replace
from pathlib import Path

import torch
import torch.distributed as dist

from conditionnet.datasets import Dataset, make_split
from conditionnet.fileio import write_json_atomic
from conditionnet.hardware import configure_threads, cpu_info
from conditionnet.precision import autocast, choose_precision

from . import checkpoints as ckpt
from conditionnet.features.loading import load_text_encoder_for, open_token_source
from conditionnet.runs.config import TrainConfig, config_from_dict, config_to_dict, save_config
from .data import (
    TextTable,
    TripletSampler,
    collate,
    load_relations,
    make_units,
    repeat_failures,
)
from conditionnet.models.losses import condition_loss

from .losses import loss_weights_from_first_batch

log = logging.getLogger(__name__)

#: Keys that may differ when resuming (they change how the run is observed, not what it computes).
RUNTIME_KEYS = ("stop_after_steps", "progress", "num_threads", "log_every_steps", "checkpoint_every_steps", "keep_checkpoints")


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

def train(
    cfg: TrainConfig,
    data_dir: str | os.PathLike,
    run_dir: str | os.PathLike,
    resume: bool = False,
    token_source=None,
    text_encoder=None,
) -> TrainResult:
    from tqdm.auto import tqdm

    from conditionnet.models import build_model

    t_start = time.perf_counter()
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    rank, world = dist_info()
    is_main = rank == 0

    # -- run directory and config --------------------------------------------------------------
    latest = ckpt.latest_checkpoint(run_dir)
    if resume:
        if not (run_dir / "config.yaml").exists():
            raise TrainingError(f"{run_dir}: nothing to resume (no config.yaml); start it without --resume")
        import yaml

        saved = config_from_dict(yaml.safe_load((run_dir / "config.yaml").read_text()), str(run_dir / "config.yaml"))
        new, old = config_to_dict(cfg), config_to_dict(saved)
        changed = [k for k in old if k not in RUNTIME_KEYS and old[k] != new[k]]
        if changed and new != config_to_dict(TrainConfig()):  # default cfg = "use the saved one"
            log.warning("resume uses the run's saved config; ignoring changes to: %s", ", ".join(changed))
        cfg = replace(saved, **{k: getattr(cfg, k) for k in RUNTIME_KEYS})
    elif latest is not None or (run_dir / "model.safetensors").exists():
        raise TrainingError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    threads = configure_threads(cfg.num_threads)
    precision = choose_precision(cfg.amp, "cpu", purpose="training")
    log.info("training precision: %s (asked %s: %s); %d thread(s); CPU: %s", precision.precision, cfg.amp,
             precision.reason, threads, cpu_info().describe())

    ds = Dataset(data_dir)
    split = _episodes_split(ds, cfg, run_dir, resume)
    train_units = make_units(ds, split["train"], cfg.data.cameras or None, per_camera=cfg.data.unit == "segment_camera")
    val_units = make_units(ds, split["val"], cfg.data.cameras or None)

    # -- text --------------------------------------------------------------------------------------
    txt = text_encoder if text_encoder is not None else load_text_encoder_for(cfg)
    if hasattr(cfg.model, "text_dim") and txt.dim != cfg.model.text_dim:
        if resume:
            raise TrainingError(f"text encoder gives {txt.dim}-d embeddings, the run was trained with {cfg.model.text_dim}")
        log.info("model.text_dim set to %d to match text encoder %s", txt.dim, getattr(txt, "name", "?"))
        cfg.model = replace(cfg.model, text_dim=txt.dim)
    actions = {u.segment.action for u in train_units + val_units}
    if cfg.data.other_action_prob > 0:
        actions |= {a for u in train_units for a in u.conditions}
    suite = ds.info.suite
    relations = load_relations(cfg.data.relations or suite) if cfg.data.swap_prob > 0 else load_relations(None)
    relations_actions = relations.actions() if any(a in actions for a in relations.actions()) else set()
    bank = None
    if cfg.data.paraphrase:
        from conditionnet.text import load_paraphrase_bank

        bank = load_paraphrase_bank(cfg.data.paraphrase_bank or suite)
        if bank is not None:
            bank = bank.checked(txt, sorted(actions | relations_actions), cfg.data.min_cosine_verb, cfg.data.min_cosine_object)
            bank.warn_uncovered(sorted(actions))
    table = TextTable(actions | relations_actions, bank, cfg.data.max_paraphrases_per_action, seed=cfg.seed)
    table.embed(txt)
    log.info("text: %d actions, %d unique sentences embedded (%s)", len(table.actions), len(table.strings),
             getattr(txt, "source", "?"))

    sampler = TripletSampler(
        repeat_failures(train_units, cfg.data.failure_repeat), table, cfg.data.batch_size, cfg.seed,
        cfg.data.swap_prob, relations,
        cfg.data.paraphrase and bank is not None, rank, world, cfg.data.other_action_prob,
    )
    val_specs = sampler.fixed_triplets(val_units, cfg.data.val_triplets, cfg.seed)
    source = token_source if token_source is not None else open_token_source(cfg, data_dir, ds)

    # -- model, optimiser, schedule --------------------------------------------------------------
    torch.manual_seed(cfg.seed)  # identical initial weights on every rank
    model = build_model(cfg.model)
    optimizer = make_optimizer(model, cfg)
    steps_per_epoch = sampler.batches_per_epoch
    total_steps = steps_per_epoch * cfg.optim.epochs
    warmup_steps = int(round(cfg.optim.warmup_epochs * steps_per_epoch))

    state = {"epoch": 0, "step_in_epoch": 0, "global_step": 0, "loss_weights": None, "world_size": world}
    if resume and latest is not None:
        state = ckpt.load_checkpoint(latest, model, optimizer)
        if state.get("world_size", 1) != world:
            raise TrainingError(
                f"{latest}: saved with {state.get('world_size')} process(es), resuming with {world}; "
                "resume with the same number of processes for an exact continuation"
            )
        log.info("resuming from %s (epoch %d, step %d)", latest, state["epoch"], state["global_step"])
    elif resume:
        log.warning("%s: no checkpoint yet; starting from scratch", run_dir)

    if is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, run_dir / "config.yaml")
        write_json_atomic(run_dir / "split.json", split)
        (run_dir / "logs").mkdir(exist_ok=True)
        handler = logging.FileHandler(run_dir / "logs" / "train.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logging.getLogger("conditionnet").addHandler(handler)
    backbone_params = getattr(source, "encoder_info", {}).get("num_parameters") if hasattr(source, "encoder_info") else None
    n_params = model.num_parameters()
    log.info(
        "model %s: %s trainable parameters%s; %d train units (%d val), %d steps/epoch x %d epochs, %d process(es)",
        cfg.model_type, f"{n_params:,}",
        f", {n_params + backbone_params:,} per timestep with the backbone" if backbone_params else "",
        len(train_units), len(val_units), steps_per_epoch, cfg.optim.epochs, world,
    )

    ddp = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    fields = ["step", "epoch", "lr", "loss", "loss_condition", "loss_consistency", "accuracy", "logit_scale", "triplets_per_s"]
    train_log = _CsvLog(run_dir / "logs" / "train.csv", fields, state["global_step"] if resume else None) if is_main else None
    val_log = _CsvLog(run_dir / "logs" / "val.csv", ["step", "epoch", "val_loss", "val_accuracy"],
                      state["global_step"] if resume else None) if is_main else None

    def save(epoch: int, step_in_epoch: int, global_step: int) -> None:
        state.update(epoch=epoch, step_in_epoch=step_in_epoch, global_step=global_step, world_size=world)
        if is_main:
            ckpt.save_checkpoint(run_dir, model, optimizer, {k: v for k, v in state.items() if k != "optimizer"},
                                 keep=cfg.keep_checkpoints)
        if world > 1:
            dist.barrier()

    global_step = int(state["global_step"])
    weights = state.get("loss_weights")
    bar = tqdm(total=total_steps, initial=global_step, desc="train", unit="step", disable=not (cfg.progress and is_main))
    timed_triplets, timed_seconds = 0, 0.0
    interrupted = False
    epoch = int(state["epoch"])
    try:
        while epoch < cfg.optim.epochs:
            ddp.train()
            first_step = int(state["step_in_epoch"]) if epoch == int(state["epoch"]) else 0
            for step in range(first_step, steps_per_epoch):
                t0 = time.perf_counter()
                specs = sampler.batch(epoch, step)
                batch = collate(specs, source, table)
                lr = lr_at(global_step, total_steps, warmup_steps, cfg.optim.lr, cfg.optim.min_lr_ratio)
                for group in optimizer.param_groups:
                    group["lr"] = lr
                # Dropout noise is a function of (seed, step, rank): resuming needs no RNG state.
                torch.manual_seed(cfg.seed * 1_000_003 + global_step * 101 + rank)
                with autocast(precision.precision):
                    out = ddp(batch)
                l_cond = condition_loss(out["logits"], batch["labels"])
                aux = {k: v.float() for k, v in out.get("aux_losses", {}).items()}
                names = ["condition", *aux]
                if weights is None or any(n not in weights for n in names):
                    # α, β: each loss equals 1 on the first batch where it is non-zero (averaged over ranks);
                    # e.g. a first batch with < 2 successful triplets has a zero consistency loss.
                    values = torch.tensor([l_cond.item()] + [v.item() for v in aux.values()])
                    if world > 1:
                        dist.all_reduce(values)
                        values /= world
                    weights = dict(weights or {})
                    observed = dict(zip(names, values.tolist()))
                    computed = loss_weights_from_first_batch(observed)
                    fresh = {n: computed[n] for n, v in observed.items() if n not in weights and v > 1e-8}
                    if fresh:
                        weights.update(fresh)
                        log.info("loss weights fixed: %s", fresh)
                    state["loss_weights"] = weights
                loss = weights.get("condition", 1.0) * l_cond
                for k, v in aux.items():
                    loss = loss + weights.get(k, 1.0) * v
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.optim.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
                optimizer.step()
                global_step += 1
                dt = time.perf_counter() - t0
                timed_triplets += len(specs) * world
                timed_seconds += dt
                bar.update(1)
                if is_main and (global_step % cfg.log_every_steps == 0 or global_step == 1):
                    labels = batch["labels"].reshape(-1)
                    pred = out["logits"].detach().reshape(-1, out["logits"].shape[-1]).argmax(-1)
                    valid = labels >= 0
                    acc = float((pred[valid] == labels[valid]).float().mean()) if valid.any() else float("nan")
                    row = {
                        "step": global_step, "epoch": epoch, "lr": f"{lr:.6g}", "loss": f"{loss.item():.5f}",
                        "loss_condition": f"{l_cond.item():.5f}",
                        "loss_consistency": f"{aux['consistency'].item():.5f}" if "consistency" in aux else "",
                        "accuracy": f"{acc:.4f}",
                        "logit_scale": f"{float(out['logit_scale']):.3f}" if "logit_scale" in out else "",
                        "triplets_per_s": f"{timed_triplets / max(timed_seconds, 1e-9):.2f}",
                    }
                    train_log.write(row)
                    bar.set_postfix(loss=row["loss"], acc=row["accuracy"], tps=row["triplets_per_s"])
                if global_step % max(1, cfg.checkpoint_every_steps) == 0 and step + 1 < steps_per_epoch:
                    save(epoch, step + 1, global_step)
                if cfg.stop_after_steps and global_step >= cfg.stop_after_steps and global_step < total_steps:
                    if step + 1 < steps_per_epoch:
                        save(epoch, step + 1, global_step)
                    else:
                        save(epoch + 1, 0, global_step)
                    interrupted = True
                    break
            if interrupted:
                break
            if is_main and val_specs:
                vl, va = evaluate_triplets(model, val_specs, source, table, precision.precision)
                val_log.write({"step": global_step, "epoch": epoch, "val_loss": f"{vl:.5f}", "val_accuracy": f"{va:.4f}"})
                log.info("epoch %d: val loss %.4f, val accuracy %.3f", epoch + 1, vl, va)
            epoch += 1
            save(epoch, 0, global_step)
    finally:
        bar.close()

    if world > 1:
        # Data-parallel replicas must hold identical weights; record every rank's checksum to prove it.
        checksum = torch.tensor([float(sum(p.detach().double().sum() for p in model.parameters()))], dtype=torch.float64)
        gathered = [torch.zeros_like(checksum) for _ in range(world)]
        dist.all_gather(gathered, checksum)
        sums = [float(g.item()) for g in gathered]
        if is_main:
            write_json_atomic(run_dir / "ddp_sync.json", {"world_size": world, "param_checksums": sums})
        if len(set(sums)) != 1:
            raise TrainingError(f"data-parallel replicas diverged: parameter checksums {sums}")
    tps = timed_triplets / timed_seconds if timed_seconds > 0 else 0.0
    wall = time.perf_counter() - t_start
    finished = not interrupted
    if is_main:
        if finished:
            save_final_model(model, cfg, run_dir / "model.safetensors")
        summary = {
            "finished": finished, "data_dir": str(data_dir.resolve()), "global_step": global_step, "total_steps": total_steps,
            "steps_per_epoch": steps_per_epoch, "epochs": cfg.optim.epochs, "world_size": world,
            "train_units": len(train_units), "val_units": len(val_units),
            "trainable_parameters": n_params, "backbone_parameters": backbone_params,
            "per_timestep_parameters": n_params + backbone_params if backbone_params else None,
            "triplets_per_second": tps, "wall_seconds_this_session": wall,
            "loss_weights": weights, "text_sentences": len(table.strings),
            "precision": precision.to_dict(), "threads": threads, "cpu": cpu_info().to_dict(),
        }
        write_json_atomic(run_dir / "train_summary.json", summary)
        log.info("%s after %d steps; %.1f triplets/s; %.1f s", "finished" if finished else "stopped", global_step, tps, wall)
        logging.getLogger("conditionnet").removeHandler(handler)
        handler.close()
    if world > 1:
        dist.barrier()
    return TrainResult(run_dir, global_step, total_steps, epoch, finished, tps, wall)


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
def evaluate_triplets(model, specs, source, table, precision: str = "fp32", batch_size: int = 64) -> tuple[float, float]:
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
