"""CLIP+MLP hyper-parameters as a typed dataclass."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any


@dataclass
class ClipMLPConfig:
    model_type: str = "clip_mlp"
    image_dim: int = 512  # CLIP ViT-B/32 projection width
    text_dim: int = 512
    hidden: int = 512
    depth: int = 2
    dropout: float = 0.1
    num_classes: int = 3

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ClipMLPConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
        return cls(**data)
