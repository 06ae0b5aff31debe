"""Where a `transformers` VQA model for TP-VQA is on disk (never downloaded)."""

from __future__ import annotations

import os
from pathlib import Path


def find_vqa(path: str | os.PathLike | None) -> tuple[Path | None, str]:
    """(directory, "") for the first of `path`, $CONDITIONNET_VQA_MODEL and the Hugging Face cache that
    holds a model, else (None, reason listing where it looked)."""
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
