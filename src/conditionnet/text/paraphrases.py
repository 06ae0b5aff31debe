"""Paraphrase bank: alternative wordings of each action verb frame and each object name.

The paper had an LLM write 20 variants per action and object name, dropped those too far from the
original meaning and kept the originals; training then samples a random verb and object phrasing for
every triplet. Here the bank is a YAML file per suite: the one the suite file names (`paraphrases`), or the
packaged `conditionnet/suites/paraphrases/<suite>.yaml`. A bank for a new suite is started from the suite's
vocabulary with `conditionnet data paraphrases` (`conditionnet.text.starter`). The meaning check,
`ParaphraseBank.checked(text_encoder, ...)`, applies to every bank training loads: it drops every variant
whose cosine to the canonical sentence is below a threshold.

A bank file may start from another bank (`extends: NAME|FILE`, a packaged bank's name or a path relative to
the file) and list only what it adds: its variants are appended to the frame of the same template, its new
templates become new frames and its object names are added to the base's. The packaged
`bartending_normaliser.yaml` is such a file: wordings the shipped text normaliser learns that the shipped
model never trained on.

Verb variants are *templates* ("fill the {1} with {0}" for "pour {0} into {1}") so that reorderings stay
grammatical. An action that matches no template (a dataset from another suite) keeps its verb and only
has known object names replaced; if nothing matches it is used as is.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

log = logging.getLogger(__name__)

_ARTICLES = re.compile(r"\b(the|a|an|some)\s+(?=(the|a|an|some)\b)")
_SLOT = re.compile(r"\{(\d+)\}")


def tidy(text: str) -> str:
    """Collapse doubled determiners from filling "the {0}" with "the juice" and normalise spaces."""
    return " ".join(_ARTICLES.sub("", text).split())


def fill(template: str, objects: Sequence[str]) -> str:
    return tidy(_SLOT.sub(lambda m: objects[int(m.group(1))], template))


@dataclass(frozen=True)
class VerbFrame:
    """One action frame: canonical template (first of `variants`) and its alternative templates."""

    verb: str
    template: str
    variants: tuple[str, ...]  # includes the template itself, first

    @property
    def arity(self) -> int:
        return len({int(m) for m in _SLOT.findall(self.template)})

    def pattern(self) -> re.Pattern:
        parts = _SLOT.split(self.template)
        regex = ""
        for i, part in enumerate(parts):
            regex += re.escape(part) if i % 2 == 0 else rf"(?:the\s+)?(?P<o{part}>.+?)"
        return re.compile(rf"^{regex}$", re.IGNORECASE)


def _most_specific_first(frames: Iterable[VerbFrame]) -> tuple[VerbFrame, ...]:
    """Frames in parsing order: longest template text first, so "wipe {0} with {1}" wins over "wipe {0}"."""
    return tuple(sorted(frames, key=lambda f: -len(_SLOT.sub("", f.template))))


@dataclass(frozen=True)
class ParaphraseBank:
    name: str
    frames: tuple[VerbFrame, ...]
    objects: dict[str, tuple[str, ...]]  # each includes the original name, first
    dropped: dict[str, list[str]] = field(default_factory=dict)  # filled by checked()

    # ---- loading ------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, where: str = "paraphrase bank", partial: bool = False) -> ParaphraseBank:
        """A bank from its YAML mapping; `partial` (an `extends` file) lets 'verbs' or 'objects' be left out."""
        if not isinstance(data, dict) or not partial and ("verbs" not in data or "objects" not in data):
            raise ValueError(f"{where}: expected keys 'verbs' (list) and 'objects' (mapping)")
        frames = []
        for i, entry in enumerate(data.get("verbs") or []):
            try:
                template = " ".join(str(entry["template"]).split())
                variants = [template] + [" ".join(str(v).split()) for v in entry.get("variants", [])]
                frames.append(VerbFrame(str(entry.get("verb", template)), template, tuple(dict.fromkeys(variants))))
            except (KeyError, TypeError) as exc:
                raise ValueError(f"{where}: verbs[{i}] needs 'template' and 'variants' ({exc})") from None
        objects = {
            str(k): tuple(dict.fromkeys([str(k)] + [" ".join(str(v).split()) for v in (vs or [])]))
            for k, vs in dict(data.get("objects") or {}).items()
        }
        return cls(str(data.get("name", where)), _most_specific_first(frames), objects)

    @classmethod
    def load(cls, path: str | Path) -> ParaphraseBank:
        path = Path(path)
        with open(path, encoding="utf-8") as fh:
            return _bank_file(path, yaml.safe_load(fh))

    def extended(self, extra: ParaphraseBank, name: str | None = None) -> ParaphraseBank:
        """This bank with `extra`'s wordings added after its own (frames matched by template, objects by name)."""
        frames = {f.template: f for f in self.frames}
        for f in extra.frames:
            base = frames.get(f.template)
            variants = (*base.variants, *f.variants) if base else f.variants
            frames[f.template] = VerbFrame(base.verb if base else f.verb, f.template, tuple(dict.fromkeys(variants)))
        objects = dict(self.objects)
        for k, vs in extra.objects.items():
            objects[k] = tuple(dict.fromkeys((*objects.get(k, (k,)), *vs)))
        return ParaphraseBank(name or extra.name, _most_specific_first(frames.values()), objects)

    def digest(self) -> str:
        """sha256 of the bank's wordings (frames in parsing order, objects by name): equal for equal contents
        however the bank was given (packaged name, file, a file that `extends` another), so a record of what
        an adaptation drew from can be checked against a bank later."""
        content = {
            "verbs": [[f.template, list(f.variants)] for f in self.frames],
            "objects": {k: list(v) for k, v in sorted(self.objects.items())},
        }
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()

    # ---- parsing and sampling -----------------------------------------------------------------
    def parse(self, action: str) -> tuple[VerbFrame, list[str]] | None:
        action = " ".join(action.split())
        for frame in self.frames:
            m = frame.pattern().match(action)
            if m:
                return frame, [m.group(f"o{i}") for i in range(frame.arity)]
        return None

    def covers(self, action: str) -> bool:
        return self.parse(action) is not None

    def options(self, action: str) -> tuple[list[str], list[tuple[str, ...]]]:
        """(verb templates, object variant lists) for an action; falls back to the original words."""
        parsed = self.parse(action)
        if parsed is None:
            # Unknown frame: keep the sentence, swap known object names in place.
            words = sorted(self.objects, key=len, reverse=True)
            found = [w for w in words if re.search(rf"\b{re.escape(w)}\b", action)]
            template = action
            for i, w in enumerate(found):
                template = re.sub(rf"\b{re.escape(w)}\b", f"{{{i}}}", template, count=1)
            return [template.replace("{", "{{").replace("}", "}}") if not found else template], [
                self.objects[w] for w in found
            ]
        frame, objs = parsed
        return list(frame.variants), [self.objects.get(o, (o,)) for o in objs]

    def sample(self, action: str, rng: np.random.Generator) -> str:
        templates, objects = self.options(action)
        template = templates[int(rng.integers(len(templates)))]
        if not objects:
            return fill(template, []) if _SLOT.search(template) else tidy(template)
        return fill(template, [o[int(rng.integers(len(o)))] for o in objects])

    def enumerate(self, action: str, max_count: int, rng: np.random.Generator) -> list[str]:
        """Up to max_count distinct paraphrases of `action`, the canonical sentence first."""
        templates, objects = self.options(action)
        total = len(templates) * int(np.prod([len(o) for o in objects])) if objects else len(templates)
        out = {action: None}
        if total <= max_count:
            for t in templates:
                for combo in itertools.product(*objects):
                    out[fill(t, combo)] = None
        else:
            tries = 0
            while len(out) < max_count and tries < 20 * max_count:
                out[self.sample(action, rng)] = None
                tries += 1
        return list(out)[:max_count] if max_count > 0 else [action]

    # ---- meaning check ------------------------------------------------------------------------
    def checked(
        self,
        text_encoder,
        actions: Iterable[str],
        min_cosine_verb: float = 0.6,
        min_cosine_object: float = 0.6,
    ) -> ParaphraseBank:
        """Drop variants whose sentence embedding is too far from the canonical sentence.

        A verb variant is judged on the actions that use its frame (filled with their own objects); an
        object variant on the canonical actions that mention the object, with only that name replaced.
        Scores are mean cosines over those sentences. The originals are always kept.
        """
        actions = list(dict.fromkeys(" ".join(a.split()) for a in actions))
        parsed = {a: self.parse(a) for a in actions}
        dropped: dict[str, list[str]] = {}

        def cos(pairs: list[tuple[str, str]]) -> np.ndarray:
            emb_a = text_encoder.encode([p[0] for p in pairs])
            emb_b = text_encoder.encode([p[1] for p in pairs])
            num = (emb_a * emb_b).sum(-1)
            den = emb_a.norm(dim=-1) * emb_b.norm(dim=-1)
            return (num / den.clamp_min(1e-8)).numpy()

        frames = []
        for frame in self.frames:
            uses = [(a, p[1]) for a, p in parsed.items() if p is not None and p[0] is frame]
            if not uses:
                frames.append(frame)
                continue
            keep = [frame.template]
            for variant in frame.variants[1:]:
                score = float(cos([(fill(variant, objs), fill(frame.template, objs)) for _, objs in uses]).mean())
                if score >= min_cosine_verb:
                    keep.append(variant)
                else:
                    dropped.setdefault(f"verb:{frame.template}", []).append(f"{variant} ({score:.2f})")
            frames.append(replace(frame, variants=tuple(keep)))

        objects = {}
        for name, variants in self.objects.items():
            uses = [(p[0], p[1], i) for p in parsed.values() if p is not None for i, o in enumerate(p[1]) if o == name]
            keep = [name]
            for variant in variants[1:]:
                if uses:
                    pairs = []
                    for frame, objs, i in uses:
                        alt = list(objs)
                        alt[i] = variant
                        pairs.append((fill(frame.template, alt), fill(frame.template, objs)))
                else:
                    pairs = [(variant, name)]
                score = float(cos(pairs).mean())
                if score >= min_cosine_object:
                    keep.append(variant)
                else:
                    dropped.setdefault(f"object:{name}", []).append(f"{variant} ({score:.2f})")
            objects[name] = tuple(keep)
        for key, items in dropped.items():
            log.info("paraphrase check dropped %d variant(s) of %s: %s", len(items), key, "; ".join(items))
        return ParaphraseBank(self.name, tuple(frames), objects, dropped)

    def warn_uncovered(self, actions: Iterable[str]) -> list[str]:
        missing = sorted({a for a in actions if not self.covers(a)})
        if missing:
            log.warning(
                "paraphrase bank %r has no verb frame for %d action(s) (%s); their verbs stay as written",
                self.name,
                len(missing),
                ", ".join(missing),
            )
        return missing


def bundled_bank_path(suite: str) -> Path | None:
    try:
        path = resources.files("conditionnet") / "suites" / "paraphrases" / f"{suite}.yaml"
    except (ModuleNotFoundError, TypeError):
        return None
    return Path(str(path)) if path.is_file() else None


def _suite_bank(path: Path, data: dict) -> ParaphraseBank | None:
    """The bank a suite file names (`paraphrases`, relative to the file), else the packaged bank of its name."""
    named = data.get("paraphrases")
    if named:
        bank = Path(str(named))
        return ParaphraseBank.load(bank if bank.is_absolute() else path.parent / bank)
    return load_paraphrase_bank(str(data.get("name", path.stem)))


def _bank_file(path: Path, data, chain: tuple[Path, ...] = ()) -> ParaphraseBank:
    """The bank of a bank file's mapping `data`, on top of the bank it `extends` if it names one."""
    base_name = data.get("extends") if isinstance(data, dict) else None
    if not base_name:
        return ParaphraseBank.from_dict(data, str(path))
    extra = ParaphraseBank.from_dict(data, str(path), partial=True)
    where = f"{path}: extends {base_name!r}"
    base_path = Path(str(base_name))
    if base_path.suffix in (".yaml", ".yml"):
        base_path = base_path if base_path.is_absolute() else path.parent / base_path
        if not base_path.is_file():
            raise ValueError(
                f"{where}: no such bank file; give a packaged bank's name or a path relative to {path.parent}"
            )
    else:
        found = bundled_bank_path(str(base_name))
        if found is None:
            raise ValueError(f"{where}: no packaged bank of that name; give a packaged bank's name or a bank file")
        base_path = found
    if base_path.resolve() in chain or base_path.resolve() == path.resolve():
        raise ValueError(f"{where}: the banks extend each other in a loop; make one of them a full bank")
    base_data = yaml.safe_load(base_path.read_text(encoding="utf-8"))
    base = _bank_file(base_path, base_data, (*chain, path.resolve()))
    return base.extended(extra, str(data.get("name", path.stem)))


def load_paraphrase_bank(name_or_path: str | None) -> ParaphraseBank | None:
    """The bank for a suite name (shipped with the package), a bank YAML file, or a suite YAML file (the
    bank it names, else the packaged one of its name); None (with a warning) if there is none."""
    if not name_or_path:
        return None
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
        if isinstance(data, dict) and "actions" in data:  # a suite file (a bank has no actions)
            return _suite_bank(p, data)
        return _bank_file(p, data)
    path = bundled_bank_path(str(name_or_path))
    if path is None:
        log.warning(
            "no paraphrase bank for suite %r (looked for conditionnet/suites/paraphrases/%s.yaml); "
            "training uses the original action text. Start one with "
            "`conditionnet data paraphrases --suite SUITE.yaml --out BANK.yaml` (docs/suites.md)",
            name_or_path,
            name_or_path,
        )
        return None
    return ParaphraseBank.load(path)
