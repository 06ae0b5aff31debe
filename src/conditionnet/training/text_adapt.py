"""Adapting a sentence-transformers text encoder to a task's actions (`conditionnet data adapt-text`).

A frozen encoder can place a paraphrase nearer another action's sentences than its own ("raise the bottle of
juice so it clears the table" beside the put-down); no loss on the model's text projection can move it back,
since the projection sees nothing but the embedding. This fine-tunes the encoder itself with the supervised
contrastive loss (Khosla et al. 2020, `conditionnet.models.losses.supervised_contrastive`) over the sentences a
training run draws: the same `TextTable` (each action's canonical text and up to `per_action` paraphrases from
the bank, after the bank's meaning check), and the same draw as `data.text_contrast` (an action uniformly,
then one of its sentences). Paraphrases of one action are pulled together and apart from the other actions'.

With `mix_share`, that share of each batch's sentences is joined to a word of another action by a connective that
leaves the first action the one meant (`MIXES`: "put the bottle down next to the cup", "grab the rag so you can
wipe the table"), and keeps its label: the bank's wordings name one action each, so without these a sentence
that names another action's object or verb in passing is read as that action, the weak spot the held-out
phrasings show.

`objective="canonical"` trains a *text normaliser* instead: each sentence is pulled (cosine) onto the unadapted
encoder's embedding of its action's canonical sentence, its anchor. The adapted encoder then maps a wording of
an action to where the model already reads that action, so a model trained on the unadapted encoder uses it
without retraining (`features.text_normaliser`); the anchors are saved beside the adapter (`ANCHORS_FILE`).

By default only a LoRA adapter is trained (Hu et al. 2021, through peft: rank-8 updates of every linear layer,
about 340 k weights for MiniLM), so the result is a folder of about 1 MB that a shipped model can carry; the
base encoder stays where it is installed and is checked by its weights digest when the adapter is loaded.
`lora_rank=0` fine-tunes every weight and writes a whole sentence-transformers folder instead. Either way the
folder holds `adaptation.json` (settings, source encoder and its weights digest, bank digest, loss, the
optional check); a run trained with `features.text_path=DIR` reads it for training, evaluation and monitoring.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from conditionnet.encoders.text import (
    ADAPTATION_FILE,
    ANCHORS_FILE,
    TextEncoder,
    peft_quiet,
    weights_digest,
    wrap_sentence_transformer,
)
from conditionnet.fileio import share_tree, write_json_atomic, write_text_atomic
from conditionnet.hardware import cpu_info
from conditionnet.models.losses import supervised_contrastive
from conditionnet.training.configuration_text_adapt import TextAdaptConfig, TextAdaptError
from conditionnet.training.data import TextTable

log = logging.getLogger(__name__)

LOSS_FILE = "adaptation_loss.csv"
#: connectives that add another action to a sentence and leave the sentence's own action the one meant:
#: {a} a wording of the action meant, {b} a wording of another action, {o} an object another action names
MIXES = (
    "{a} next to the {o}",
    "{a} near the {o}",
    "{a} beside the {o}",
    "{a} away from the {o}",
    "{a} without touching the {o}",
    "{a} and leave the {o} alone",
    "{a} so you can {b}",
    "{a} before you {b}",
    "after you {b}, {a}",
    "now that you {b}, {a}",
    "don't {b} yet, {a}",
)
#: sentences per action whose mean similarity names a checked sentence's action (`identify_actions`)
READOUT_NEIGHBOURS = 5


def checked_bank(bank, actions: Sequence[str], encoder: TextEncoder, cfg: TextAdaptConfig):
    """`bank` after its meaning check under `encoder` (as training applies it), unless both thresholds are 0."""
    if bank is None or cfg.min_cosine_verb <= 0 and cfg.min_cosine_object <= 0:
        return bank
    return bank.checked(encoder, sorted(actions), cfg.min_cosine_verb, cfg.min_cosine_object)


def adaptation_table(
    bank, actions: Sequence[str], encoder: TextEncoder, cfg: TextAdaptConfig, check: bool = True
) -> TextTable:
    """The sentences to adapt on: what a training run with this bank would embed (`checked_bank`; `check`
    False when `bank` is already its result)."""
    if check:
        bank = checked_bank(bank, actions, encoder, cfg)
    if bank is not None:
        bank.warn_uncovered(sorted(actions))
    return TextTable(actions, bank, cfg.per_action, seed=cfg.seed)


def other_objects(bank, actions: Sequence[str]) -> dict[str, list[str]]:
    """Per action, the names (with the bank's variants) of the objects the other actions name and it does not."""
    parsed = {a: bank.parse(a) if bank is not None else None for a in actions}
    named = {a: set(p[1]) if p else set() for a, p in parsed.items()}
    out = {}
    for action in actions:
        others = sorted(set().union(*(named[b] for b in actions if b != action)) - named[action])
        out[action] = [v for o in others for v in bank.objects.get(o, (o,))]
    return out


def mixed_texts(
    table: TextTable, rows: np.ndarray, labels: np.ndarray, share: float, objects: dict, rng: np.random.Generator
) -> list[str]:
    """The batch's sentences, a `share` of them joined to another action by one of `MIXES` (label unchanged)."""
    texts = [table.strings[r] for r in rows.tolist()]
    if share <= 0:  # draws nothing, so an unmixed adaptation draws what it drew before mixing existed
        return texts
    for i in np.flatnonzero(rng.random(len(texts)) < share).tolist():
        action = table.actions[int(labels[i])]
        template = MIXES[int(rng.integers(len(MIXES)))]
        if "{o}" in template and not objects.get(action):
            continue
        other = table.actions[int(rng.choice([j for j in range(len(table.actions)) if table.actions[j] != action]))]
        b = table.strings[table.sample(other, rng, paraphrase=True)]
        o = objects[action][int(rng.integers(len(objects[action])))] if "{o}" in template else ""
        texts[i] = template.format(a=texts[i], b=b, o=o)
    return texts


def identify_actions(encoder: TextEncoder, table: TextTable, sentences: Sequence[str]) -> list[str]:
    """Per sentence, the action whose `READOUT_NEIGHBOURS` most similar table sentences are the most similar on
    average: how well the embedding alone tells the actions apart, with no model trained on it."""
    ref = encoder.encode(table.strings)
    sim = encoder.encode(list(sentences)) @ ref.T
    scores = []
    for action in table.actions:
        rows = sorted({table.canonical[action], *table.paraphrases[action].tolist()})
        scores.append(sim[:, rows].topk(min(READOUT_NEIGHBOURS, len(rows)), dim=1).values.mean(1))
    return [table.actions[i] for i in torch.stack(scores, 1).argmax(1).tolist()]


def add_lora(model, cfg: TextAdaptConfig):
    """Put a LoRA adapter of rank `cfg.lora_rank` on every linear layer of `model`'s transformer (a
    SentenceTransformer's first module), in place, and freeze the rest; the peft model that saves the adapter.
    Seeded: the adapter's random half is drawn here."""
    from peft import LoraConfig, get_peft_model

    torch.manual_seed(cfg.seed)
    lora = LoraConfig(r=cfg.lora_rank, lora_alpha=2 * cfg.lora_rank, lora_dropout=0.1, target_modules="all-linear")
    with peft_quiet():
        return get_peft_model(model[0].auto_model, lora)  # injects the adapter's layers into the module itself


def anchor_loss(z: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Mean cosine distance of the embeddings `z` (N, D) from their anchors (N, D, unit norm)."""
    return (1 - (torch.nn.functional.normalize(z, dim=-1) * anchors).sum(-1)).mean()


def fine_tune(
    model,
    table: TextTable,
    cfg: TextAdaptConfig,
    on_step: Callable[[float], None] | None = None,
    anchors: torch.Tensor | None = None,
    objects: dict[str, list[str]] | None = None,
):
    """`cfg.steps` AdamW steps on `model` (a SentenceTransformer), in place; the per-step losses. The supervised
    contrastive loss, or with `anchors` (one row per `table.actions`) each sentence's distance from its action's
    anchor; `cfg.mix_share` of the sentences mixed with another action (`mixed_texts`, `objects` from
    `other_objects`). Deterministic for a seed on one machine (dropout and the draws are seeded)."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([cfg.seed, 0xAD7])
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=cfg.lr)
    tokenize = getattr(model, "preprocess", None) or model.tokenize  # newer sentence-transformers rename `tokenize`
    model.train()
    losses = []
    try:
        for _ in range(cfg.steps):
            rows, labels = table.contrast_batch(cfg.batch_size, rng)
            features = tokenize(mixed_texts(table, rows, labels, cfg.mix_share, objects or {}, rng))
            z = model(features)["sentence_embedding"]  # both losses normalise
            if anchors is None:
                loss = supervised_contrastive(z, torch.from_numpy(labels), cfg.temperature)
            else:
                loss = anchor_loss(z, anchors[torch.from_numpy(labels)])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
            if on_step is not None:
                on_step(losses[-1])
    finally:
        model.eval()
    return losses


def refuse_existing(out: Path, force: bool) -> None:
    if out.exists() and not force:
        raise TextAdaptError(f"--out {out}: exists; pass --force to replace it or choose another folder")


def check_rows(check: dict[str, list[str]], before: list[str], after: list[str]) -> list[dict]:
    pairs = [(a, s) for a, ss in check.items() for s in ss]
    return [
        {"action": a, "sentence": s, "before": b, "after": f, "right_before": b == a, "right_after": f == a}
        for (a, s), b, f in zip(pairs, before, after)
    ]


def save_adapted(
    model,
    out: str | os.PathLike,
    meta: dict,
    losses: list[float],
    force: bool = False,
    adapter=None,
    anchors: torch.Tensor | None = None,
) -> Path:
    """Write the adapted encoder to `out` whole or not at all: saved in a temporary folder beside it, then
    renamed into place (a replaced `out` is removed only after the new one is in place). With `adapter` (the
    peft model of `add_lora`) only the adapter is written, else the whole SentenceTransformer `model`; with
    `anchors`, those too (`ANCHORS_FILE`)."""
    from safetensors.torch import save_file

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    try:
        if adapter is not None:
            adapter.save_pretrained(str(tmp))  # adapter_config.json, adapter_model.safetensors
            (tmp / "README.md").unlink(missing_ok=True)  # peft's blank model-card template; adaptation.json says it
        else:
            model.save(str(tmp), safe_serialization=True)
        if anchors is not None:
            save_file({"anchors": anchors.contiguous()}, str(tmp / ANCHORS_FILE))
        write_text_atomic(tmp / LOSS_FILE, "step,loss\n" + "".join(f"{i + 1},{v:.6f}\n" for i, v in enumerate(losses)))
        write_json_atomic(tmp / ADAPTATION_FILE, meta)
        share_tree(tmp)
        refuse_existing(out, force)  # again: it may have appeared while the model trained
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():
            os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return out


def adapt_text_encoder(
    source_dir: str | os.PathLike,
    bank,
    actions: Sequence[str],
    cfg: TextAdaptConfig,
    out: str | os.PathLike,
    *,
    check: dict[str, list[str]] | None = None,
    on_step: Callable[[float], None] | None = None,
    force: bool = False,
    provenance: dict | None = None,
) -> dict:
    """Fine-tune the sentence-transformers model in `source_dir` on `bank`'s sentences for `actions`, write it to
    `out`, and return what `adaptation.json` holds. `check` (action -> sentences, e.g. held-out phrasings) is
    read out with `identify_actions` before and after."""
    from sentence_transformers import SentenceTransformer

    cfg.validate()
    out = Path(out)
    refuse_existing(out, force)
    unknown = sorted(set(check or {}) - set(actions))
    if unknown:
        raise TextAdaptError(f"--check: {', '.join(unknown)} not among the suite's actions ({', '.join(actions)})")
    source_dir = Path(source_dir)
    digest = weights_digest(source_dir)
    model = SentenceTransformer(str(source_dir), device="cpu", local_files_only=True)
    source = wrap_sentence_transformer(model, cfg.encoder, f"sentence-transformers:{source_dir}", digest)
    # the mixed clauses (`other_objects`) name objects with the wordings the meaning check kept, as the table does
    bank = checked_bank(bank, actions, source, cfg)
    table = adaptation_table(bank, actions, source, cfg, check=False)
    sentences = [s for ss in (check or {}).values() for s in ss]
    before = identify_actions(source, table, sentences) if sentences else []
    # the anchors are the unadapted encoder's canonical embeddings, taken before the weights change
    anchors = source.encode(table.actions).clone() if cfg.objective == "canonical" else None
    adapter = add_lora(model, cfg) if cfg.lora_rank else None
    start = time.perf_counter()
    losses = fine_tune(model, table, cfg, on_step, anchors, other_objects(bank, table.actions))
    seconds = time.perf_counter() - start
    adapted = wrap_sentence_transformer(model, cfg.encoder, "adapted", "adapted")
    after = identify_actions(adapted, table, sentences) if sentences else []
    meta = {
        "settings": asdict(cfg),
        "source": {"encoder": cfg.encoder, "dir": str(source_dir), "weights_digest": digest},
        "actions": sorted(table.actions),  # with settings.objective canonical: the anchors' sentences, row by row
        "sentences": len(table.strings),
        "loss": {"first": losses[0], "last_10_mean": float(np.mean(losses[-10:]))},
        "seconds": round(seconds, 1),
        "cpu": cpu_info().to_dict(),
        "threads": torch.get_num_threads(),
        **(provenance or {}),
    }
    if sentences:
        rows = check_rows(check or {}, before, after)
        meta["check"] = {
            "sentences": len(rows),
            "right_before": sum(r["right_before"] for r in rows),
            "right_after": sum(r["right_after"] for r in rows),
            "rows": rows,
        }
    save_adapted(model, out, meta, losses, force=force, adapter=adapter, anchors=anchors)
    log.info("adapted %s: %s", cfg.encoder, out)
    return meta
