"""TP-VQA baseline (Kawaharazuka et al.): anomaly detection as visual question answering, no training.

Each skill has PDDL-style preconditions and effects; each predicate has a yes/no question template.
For a frame and an action, every precondition and effect question is asked to a VQA model
(`transformers`, e.g. ViLT `ViltForQuestionAnswering`, loaded from disk only; `conditionnet.encoders.vqa`
finds one). A literal holds when the answer matches its truth value ("yes" for `(holding bottle)`,
"no" for `(not (holding bottle))`).

Frame condition: `effect` if all effect literals hold, else `precondition` if all precondition literals
hold, else `unsatisfied`. Anomaly: the same monitor rule as every other row (`conditionnet.anomaly`) on those
frame predictions. The paper used ViLBERT through AllenNLP; that stack does not exist here, so any
`transformers` VQA model stands in (docs/baselines.md).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED

#: predicate name -> yes/no question; {0}, {1} are the predicate's arguments.
QUESTIONS: dict[str, str] = {
    "holding": "Is the robot holding the {0}?",
    "on": "Is the {0} on the {1}?",
    "in": "Is there {0} in the {1}?",
    "clean": "Is the {0} clean?",
    "visible": "Is there a {0} in the picture?",
    "upright": "Is the {0} standing upright?",
}

#: Skill templates (regular expressions over the canonical action text) with their PDDL-style
#: preconditions and effects; "?1"/"?2" are the action's objects, `False` means `(not ...)`.
SKILLS: tuple[tuple[str, tuple, tuple], ...] = (
    (r"pick up (?P<o1>.+)", (("visible", ("?1",), True), ("holding", ("?1",), False)), (("holding", ("?1",), True),)),
    (
        r"pour (?P<o1>.+) into (?P<o2>.+)",
        (("visible", ("?2",), True), ("in", ("?1", "?2"), False)),
        (("in", ("?1", "?2"), True), ("upright", ("?2",), True)),
    ),
    (
        r"place (?P<o1>.+) on (?P<o2>.+)",
        (("holding", ("?1",), True),),
        (("on", ("?1", "?2"), True), ("holding", ("?1",), False)),
    ),
    (
        r"put (?P<o1>.+) (?P<rel>in|on) (?P<o2>.+)",
        (("holding", ("?1",), True),),
        (("?rel", ("?1", "?2"), True), ("holding", ("?1",), False)),
    ),
    (r"wipe (?P<o1>.+)", (("visible", ("cloth",), True), ("clean", ("?1",), False)), (("clean", ("?1",), True),)),
    (
        r"push (?P<o1>.+)",
        (("visible", ("?1",), True), ("upright", ("?1",), True)),
        (("visible", ("?1",), True), ("upright", ("?1",), True)),
    ),
)

Literal = tuple[str, tuple[str, ...], bool]


def _strip(obj: str) -> str:
    return re.sub(r"^(the|a|an)\s+", "", obj.strip())


def ground(action: str) -> tuple[list[Literal], list[Literal]]:
    """The action's grounded (preconditions, effects); ValueError for an action no skill matches."""
    text = " ".join(action.lower().split())
    for pattern, pre, eff in SKILLS:
        m = re.fullmatch(pattern, text)
        if m is None:
            continue
        groups = {k: _strip(v) for k, v in m.groupdict().items()}

        def sub(lits):
            out = []
            for name, args, truth in lits:
                name = groups["rel"] if name == "?rel" else name
                out.append((name, tuple(groups[f"o{a[1:]}"] if a.startswith("?") else a for a in args), truth))
            return out

        return sub(pre), sub(eff)
    raise ValueError(f"TP-VQA: no skill template matches action {action!r}; add one to tp_vqa.SKILLS")


def question(literal: Literal) -> str:
    name, args, _ = literal
    return QUESTIONS[name].format(*args)


def frame_condition(pre_ok: bool, eff_ok: bool) -> int:
    if eff_ok:
        return EFFECT
    if pre_ok:
        return PRECONDITION
    return UNSATISFIED


class VQAAnswerer:
    """Yes/no answers from a transformers VQA model: ViLT-style classifiers read the "yes" vs "no"
    logits; generative models (BLIP) decode an answer and compare it to "yes"."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu"):
        from transformers import AutoConfig, AutoProcessor

        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        self.path = Path(path)
        config = AutoConfig.from_pretrained(str(path), local_files_only=True)
        self.processor = AutoProcessor.from_pretrained(str(path), local_files_only=True)
        labels = {str(v).lower(): int(k) for k, v in (getattr(config, "id2label", None) or {}).items()}
        self.device = torch.device(device)
        if "yes" in labels and "no" in labels:
            from transformers import AutoModelForVisualQuestionAnswering

            self.model = AutoModelForVisualQuestionAnswering.from_pretrained(str(path), local_files_only=True)
            self.yes, self.no = labels["yes"], labels["no"]
            self.generative = False
        else:
            from transformers import BlipForQuestionAnswering

            self.model = BlipForQuestionAnswering.from_pretrained(str(path), local_files_only=True)
            self.generative = True
        self.model.eval().requires_grad_(False).to(self.device)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.model.parameters())

    @torch.inference_mode()
    def answer_yes(self, images: Sequence[np.ndarray], questions: Sequence[str]) -> list[bool]:
        """One image and one question per entry -> whether the answer is "yes"."""
        if not len(images):
            return []
        from PIL import Image

        pil = [Image.fromarray(np.asarray(im)) for im in images]
        batch = self.processor(images=pil, text=list(questions), return_tensors="pt", padding=True)
        batch = {k: v.to(self.device) for k, v in batch.items()}
        if not self.generative:
            logits = self.model(**batch).logits
            return (logits[:, self.yes] > logits[:, self.no]).tolist()
        ids = self.model.generate(**batch, max_new_tokens=3)
        texts = self.processor.batch_decode(ids, skip_special_tokens=True)
        return [t.strip().lower().startswith("yes") for t in texts]
