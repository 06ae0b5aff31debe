"""FINO-Net (RGB branch) hyper-parameters as a typed dataclass; the architecture is in modeling_fino_net.py."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass
class FinoNetConfig:
    model_type: str = "fino_net"
    image_size: int = 224  # the notebook's 224 x 224 crop
    in_channels: int = 3  # RGB branch
    filters: tuple[int, int, int] = (64, 128, 128)
    head_hidden: int = 1024
    dropout: float = 0.4
    num_frames: int = 8
    num_classes: int = 2
    batch_norm: bool = True

    def __post_init__(self) -> None:
        self.filters = tuple(int(f) for f in self.filters)
        if len(self.filters) != 3:
            raise ValueError(f"model.filters must list 3 block widths, got {self.filters}")
        if self.feature_side < 1:
            raise ValueError(f"model.image_size {self.image_size} is too small for three conv blocks (min 36)")

    @property
    def feature_side(self) -> int:
        """Spatial side after three (conv3, conv3, pool2) blocks: 224 -> 24."""
        s = self.image_size
        for _ in range(3):
            s = (s - 4) // 2
        return s

    def to_dict(self) -> dict:
        d = asdict(self)
        d["filters"] = list(self.filters)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> FinoNetConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
        return cls(**data)
