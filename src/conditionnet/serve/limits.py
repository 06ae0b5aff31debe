"""What the service accepts: every bound on a request in one typed place (`conditionnet serve` options set them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class ServeLimits:
    max_body_bytes: int = 8 * 1024 * 1024  # one request body, base64 included
    max_pixels: int = 4096 * 4096  # width x height of one image, checked before its pixels are decoded
    # longer side / shorter side: the backbone scales the shorter side to 224 px, so a 1 x 10^6 strip would
    # become 224 x 2.2e8 pixels
    max_aspect: float = 16.0
    max_images: int = 16  # images per /v1/conditions request
    max_actions: int = 32  # action sentences per request or stream
    max_action_chars: int = 200  # characters per action sentence
    max_streams: int = 16  # open streams; idle ones are closed first when a new one needs room
    stream_idle_s: float = 600.0  # a stream without frames for this long may be closed for a new one
    max_waiting: int = 4  # /v1/conditions requests waiting for the model at once; more are answered 429
    window: int = 8  # default consecutive mismatching frames for an anomaly (a stream may set its own)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if value <= 0:
                raise ValueError(f"ServeLimits.{name} must be > 0, got {value}")

    def to_dict(self) -> dict:
        return asdict(self)
