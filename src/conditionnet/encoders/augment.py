"""Image augmentation before the frozen encoder: augmented *views* of cached frames.

The backbone is frozen and its tokens are cached, so augmenting during training would mean running the
backbone at every step. Instead `conditionnet features DATA --augment-views K` caches K extra token sets,
each of the frames seen through a random change of look, and training (`features.augment_views`) swaps a
clean frame for one of its views with probability `features.augment_prob`.

A view changes what a new camera, scene or light changes and leaves what the label depends on:

- geometry: scale 0.85-1.15, shift up to 8 % of the side, rotation up to 5 degrees (a camera mounted a
  little differently; mirror images are left out: left and right matter to a robot);
- colour: brightness x0.55-1.45, contrast x0.7-1.3, saturation x0.5-1.5, hue rotated up to 0.1 turn,
  each channel's gain x0.9-1.1 (other objects and table colours, other lamps);
- clutter: up to 3 solid boxes of random colour, each 2-6 % of the image (distractor objects);
- sensor noise: Gaussian, sigma up to 0.02.

The ranges are fixed here, chosen as common photometric and geometric augmentation strengths before any
held-out look was measured; `AUGMENT_VERSION` is part of the cache key, so changing them never reuses the
tokens of the old views.

Every draw is seeded from the frame's own pixels and the view number, so a view's tokens depend only on the
pixels, like the clean cache's: a frame shared by two datasets gets the same view in both, and a rebuilt
cache is identical.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

#: Bump when the augmentation changes: it is part of the views' cache keys. 2 is taken (a colour-region
#: repaint whose views may be cached somewhere; docs/results.md, "Looks"): the next change is 3.
AUGMENT_VERSION = 1


def _frame_rng(frame: torch.Tensor, view: int) -> np.random.Generator:
    digest = hashlib.blake2b(frame.contiguous().numpy().tobytes(), digest_size=8).digest()
    return np.random.default_rng([int.from_bytes(digest, "little"), int(view), AUGMENT_VERSION])


def _geometry(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Scale, shift and rotate the (3, H, W) image about its centre; the border pixels fill the gaps."""
    scale = rng.uniform(0.85, 1.15)
    angle = math.radians(rng.uniform(-5.0, 5.0))
    tx, ty = rng.uniform(-0.16, 0.16, size=2)  # 8 % of the side in grid units of [-1, 1]
    cos, sin = math.cos(angle) / scale, math.sin(angle) / scale
    theta = torch.tensor([[cos, -sin, tx], [sin, cos, ty]], dtype=torch.float32)[None]
    grid = F.affine_grid(theta, [1, *x.shape], align_corners=False)
    return F.grid_sample(x[None], grid, mode="bilinear", padding_mode="border", align_corners=False)[0]


def _colour(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    x = x * float(rng.uniform(0.55, 1.45))
    mean = x.mean()
    x = (x - mean) * float(rng.uniform(0.7, 1.3)) + mean
    grey = (0.299 * x[0] + 0.587 * x[1] + 0.114 * x[2])[None]
    x = grey + (x - grey) * float(rng.uniform(0.5, 1.5))
    x = _rotate_hue(x, rng.uniform(-0.1, 0.1) * 2 * math.pi)
    gains = torch.tensor(rng.uniform(0.9, 1.1, size=3), dtype=torch.float32)[:, None, None]
    return x * gains


def _rotate_hue(x: torch.Tensor, angle: float) -> torch.Tensor:
    """Rotate the chroma of RGB pixels about the grey axis by ``angle`` radians (YIQ rotation)."""
    to_yiq = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    m = torch.linalg.inv(to_yiq) @ rot @ to_yiq
    return torch.einsum("ij,jhw->ihw", m, x)


def _clutter(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    _, h, w = x.shape
    for _ in range(int(rng.integers(0, 4))):
        area = rng.uniform(0.02, 0.06) * h * w
        aspect = rng.uniform(0.5, 2.0)
        bh = max(1, min(h, round(math.sqrt(area * aspect))))
        bw = max(1, min(w, round(math.sqrt(area / aspect))))
        top, left = int(rng.integers(0, h - bh + 1)), int(rng.integers(0, w - bw + 1))
        x[:, top : top + bh, left : left + bw] = torch.tensor(rng.uniform(0, 1, size=3), dtype=x.dtype)[:, None, None]
    return x


def augment_frame(frame: torch.Tensor, view: int) -> torch.Tensor:
    """One uint8 HxWx3 frame seen through view ``view`` (>= 1): a uint8 HxWx3 frame of the same size."""
    if view < 1:
        raise ValueError(f"augmented views are numbered from 1, got {view}")
    rng = _frame_rng(frame, view)
    x = frame.permute(2, 0, 1).float().div(255.0)
    x = _geometry(x, rng)
    x = _colour(x, rng).clamp(0.0, 1.0)
    x = _clutter(x, rng)
    x = x + torch.from_numpy(rng.normal(0.0, rng.uniform(0.0, 0.02), size=x.shape).astype(np.float32))
    return x.clamp(0.0, 1.0).mul(255.0).round().to(torch.uint8).permute(1, 2, 0).contiguous()


def view_sheet(frames: Sequence[np.ndarray], views: int, gap: int = 4) -> np.ndarray:
    """A uint8 image of one row per frame: the clean frame, then its views 1..``views``, on white.

    Cells are as large as the largest frame, so cameras of different sizes share a sheet."""
    if not frames or views < 1:
        raise ValueError("a view sheet needs at least one frame and one view")
    h = max(np.asarray(f).shape[0] for f in frames)
    w = max(np.asarray(f).shape[1] for f in frames)
    sheet = np.full((len(frames) * (h + gap) - gap, (views + 1) * (w + gap) - gap, 3), 255, dtype=np.uint8)
    for row, frame in enumerate(frames):
        clean = torch.from_numpy(np.ascontiguousarray(frame, dtype=np.uint8))
        for col, image in enumerate([clean] + [augment_frame(clean, v) for v in range(1, views + 1)]):
            top, left = row * (h + gap), col * (w + gap)
            sheet[top : top + image.shape[0], left : left + image.shape[1]] = image.numpy()
    return sheet


class AugmentedEncoder:
    """``encoder`` fed view ``view`` of every frame: the same tokens' shape, its own cache key.

    It stands in for the encoder wherever a cache is built or opened (`FeatureCache.build` / `open`), so the
    views live beside the clean tokens under DATA/features/ with every guarantee of the cache (resumable,
    content-addressed, shared between datasets).
    """

    def __init__(self, encoder, view: int):
        if view < 1:
            raise ValueError(f"augmented views are numbered from 1, got {view}")
        self.encoder = encoder
        self.view = int(view)

    def __getattr__(self, name: str):
        # name, dim, image_size, num_tokens, weights_sha256, dtype, source, ...: the wrapped encoder's
        # (never for dunders or before __init__ ran: unpickling looks attributes up on an empty object)
        if name.startswith("__") or name in ("encoder", "view"):
            raise AttributeError(name)
        return getattr(self.encoder, name)

    @property
    def cache_key(self) -> str:
        return f"{self.encoder.cache_key}-aug{AUGMENT_VERSION}-view{self.view}"

    def describe(self) -> dict:
        return {**self.encoder.describe(), "cache_key": self.cache_key, "augment": self.augment_info()}

    def augment_info(self) -> dict:
        return {"version": AUGMENT_VERSION, "view": self.view}

    def encode(self, images, batch_size: int = 32) -> torch.Tensor:
        from conditionnet.encoders.image import _as_uint8_batch

        frames = [augment_frame(f, self.view) for f in _as_uint8_batch(images)]
        return self.encoder.encode(frames, batch_size=batch_size)

    def __repr__(self) -> str:
        return f"AugmentedEncoder({self.cache_key})"


def frame_selected(episode_id: str, camera: str, frame: int, fraction: float) -> bool:
    """Whether the frame is among the ``fraction`` of frames that get augmented views (a fixed choice)."""
    if fraction >= 1.0:
        return True
    digest = hashlib.blake2b(f"{episode_id}/{camera}/{frame}".encode(), digest_size=4).digest()
    return int.from_bytes(digest, "little") / 2**32 < fraction
