"""Which runtime computes the fp32 backbone fastest on this CPU, for per-frame inference: torch or onnxruntime.

Both compute the same function (the exported graph matches torch to ~1e-6 relative L2, checked at export), so
the choice is exact and only speed decides it. It depends on the CPU and the library versions: on a 2-core
AVX2 EPYC onnxruntime ran one 168 px frame in 57 ms against torch's 73 ms (docs/performance.md), and a CPU
with other kernels may rank them the other way. So the choice is measured once per machine, encoder and
thread count and batch size (a few interleaved runs, 10–30 s) and kept in the cache as JSON; later runs read it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import statistics
import time
from pathlib import Path

import numpy as np

from conditionnet.encoders.image import ImageEncoder
from conditionnet.fileio import write_json_atomic

log = logging.getLogger(__name__)

#: onnxruntime is chosen only when it is at least this much faster (measurement noise must not flip it).
MARGIN = 0.95
RUNTIME_VERSION = 1


def _decision_path(encoder: ImageEncoder, threads: int, batch: int, cache_root: Path | None) -> Path:
    import onnxruntime
    import torch

    from conditionnet.encoders.onnx_import import cache_dir
    from conditionnet.hardware import cpu_info

    cpu = cpu_info()
    ident = json.dumps(
        [
            RUNTIME_VERSION,
            cpu.model,
            cpu.torch_capability,
            cpu.onednn_max_isa,
            torch.__version__,
            onnxruntime.__version__,
            encoder.cache_key,
            threads,
            batch,
        ]
    )
    digest = hashlib.sha256(ident.encode()).hexdigest()[:16]
    return (cache_root or cache_dir()) / "runtime" / f"backbone-{digest}.json"


def _time_interleaved(encoders: dict, images: np.ndarray, runs: int, warmup: int = 2) -> dict[str, float]:
    """Median ms per frame of each encoder's backbone on ``images`` (one batch), interleaved."""
    x = {name: enc.preprocess(images) for name, enc in encoders.items()}
    for _ in range(warmup):
        for name, enc in encoders.items():
            enc.forward_preprocessed(x[name])
    times: dict[str, list[float]] = {name: [] for name in encoders}
    for _ in range(runs):  # interleaved, so both see the same background load
        for name, enc in encoders.items():
            t0 = time.perf_counter()
            enc.forward_preprocessed(x[name])
            times[name].append((time.perf_counter() - t0) * 1e3 / len(images))
    return {name: statistics.median(v) for name, v in times.items()}


def fastest_exact_backbone(encoder, batch: int = 1, runs: int | None = None, cache_root: Path | None = None):
    """``encoder`` itself, or an onnxruntime encoder of the same weights where that measured faster here for
    batches of ``batch`` frames (1: a monitor's frame by frame; the feature cache's batch size for `features`).

    Only an fp32 `ImageEncoder` on the CPU is considered (anything else is returned unchanged): bf16 keeps torch,
    whose pre-cast bf16 weights onnxruntime does not run natively.
    """
    if not isinstance(encoder, ImageEncoder) or encoder.dtype != "fp32" or encoder.device.type != "cpu":
        return encoder
    import torch

    from conditionnet.encoders.int8 import build_onnx_encoder

    threads = torch.get_num_threads()
    batch = max(1, int(batch))
    path = _decision_path(encoder, threads, batch, cache_root)
    decision = None
    if path.exists():
        try:
            decision = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            decision = None  # unreadable: measure again
    ort = (
        build_onnx_encoder(encoder, "fp32", threads=threads, cache_root=cache_root)
        if (decision is None or decision.get("choice") == "onnxruntime")
        else None
    )
    if decision is None:
        side = encoder.image_size
        images = np.random.default_rng(0).integers(0, 256, (batch, side, side, 3), np.uint8)
        runs = runs or (7 if batch <= 2 else 3)  # a large batch is a long run: fewer of them
        ms = _time_interleaved({"torch": encoder, "onnxruntime": ort}, images, runs, warmup=2 if batch <= 2 else 1)
        choice = "onnxruntime" if ms["onnxruntime"] < MARGIN * ms["torch"] else "torch"
        decision = {
            "choice": choice,
            "ms_per_frame": ms,
            "batch": batch,
            "threads": threads,
            "encoder": encoder.cache_key,
        }
        write_json_atomic(path, decision)
        log.info(
            "backbone runtime measured: torch %.1f ms, onnxruntime %.1f ms per frame -> %s (kept in %s)",
            ms["torch"],
            ms["onnxruntime"],
            choice,
            path,
        )
    else:
        log.info("backbone runtime: %s (measured on this machine: %s)", decision["choice"], path)
    return ort if decision["choice"] == "onnxruntime" else encoder
