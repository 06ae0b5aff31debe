"""TP-VQA settings as a typed dataclass (the skills and questions are in modeling_tp_vqa.py)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class TPVQAConfig:
    model_type: str = "tp_vqa"
    model_path: str | None = None  # a transformers VQA directory (ViLT or BLIP); none -> row not run
    batch_size: int = 16

    def to_dict(self) -> dict:
        return asdict(self)
