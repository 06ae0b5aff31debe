"""What every model config shares: a dataclass that writes itself as a dict and reads one back strictly."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any


class ModelConfig:
    """Mixin for a model's config dataclass: `to_dict()` and a `from_dict()` that refuses unknown keys."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
        return cls(**data)
