"""A first paraphrase bank for a new suite, from the suite's own vocabulary (`conditionnet data paraphrases`).

Each action sentence becomes a verb-frame template by putting slots where its objects are ("pour juice into
cup" with objects [juice, cup] -> "pour {0} into {1}"); actions with the same template share one frame. The
variants are that template with articles ("pour the {0} into the {1}") and with the verb replaced by common
synonyms (`VERB_SYNONYMS`), with and without articles. Objects start with no variants. The result is a
starting point to extend by hand; training applies the meaning check to it like to any bank
(`ParaphraseBank.checked`), so variants too far from the original sentence are dropped.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import yaml

from .paraphrases import ParaphraseBank

#: Other wordings of common manipulation verbs (a verb not listed keeps its own word).
VERB_SYNONYMS: dict[str, tuple[str, ...]] = {
    "pick up": ("lift", "grab", "grasp", "take"),
    "place": ("put", "set", "lay"),
    "put": ("place", "set"),
    "pour": ("tip", "empty"),
    "wipe": ("clean", "wipe down"),
    "push": ("shove", "slide"),
    "pull": ("drag", "draw"),
    "open": ("pull open",),
    "close": ("shut",),
    "stack": ("pile",),
    "insert": ("put", "slot"),
    "cut": ("slice",),
    "stir": ("mix",),
    "turn on": ("switch on",),
    "turn off": ("switch off",),
}


@dataclass(frozen=True)
class VocabularyAction:
    """What the starter bank reads of a suite action (`conditionnet.suites.SuiteAction` has these fields)."""

    text: str
    verb: str
    objects: tuple[str, ...]


def action_template(text: str, objects: Sequence[str]) -> str:
    """The sentence with a slot `{i}` at the first occurrence of object i (objects not in it get none)."""
    template, slot = text, 0
    for obj in objects:
        pattern = rf"\b{re.escape(obj)}\b"
        if re.search(pattern, template):
            template = re.sub(pattern, f"{{{slot}}}", template, count=1)
            slot += 1
    return template


def _with_articles(template: str) -> str:
    return re.sub(r"\{(\d+)\}", r"the {\1}", template)


def frame_variants(template: str, verb: str) -> list[str]:
    """The template with articles, and with the verb's synonyms (with and without articles)."""
    out = [_with_articles(template)]
    if verb and (template == verb or template.startswith(verb + " ")):
        rest = template[len(verb) :]
        for synonym in VERB_SYNONYMS.get(verb, ()):
            out += [synonym + rest, synonym + _with_articles(rest)]
    return [v for v in dict.fromkeys(out) if v != template]


def starter_bank(name: str, actions: Sequence[VocabularyAction], objects: Sequence[str] = ()) -> dict:
    """The bank (as the YAML mapping `ParaphraseBank.from_dict` reads) for a suite's actions and objects."""
    frames: dict[str, dict] = {}
    for a in actions:
        template = action_template(a.text, a.objects)
        frames.setdefault(template, {"verb": a.verb or a.text, "template": template, "variants": []})
        frames[template]["variants"] = frame_variants(template, a.verb)
    names = list(dict.fromkeys([*objects, *(o for a in actions for o in a.objects)]))
    return {"name": name, "verbs": list(frames.values()), "objects": {o: [] for o in names}}


def check_covers(bank: dict, actions: Sequence[VocabularyAction]) -> None:
    """Every action must parse back into its own frame and objects; ValueError naming the first that does not."""
    parsed = ParaphraseBank.from_dict(bank, f"starter bank {bank.get('name')!r}")
    for a in actions:
        hit = parsed.parse(a.text)
        if hit is None or hit[0].template != action_template(a.text, a.objects):
            raise ValueError(
                f"action {a.text!r}: its template {action_template(a.text, a.objects)!r} does not parse back "
                "(another frame matches it first); give the action distinct wording or objects"
            )


def dump_bank(bank: dict, suite_source: str) -> str:
    """The YAML text of a starter bank, headed by how it was made and how to extend it."""
    header = (
        f"# Paraphrase bank for suite {bank['name']!r}, started from {suite_source} by `conditionnet data paraphrases`.\n"
        "# verbs: one frame per action wording; `template` has object slots {0}, {1}; add more `variants`.\n"
        "# objects: add other names for each object. Training drops variants too far from the original\n"
        "# sentence (the meaning check, `data.min_cosine_verb` / `data.min_cosine_object`).\n"
    )
    return header + yaml.safe_dump(bank, sort_keys=False, allow_unicode=True, width=120)
