"""The fp32 backbone's runtime (torch or onnxruntime) is measured once per machine and gives the same tokens."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from conditionnet.encoders import ImageEncoder, VisionTransformer, ViTConfig, runtime
from conditionnet.encoders.int8 import OnnxImageEncoder


def _tiny(dtype="fp32") -> ImageEncoder:
    torch.manual_seed(0)
    cfg = ViTConfig(name="tiny", dim=64, depth=2, num_heads=2, pos_grid=6, image_size=56, layerscale_init=1.0)
    return ImageEncoder(VisionTransformer(cfg), source="test", dtype=dtype)


def _frames(n=2):
    return np.random.default_rng(1).integers(0, 256, (n, 56, 56, 3), dtype=np.uint8)


@pytest.mark.parametrize("winner", ["torch", "onnxruntime"])
def test_the_faster_runtime_is_chosen_once_and_gives_the_same_tokens(tmp_path, monkeypatch, winner):
    base = _tiny()
    fake = {"torch": 10.0, "onnxruntime": 5.0} if winner == "onnxruntime" else {"torch": 10.0, "onnxruntime": 9.9}
    calls = []
    monkeypatch.setattr(
        runtime, "_time_interleaved", lambda encs, images, runs, warmup=2: calls.append(set(encs)) or fake
    )
    enc = runtime.fastest_exact_backbone(base, cache_root=tmp_path)
    assert isinstance(enc, OnnxImageEncoder) == (winner == "onnxruntime")  # within the 5 % margin: torch
    assert calls == [{"torch", "onnxruntime"}]
    (path,) = (tmp_path / "runtime").glob("backbone-*.json")
    assert json.loads(path.read_text())["choice"] == winner
    again = runtime.fastest_exact_backbone(base, cache_root=tmp_path)  # read back, not measured again
    assert len(calls) == 1 and type(again) is type(enc)
    a, b = enc.encode(_frames()), base.encode(_frames())
    assert float((a - b).norm() / b.norm()) < 1e-4


def test_only_fp32_cpu_encoders_are_considered(tmp_path, monkeypatch):
    monkeypatch.setattr(runtime, "_time_interleaved", lambda *a: pytest.fail("must not measure"))
    bf16 = _tiny("bf16")
    assert runtime.fastest_exact_backbone(bf16, cache_root=tmp_path) is bf16
    assert runtime.fastest_exact_backbone("not an encoder", cache_root=tmp_path) == "not an encoder"


def test_a_real_measurement_writes_both_timings(tmp_path):
    runtime.fastest_exact_backbone(_tiny(), batch=4, runs=2, cache_root=tmp_path)  # its own decision
    enc = runtime.fastest_exact_backbone(_tiny(), runs=2, cache_root=tmp_path)
    assert len(list((tmp_path / "runtime").glob("backbone-*.json"))) == 2
    path = next(p for p in (tmp_path / "runtime").glob("backbone-*.json") if json.loads(p.read_text())["batch"] == 1)
    record = json.loads(path.read_text())
    assert set(record["ms_per_frame"]) == {"torch", "onnxruntime"} and record["choice"] in ("torch", "onnxruntime")
    assert isinstance(enc, OnnxImageEncoder) == (record["choice"] == "onnxruntime")
