"""Name mapping between `transformers.Dinov2Model` and our `VisionTransformer`.

The official ``facebook/dinov2-small`` checkpoint is loaded with ``Dinov2Model.from_pretrained`` (the
code path any HF checkpoint takes) and its state dict is renamed into ours, so every weight source ends
in the same PyTorch module. ``export_transformers`` does the reverse (used by tests and by users who
want the converted weights as a regular HF directory).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from conditionnet.encoders.vit import VisionTransformer, ViTConfig

OFFICIAL_REPO = "facebook/dinov2-small"


def offline_env() -> None:
    """Never let transformers/huggingface_hub reach the network (defaults only; a user's value wins)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


def config_from_hf(hf_config) -> ViTConfig:
    if getattr(hf_config, "use_swiglu_ffn", False):
        raise ValueError("DINOv2 checkpoints with a SwiGLU MLP (ViT-g) are not supported")
    if getattr(hf_config, "num_register_tokens", 0):
        raise ValueError("DINOv2 checkpoints with register tokens are not supported")
    return ViTConfig(
        patch_size=int(hf_config.patch_size),
        dim=int(hf_config.hidden_size),
        depth=int(hf_config.num_hidden_layers),
        num_heads=int(hf_config.num_attention_heads),
        mlp_ratio=float(hf_config.mlp_ratio),
        layer_norm_eps=float(hf_config.layer_norm_eps),
        layerscale_init=float(hf_config.layerscale_value),
        pos_grid=int(hf_config.image_size) // int(hf_config.patch_size),
    )


# transformers >= 5 renamed the attention modules (and converts old checkpoints on load); checkpoints
# on disk, the ONNX export and older transformers use the left-hand names.
_RENAMES = (
    ("attention.attention.query.", "attention.q_proj."),
    ("attention.attention.key.", "attention.k_proj."),
    ("attention.attention.value.", "attention.v_proj."),
    ("attention.output.dense.", "attention.o_proj."),
)


def _to_legacy_names(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in sd.items():
        for old, new in _RENAMES:
            k = k.replace(new, old)
        out[k] = v
    return out


def hf_to_ours(sd: dict[str, torch.Tensor], depth: int) -> dict[str, torch.Tensor]:
    sd = _to_legacy_names({k.removeprefix("dinov2."): v for k, v in sd.items()})
    out = {
        "cls_token": sd["embeddings.cls_token"],
        "pos_embed": sd["embeddings.position_embeddings"],
        "patch_embed.proj.weight": sd["embeddings.patch_embeddings.projection.weight"],
        "patch_embed.proj.bias": sd["embeddings.patch_embeddings.projection.bias"],
        "norm.weight": sd["layernorm.weight"],
        "norm.bias": sd["layernorm.bias"],
    }
    for i in range(depth):
        L, b = f"encoder.layer.{i}", f"blocks.{i}"
        att = f"{L}.attention.attention"
        for ours, theirs in (
            ("norm1", "norm1"),
            ("norm2", "norm2"),
            ("attn.proj", "attention.output.dense"),
            ("mlp.fc1", "mlp.fc1"),
            ("mlp.fc2", "mlp.fc2"),
        ):
            out[f"{b}.{ours}.weight"] = sd[f"{L}.{theirs}.weight"]
            out[f"{b}.{ours}.bias"] = sd[f"{L}.{theirs}.bias"]
        for part in ("weight", "bias"):
            out[f"{b}.attn.qkv.{part}"] = torch.cat([sd[f"{att}.{p}.{part}"] for p in ("query", "key", "value")])
        out[f"{b}.ls1.gamma"] = sd[f"{L}.layer_scale1.lambda1"]
        out[f"{b}.ls2.gamma"] = sd[f"{L}.layer_scale2.lambda1"]
    return out


def ours_to_hf(sd: dict[str, torch.Tensor], depth: int) -> dict[str, torch.Tensor]:
    dim = sd["cls_token"].shape[-1]
    out = {
        "embeddings.cls_token": sd["cls_token"],
        "embeddings.mask_token": torch.zeros(1, dim),
        "embeddings.position_embeddings": sd["pos_embed"],
        "embeddings.patch_embeddings.projection.weight": sd["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": sd["patch_embed.proj.bias"],
        "layernorm.weight": sd["norm.weight"],
        "layernorm.bias": sd["norm.bias"],
    }
    for i in range(depth):
        L, b = f"encoder.layer.{i}", f"blocks.{i}"
        att = f"{L}.attention.attention"
        for ours, theirs in (
            ("norm1", "norm1"),
            ("norm2", "norm2"),
            ("attn.proj", "attention.output.dense"),
            ("mlp.fc1", "mlp.fc1"),
            ("mlp.fc2", "mlp.fc2"),
        ):
            out[f"{L}.{theirs}.weight"] = sd[f"{b}.{ours}.weight"]
            out[f"{L}.{theirs}.bias"] = sd[f"{b}.{ours}.bias"]
        for part in ("weight", "bias"):
            q, k, v = sd[f"{b}.attn.qkv.{part}"].chunk(3)
            out[f"{att}.query.{part}"], out[f"{att}.key.{part}"], out[f"{att}.value.{part}"] = q, k, v
        out[f"{L}.layer_scale1.lambda1"] = sd[f"{b}.ls1.gamma"]
        out[f"{L}.layer_scale2.lambda1"] = sd[f"{b}.ls2.gamma"]
    return out


def load_transformers_dir(path: str | os.PathLike) -> tuple[VisionTransformer, object]:
    """Load a Dinov2Model directory with transformers (offline) and return our module + the HF model."""
    offline_env()
    from transformers import Dinov2Model

    hf = Dinov2Model.from_pretrained(str(path), local_files_only=True).eval()
    config = config_from_hf(hf.config)
    model = VisionTransformer(config)
    model.load_state_dict(hf_to_ours(hf.state_dict(), config.depth), strict=True)
    return model.eval(), hf


def export_transformers(model: VisionTransformer, out_dir: str | os.PathLike) -> Path:
    """Write our weights as a regular `Dinov2Model` directory (config.json + model.safetensors).

    The tensors are written with the names official checkpoints use on disk, so loading the directory
    exercises exactly what loading ``facebook/dinov2-small`` does (including transformers' renaming).
    """
    from safetensors.torch import save_file
    from transformers import Dinov2Config

    c = model.config
    hf_config = Dinov2Config(
        hidden_size=c.dim,
        num_hidden_layers=c.depth,
        num_attention_heads=c.num_heads,
        mlp_ratio=int(c.mlp_ratio) if float(c.mlp_ratio).is_integer() else c.mlp_ratio,
        patch_size=c.patch_size,
        image_size=c.pos_grid * c.patch_size,
        layer_norm_eps=c.layer_norm_eps,
        layerscale_value=1.0,
        hidden_act="gelu",
        use_swiglu_ffn=False,
    )
    hf_config.architectures = ["Dinov2Model"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hf_config.save_pretrained(str(out))
    tensors = ours_to_hf({k: v.detach().contiguous() for k, v in model.state_dict().items()}, c.depth)
    save_file(
        {k: v.contiguous() for k, v in tensors.items()}, str(out / "model.safetensors"), metadata={"format": "pt"}
    )
    return out


def find_cached_official(repo_id: str = OFFICIAL_REPO) -> Path | None:
    """The snapshot directory of ``repo_id`` in the local HF cache, or None (never downloads)."""
    offline_env()
    try:
        from huggingface_hub import snapshot_download

        # Read the cache location at call time (huggingface_hub freezes it at import).
        p = Path(snapshot_download(repo_id, local_files_only=True, cache_dir=hf_cache_location()))
    except Exception:  # noqa: BLE001 - any failure means "not in the cache"
        return None
    return p if (p / "config.json").exists() else None


def hf_cache_location() -> str:
    if os.environ.get("HF_HUB_CACHE"):
        return os.environ["HF_HUB_CACHE"]
    if os.environ.get("HF_HOME"):
        return str(Path(os.environ["HF_HOME"]) / "hub")
    try:
        from huggingface_hub import constants

        return str(constants.HF_HUB_CACHE)
    except Exception:  # noqa: BLE001
        return "~/.cache/huggingface/hub"
