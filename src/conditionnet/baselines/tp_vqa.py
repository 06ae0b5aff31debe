"""TP-VQA baseline (Kawaharazuka et al.): anomaly detection as visual question answering, no training.

Each skill has PDDL-style preconditions and effects; each predicate has a yes/no question template.
For a frame and an action, every precondition and effect question is asked to a VQA model
(`transformers`, e.g. ViLT `ViltForQuestionAnswering`, loaded from disk only). A literal holds when the
answer matches its truth value ("yes" for `(holding bottle)`, "no" for `(not (holding bottle))`).

Frame condition: `effect` if all effect literals hold, else `precondition` if all precondition literals
hold, else `unsatisfied`. Anomaly: the same monitor rule as every other row (`conditionnet.anomaly`) on those
frame predictions. The paper used ViLBERT through AllenNLP; that stack does not exist here, so any
`transformers` VQA model stands in (docs/baselines.md).
"""

from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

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
    (r"pick up (?P<o1>.+)",
     (("visible", ("?1",), True), ("holding", ("?1",), False)),
     (("holding", ("?1",), True),)),
    (r"pour (?P<o1>.+) into (?P<o2>.+)",
     (("visible", ("?2",), True), ("in", ("?1", "?2"), False)),
     (("in", ("?1", "?2"), True), ("upright", ("?2",), True))),
    (r"place (?P<o1>.+) on (?P<o2>.+)",
     (("holding", ("?1",), True),),
     (("on", ("?1", "?2"), True), ("holding", ("?1",), False))),
    (r"put (?P<o1>.+) (?P<rel>in|on) (?P<o2>.+)",
     (("holding", ("?1",), True),),
     (("?rel", ("?1", "?2"), True), ("holding", ("?1",), False))),
    (r"wipe (?P<o1>.+)",
     (("visible", ("cloth",), True), ("clean", ("?1",), False)),
     (("clean", ("?1",), True),)),
    (r"push (?P<o1>.+)",
     (("visible", ("?1",), True), ("upright", ("?1",), True)),
     (("visible", ("?1",), True), ("upright", ("?1",), True))),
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


@dataclass
class TPVQAConfig:
    model_type: str = "tp_vqa"
    model_path: str | None = None  # a transformers VQA directory (ViLT or BLIP); none -> row not run
    batch_size: int = 16

    def to_dict(self) -> dict:
        return asdict(self)


def find_vqa(path: str | os.PathLike | None) -> tuple[Path | None, str]:
    looked = []
    candidates = [path] if path else []
    candidates.append(os.environ.get("CONDITIONNET_VQA_MODEL"))
    for c in candidates:
        if not c:
            continue
        p = Path(c).expanduser()
        if (p / "config.json").exists():
            return p, ""
        looked.append(f"{p} (no config.json)")
    for repo in ("dandelin/vilt-b32-finetuned-vqa", "Salesforce/blip-vqa-base"):
        try:
            from huggingface_hub import snapshot_download

            p = Path(snapshot_download(repo, local_files_only=True))
            if (p / "config.json").exists():
                return p, ""
        except Exception:  # noqa: BLE001 - not cached is the normal offline case
            pass
        looked.append(f"{repo} in the Hugging Face cache (not found)")
    if not path:
        looked.insert(0, "vqa_path / CONDITIONNET_VQA_MODEL (not set)")
    return None, "no VQA model on disk; looked in " + "; ".join(looked)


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


def predict_tp_vqa(ds, units, answerer: VQAAnswerer, batch_size: int = 16):
    """Frame predictions for every labelled frame of each (segment, camera) unit."""
    from tqdm import tqdm

    from .scoring import UnitPrediction

    out = []
    for eid, i, cam, seg in tqdm(list(units), desc="TP-VQA", unit="segment", leave=False):
        pre, eff = ground(seg.action)
        literals = pre + eff
        frames = sorted(seg.frame_labels())
        images = ds.read_frames(eid, cam, frames)
        asks = [(k, lit) for k in range(len(frames)) for lit in literals]
        answers: list[bool] = []
        for s in range(0, len(asks), batch_size):
            chunk = asks[s : s + batch_size]
            answers += answerer.answer_yes([images[k] for k, _ in chunk], [question(lit) for _, lit in chunk])
        holds = [ans == lit[2] for (_, lit), ans in zip(asks, answers)]
        n = len(literals)
        preds = {}
        for k, f in enumerate(frames):
            row = holds[k * n : (k + 1) * n]
            preds[f] = frame_condition(all(row[: len(pre)]), all(row[len(pre) :]))
        out.append(UnitPrediction(eid, i, cam, seg, preds))
    return out
