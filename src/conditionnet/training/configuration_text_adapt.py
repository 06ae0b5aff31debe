"""Settings of the text-encoder adaptation (`conditionnet data adapt-text`, `conditionnet.training.text_adapt`).

Torch-free, so the command line can show the defaults without loading torch.
"""

from __future__ import annotations

from dataclasses import dataclass


class TextAdaptError(ValueError):
    """A setting or input of the adaptation is unusable; the message names it and the fix."""


#: what the adaptation optimises: "contrast" pulls each action's wordings together (a new embedding space, so a
#: model is trained on it: features.text_path); "canonical" moves each wording onto the unadapted encoder's
#: embedding of its action's canonical sentence (the space a model trained on that encoder already reads, so it
#: serves such a model as it is: features.text_normaliser)
OBJECTIVES = ("contrast", "canonical")


@dataclass(frozen=True)
class TextAdaptConfig:
    encoder: str = "minilm"  # the sentence-transformers encoder adapted: minilm or mpnet
    objective: str = "contrast"  # one of OBJECTIVES
    lora_rank: int = 8  # rank of the LoRA adapter trained (a ~1 MB file); 0 fine-tunes every weight (~90 MB)
    steps: int = 200
    batch_size: int = 64  # sentences per step
    lr: float = 5e-4  # AdamW; a usual LoRA rate (a whole-encoder fine-tune, --lora-rank 0, wants about 2e-5)
    temperature: float = 0.1  # SupCon's (Khosla et al. report 0.1 as their best)
    per_action: int = 256  # distinct sentences per action, as training's data.max_paraphrases_per_action
    # share of each batch's sentences given a clause naming another action or its objects ("... next to the
    # cup", "... so you can wipe the table"), still labelled the action they started as (text_adapt.MIXES)
    mix_share: float = 0.0
    seed: int = 0
    # the bank's meaning check, as training's data.min_cosine_* (0 for both: every variant is kept)
    min_cosine_verb: float = 0.6
    min_cosine_object: float = 0.6

    def validate(self) -> None:
        cosine = "give a cosine in [0, 1] (0 keeps every variant)"
        checks = [
            ("--objective", self.objective, self.objective in OBJECTIVES, f"choose one of {', '.join(OBJECTIVES)}"),
            (
                "--lora-rank",
                self.lora_rank,
                self.lora_rank >= 0,
                "give a positive rank, or 0 to fine-tune every weight",
            ),
            ("--steps", self.steps, self.steps >= 1, "give at least 1"),
            (
                "--batch-size",
                self.batch_size,
                self.batch_size >= 2,
                "give at least 2 (the loss compares sentences of a batch)",
            ),
            ("--lr", self.lr, self.lr > 0, "give a positive learning rate"),
            ("--temperature", self.temperature, self.temperature > 0, "give a positive temperature"),
            ("--per-action", self.per_action, self.per_action >= 1, "give at least 1"),
            ("--mix-share", self.mix_share, 0.0 <= self.mix_share <= 1.0, "give a share in [0, 1]"),
            ("--min-cosine", self.min_cosine_verb, 0.0 <= self.min_cosine_verb <= 1.0, cosine),
            ("--min-cosine", self.min_cosine_object, 0.0 <= self.min_cosine_object <= 1.0, cosine),
        ]
        for option, value, ok, fix in checks:
            if not ok:
                raise TextAdaptError(f"{option}: {value} is not usable; {fix}")
