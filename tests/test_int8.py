"""onnxruntime backbone: fp32 export vs torch, int8 static quantization, its cache and cache key."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from conditionnet.encoders import ImageEncoder, VisionTransformer, ViTConfig, int8
from conditionnet.hardware import CpuInfo


def _tiny_base(seed=0) -> ImageEncoder:
    # layerscale 1: with DINOv2's 1e-5 a random block barely touches the residual stream, and a broken
    # quantized block would go unnoticed. 56 px on a 6x6 trained grid exercises the position resampling.
    torch.manual_seed(seed)
    cfg = ViTConfig(name="tiny", dim=64, depth=2, num_heads=2, pos_grid=6, image_size=56, layerscale_init=1.0)
    return ImageEncoder(VisionTransformer(cfg), source="test", dtype="fp32")


def _frames(n, seed):
    """Smooth coloured frames with some noise: closer to camera images than pure noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:56, 0:56] / 56.0
    out = []
    for _ in range(n):
        a, b, c = rng.uniform(0, 6, 3)
        img = np.stack([np.sin(a * xx + b * yy), np.cos(b * xx - c * yy), np.sin(c * (xx + yy))], -1)
        img = 127.5 * (img + 1) + rng.normal(0, 12, img.shape)
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def test_fp32_export_matches_torch(tmp_path):
    base = _tiny_base()
    enc = int8.build_onnx_encoder(base, "fp32", cache_root=tmp_path, threads=1)
    frames = _frames(3, seed=5)
    agree = int8.token_agreement(enc.encode(frames), base.encode(frames))
    assert agree["rel_l2"] < 1e-4, agree
    assert enc.cache_key == base.cache_key  # the same tokens, so the same features
    assert enc.num_tokens == 17 and enc.dim == 64 and enc.image_size == 56 and enc.threads == 1
    with pytest.raises(ValueError, match="exported for"):
        enc.forward_preprocessed(torch.zeros(1, 3, 28, 28))


def test_int8_close_to_fp32_keyed_and_cached(tmp_path, monkeypatch):
    base = _tiny_base()
    calibration = int8.as_calibration(_frames(6, seed=1))
    recipe = int8.QuantRecipe(weights="u8")
    enc = int8.build_onnx_encoder(base, "int8", calibration, recipe, cache_root=tmp_path)
    held_out = _frames(4, seed=2)
    ref = base.encode(held_out)
    tokens = enc.encode(held_out, batch_size=3)
    assert tokens.shape == ref.shape and tokens.dtype == torch.float32
    agree = int8.token_agreement(tokens, ref)
    assert agree["rel_l2"] < 0.05 and agree["cos_mean"] > 0.99, agree
    # the bound catches a broken graph: a block without its attention branch is far outside it
    broken = VisionTransformer(base.config)
    broken.load_state_dict(base.model.state_dict())
    with torch.no_grad():
        broken.blocks[1].ls1.gamma.zero_()
        assert int8.token_agreement(tokens, broken(base.preprocess(held_out)))["rel_l2"] > 0.05

    assert enc.dtype == "int8" and "int8" in enc.cache_key and calibration.digest[:12] in enc.cache_key
    assert enc.cache_key != base.cache_key
    d = enc.describe()
    assert d["calibration"]["frames"] == 6 and d["quantization"]["weights"] == "u8" and d["dtype"] == "int8"
    assert d["num_parameters"] == base.num_parameters and d["weights_sha256"] == base.weights_sha256

    # the second build loads the cached model instead of quantizing again
    mtime = enc.onnx_path.stat().st_mtime_ns
    monkeypatch.setattr(int8, "quantize_onnx", lambda *a, **k: pytest.fail("quantized again"))
    again = int8.build_onnx_encoder(base, "int8", calibration, recipe, cache_root=tmp_path)
    assert again.onnx_path == enc.onnx_path and enc.onnx_path.stat().st_mtime_ns == mtime
    assert torch.equal(again.encode(held_out, batch_size=3), tokens)
    assert enc.onnx_path.with_suffix(".json").exists()
    # other calibration frames or another recipe name other models (and other features)
    other = int8.as_calibration(_frames(6, seed=3))
    assert int8.int8_onnx_path(base, recipe, other, tmp_path) != enc.onnx_path
    assert int8.int8_onnx_path(base, int8.QuantRecipe(weights="s8"), calibration, tmp_path) != enc.onnx_path
    assert not list(tmp_path.rglob("*.tmp*")) and not list(tmp_path.rglob(".quantize-*"))


def test_recipe_follows_the_cpu_and_validates():
    assert int8.default_recipe(CpuInfo(flags=frozenset({"avx512_vnni"}), torch_capability="AVX512")).weights == "s8"
    assert int8.default_recipe(CpuInfo(flags=frozenset({"avx2"}), torch_capability="AVX2")).weights == "u8"
    assert int8.QuantRecipe().digest != int8.QuantRecipe(fp32_blocks=(0,)).digest
    with pytest.raises(ValueError, match="weights"):
        int8.QuantRecipe(weights="s4")
    with pytest.raises(ValueError, match="layers"):
        int8.QuantRecipe(layers=("attn",))


def test_calibration_sources(tmp_path):
    with pytest.raises(FileNotFoundError, match="dataset.json"):
        int8.as_calibration(tmp_path)
    frames = _frames(2, seed=0)
    assert int8.as_calibration(frames).digest == int8.as_calibration(np.stack(frames)).digest
    assert int8.as_calibration(frames).digest != int8.as_calibration(frames[:1]).digest
    with pytest.raises(ValueError, match="uint8"):
        int8.as_calibration([f.astype(np.float32) for f in frames])


def test_dataset_calibration_takes_training_frames_of_every_camera(tmp_path):
    from conditionnet.datasets import Dataset
    from conditionnet.testing.toy import write_toy_dataset

    root = write_toy_dataset(tmp_path / "toy", episodes=4, size=32)
    train = set(Dataset(root).split()["train"])
    cal = int8.as_calibration(root)
    assert len(cal) == int8.DEFAULT_CALIBRATION_FRAMES and cal.frames[0].shape == (32, 32, 3)
    assert cal.source.startswith("dataset:") and cal.digest == int8.dataset_calibration(root).digest
    # every frame comes from a training episode, and both cameras are used (the side view is the front mirrored)
    ds = Dataset(root)
    frames_of = {(eid, cam): list(ds.iter_frames(eid, cam)) for eid in train for cam in ds.meta(eid).cameras}
    found = [
        {cam for (_, cam), frames in frames_of.items() if any(np.array_equal(f, g) for g in frames)} for f in cal.frames
    ]
    assert all(found) and set().union(*found) == {"front", "side"}
    assert int8.dataset_calibration(root, 4, seed=1).digest != int8.dataset_calibration(root, 4, seed=2).digest


def test_sim_frames_render_the_task():
    pytest.importorskip("pybullet")
    from conditionnet.sim.frames import sim_frames

    frames = sim_frames(3, seed=0, frames_per_scene=2, image_size=(32, 32))
    assert len(frames) == 3 and all(f.shape == (32, 32, 3) and f.dtype == np.uint8 for f in frames)
    assert frames[0].std() > 5  # a rendered scene, not a blank image
