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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from conditionnet.fileio import write_text_atomic
from conditionnet.text.paraphrases import ParaphraseBank, VerbFrame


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
