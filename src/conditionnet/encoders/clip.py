"""Frozen CLIP (`transformers.CLIPModel`) from disk: unit-norm image and text embeddings for CLIP+MLP.

CLIP comes from a local directory or the Hugging Face cache, never downloaded; `find_clip` says where
it looked when there is none.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

CLIP_REPO = "openai/clip-vit-base-patch32"


def find_clip(path: str | os.PathLike | None = None) -> tuple[Path | None, str]:
    """(directory, "") when CLIP weights are on disk, else (None, reason listing where it looked)."""
    looked = []
    if path:
        p = Path(path).expanduser()
        if (p / "config.json").exists():
            return p, ""
        looked.append(f"{p} (no config.json)")
    else:
        looked.append("clip_path (not set)")
    try:
        from huggingface_hub import snapshot_download

        p = Path(snapshot_download(CLIP_REPO, local_files_only=True))
        if (p / "config.json").exists():
            return p, ""
    except Exception:  # noqa: BLE001 - not in the cache is the normal offline case
        pass
    looked.append(f"{CLIP_REPO} in the Hugging Face cache (not found)")
    return None, "no CLIP weights on disk; looked in " + "; ".join(looked)


class ClipFeatures:
    """Frozen CLIP towers: unit-norm image and text embeddings (projection space)."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu"):
        from transformers import CLIPImageProcessor, CLIPModel, CLIPTokenizerFast

        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        self.path = Path(path)
        self.model = CLIPModel.from_pretrained(str(path), local_files_only=True).eval().requires_grad_(False)
        self.model.to(device)
        self.device = torch.device(device)
        self.tokenizer = CLIPTokenizerFast.from_pretrained(str(path), local_files_only=True)
        self.image_processor = CLIPImageProcessor.from_pretrained(str(path), local_files_only=True)
        self.dim = int(self.model.config.projection_dim)
        self.max_length = int(self.model.config.text_config.max_position_embeddings)

    @property
    def name(self) -> str:
        return f"clip:{self.path.name}"

    def vision_parameters(self) -> int:
        """What runs every timestep: the vision tower and its projection (text is embedded once)."""
        m = self.model
        return sum(p.numel() for p in m.vision_model.parameters()) + sum(
            p.numel() for p in m.visual_projection.parameters()
        )

    @torch.inference_mode()
    def encode_images(self, frames: Sequence[np.ndarray], batch_size: int = 32) -> torch.Tensor:
        out = []
        for i in range(0, len(frames), batch_size):
            pixels = self.image_processor(images=list(frames[i : i + batch_size]), return_tensors="pt")["pixel_values"]
            emb = self.model.get_image_features(pixel_values=pixels.to(self.device))
            emb = getattr(emb, "pooler_output", emb)  # newer transformers return an output object
            out.append(torch.nn.functional.normalize(emb.float(), dim=-1).cpu())
        return torch.cat(out) if out else torch.empty(0, self.dim)

    @torch.inference_mode()
    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        batch = self.tokenizer(
            list(texts), padding=True, truncation=True, max_length=self.max_length, return_tensors="pt"
        )
        emb = self.model.get_text_features(
            input_ids=batch["input_ids"].to(self.device), attention_mask=batch["attention_mask"].to(self.device)
        )
        emb = getattr(emb, "pooler_output", emb)
        return torch.nn.functional.normalize(emb.float(), dim=-1).cpu()
