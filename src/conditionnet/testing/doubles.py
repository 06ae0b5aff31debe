"""Stand-ins for the frozen encoders, for tests and throughput benchmarks: no weights, deterministic.

`SyntheticTokens` replaces a feature cache (`features.source=synthetic`), `HashTextEncoder` the text encoder
(`features.text_encoder=hash`). Neither is for real training: they make conditions learnable from noise so
that the pipeline around the model can be tested and timed at the real tensor sizes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import torch

from conditionnet.datasets import Dataset


def _hash_seed(*parts) -> int:
    return int.from_bytes(hashlib.blake2b("/".join(map(str, parts)).encode(), digest_size=8).digest(), "little")


class SyntheticTokens:
    """Label-dependent random tokens for tests and throughput benchmarks, never for real training.

    A frame's tokens are unit noise plus one fixed random pattern per (action, phase label) of every
    segment the frame belongs to, so a frame's tokens depend only on the frame (overlapping post/pre
    frames of consecutive actions share them) and conditions are learnable from them.
    """

    def __init__(self, ds: Dataset, num_tokens: int = 257, dim: int = 384, signal: float = 1.0, seed: int = 0):
        self.ds, self.num_tokens, self.dim, self.signal, self.seed = ds, num_tokens, dim, signal, seed
        self._patterns: dict[tuple, torch.Tensor] = {}

    def _pattern(self, *key) -> torch.Tensor:
        if key not in self._patterns:
            g = torch.Generator().manual_seed(_hash_seed(self.seed, "pattern", *key) % (2**63))
            self._patterns[key] = torch.randn(self.num_tokens, self.dim, generator=g)
        return self._patterns[key]

    def tokens(self, episode_id: str, camera: str, frame: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(_hash_seed(self.seed, episode_id, camera, frame) % (2**63))
        x = torch.randn(self.num_tokens, self.dim, generator=g)
        for seg in self.ds.meta(episode_id).segments:
            phase = seg.phase_of(frame)
            if phase == "pre":
                x += self.signal * self._pattern(seg.action, "pre", seg.precondition_met)
            elif phase == "post":
                x += self.signal * self._pattern(seg.action, "post", seg.success)
            elif phase == "core":
                x += self.signal * self._pattern(seg.action, "core")
        return x.to(torch.float16)


class HashTextEncoder:
    """Deterministic pseudo-embeddings per string (unit norm) for tests and benchmarks only.

    Words map to fixed random vectors and a sentence is their normalised sum, so sentences sharing
    words are similar, like a (very poor) bag-of-words encoder. Selected with features.text_encoder=hash.
    """

    name = "hash"
    source = "hash (tests only)"

    def __init__(self, dim: int = 384):
        self.dim = dim
        self.cache_key = f"hash-d{dim}"

    def encode(self, texts: Sequence[str]) -> torch.Tensor:
        out = torch.zeros(len(texts), self.dim)
        for i, text in enumerate(texts):
            for word in text.lower().split():
                g = torch.Generator().manual_seed(_hash_seed("word", word) % (2**63))
                out[i] += torch.randn(self.dim, generator=g)
        return torch.nn.functional.normalize(out, dim=-1)
