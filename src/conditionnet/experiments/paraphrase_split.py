"""A seeded partition of the paraphrase bank into training and held-out validation wordings.

The robustness study (paper, Table III) validates on paraphrased text; to measure generalisation and
not recall, the validation wordings must be ones no model saw in training. Each verb frame's variants
and each object's variants are shuffled (seeded) and `holdout` of them (at least one when there are
two or more) go to validation only. The canonical wording stays in training and is never a
validation paraphrase. Both halves are written as bank YAML files so the trainer can load the
training half (`data.paraphrase_bank=PATH`).
"""

from __future__ import annotations

import hashlib
import os
import random
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from conditionnet.fileio import write_text_atomic
from conditionnet.text.paraphrases import ParaphraseBank, VerbFrame

# an object slot of an escaped template (re.escape turns {0} into \{0\})
_SLOT_RE = re.compile(r"\\\{\d\\\}")


def _split(variants: list[str], holdout: float, rng: random.Random) -> tuple[list[str], list[str]]:
    rest = list(variants)
    rng.shuffle(rest)
    k = int(round(holdout * len(rest)))
    if len(rest) >= 2:
        k = min(max(k, 1), len(rest) - 1)
    return rest[k:], rest[:k]


@dataclass(frozen=True)
class BankSplit:
    train: ParaphraseBank
    eval: ParaphraseBank

    def check_disjoint(self) -> None:
        for ft, fe in zip(self.train.frames, self.eval.frames):
            both = set(ft.variants) & set(fe.variants)
            if both:
                raise AssertionError(f"verb {ft.template!r}: wordings in both halves: {sorted(both)}")
        for name, ev in self.eval.objects.items():
            both = set(self.train.objects.get(name, ())) & set(ev) - {name}
            if both:
                raise AssertionError(f"object {name!r}: wordings in both halves: {sorted(both)}")


def split_bank(bank: ParaphraseBank, holdout: float = 0.3, seed: int = 0) -> BankSplit:
    if not 0.0 < holdout < 1.0:
        raise ValueError(f"paraphrase_holdout must be in (0, 1), got {holdout}")
    rng = random.Random(seed)
    train_frames, eval_frames = [], []
    for frame in bank.frames:
        tr, ev = _split(list(frame.variants[1:]), holdout, rng)
        train_frames.append(VerbFrame(frame.verb, frame.template, (frame.template, *tr)))
        # No held-out variant (a frame with one wording): validation keeps the template.
        eval_frames.append(VerbFrame(frame.verb, frame.template, tuple(ev) or (frame.template,)))
    train_objects, eval_objects = {}, {}
    for name, variants in bank.objects.items():
        tr, ev = _split(list(variants[1:]), holdout, rng)
        train_objects[name] = (name, *tr)
        eval_objects[name] = tuple(ev) or (name,)
    out = BankSplit(
        ParaphraseBank(f"{bank.name}-train", tuple(train_frames), train_objects),
        ParaphraseBank(f"{bank.name}-heldout", tuple(eval_frames), eval_objects),
    )
    out.check_disjoint()
    return out


def bank_to_dict(bank: ParaphraseBank) -> dict:
    """The YAML shape `ParaphraseBank.from_dict` reads (template first, then the other variants)."""
    return {
        "name": bank.name,
        "note": (
            "written by conditionnet experiments; ParaphraseBank.load always re-adds the canonical "
            "wording, so the held-out half is sampled from memory, not from this file"
        ),
        "verbs": [
            {"verb": f.verb, "template": f.template, "variants": [v for v in f.variants if v != f.template]}
            for f in bank.frames
        ],
        "objects": {k: [v for v in vs if v != k] for k, vs in bank.objects.items()},
    }


def write_bank(bank: ParaphraseBank, path: str | os.PathLike) -> Path:
    return write_text_atomic(path, yaml.safe_dump(bank_to_dict(bank), sort_keys=False, allow_unicode=True))


def heldout_sentence(bank: ParaphraseBank, action: str, key: str) -> str:
    """A deterministic held-out paraphrase of `action` for one validation unit (same for every row).

    The eval bank holds only held-out wordings, so a verb frame it parses yields a held-out verb; an
    action no frame covers keeps its verb and has known objects replaced (if any).
    """
    h = int.from_bytes(hashlib.blake2b(f"{key}|{action}".encode(), digest_size=8).digest(), "little")
    return bank.sample(action, np.random.default_rng(h))


def can_make(bank: ParaphraseBank, sentence: str) -> bool:
    """Whether ``sentence`` is one the bank can produce: a variant template of some frame filled with object
    names (any object's variants) of the bank."""
    names = {v.lower() for vs in bank.objects.values() for v in vs}
    target = " ".join(sentence.split()).lower()
    for frame in bank.frames:
        for template in frame.variants:
            regex = "^" + _SLOT_RE.sub("(.+)", re.escape(" ".join(template.split()).lower())) + "$"
            m = re.match(regex, target)
            if m and all(g in names for g in m.groups()):
                return True
    return False


def holdout_phrasings(split: BankSplit, actions: list[str], per_action: int, seed: int = 0) -> dict[str, list[str]]:
    """Up to ``per_action`` sentences per action made from the held-out half only and which the training half
    cannot make: a `--texts` file (conditionnet.evaluation.texts) of wordings no model trained on the training
    half has seen. Actions the bank does not cover are left out."""
    out: dict[str, list[str]] = {}
    for i, action in enumerate(actions):
        if not split.eval.covers(action):
            continue
        rng = np.random.default_rng([seed, i])
        pool = [s for s in split.eval.enumerate(action, 50 * per_action, rng) if s != action]
        rng.shuffle(pool)
        picked = [s for s in pool if not can_make(split.train, s)][:per_action]
        if picked:
            out[action] = picked
    return out
