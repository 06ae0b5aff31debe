"""The precision policy: which float format each computation runs in, chosen by the hardware.

Every place that picks a dtype or an autocast mode (the feature cache, training's ``amp``, the Predictor, the
monitor, the experiments, the benchmarks, the demo) takes one of `PRECISIONS` and defaults to ``auto``:

- ``auto`` on a CPU: ``bf16`` only where the CPU computes it natively (AVX512-BF16 or AMX units, usable by both
  oneDNN and ATen: see `conditionnet.hardware.CpuInfo.native_bf16`), ``fp32`` everywhere else. On an AVX2-only
  CPU bf16 autocast is emulated and about 7x slower than fp32 (docs/performance.md), so it is never chosen there.
- ``auto`` on CUDA: ``bf16`` where the GPU supports it (Ampere and newer); otherwise ``fp16`` for inference and
  ``fp32`` for training (fp16 training needs loss scaling, which the training loop does not do).
- ``fp32`` / ``bf16`` (and ``fp16`` on CUDA) are explicit choices and are honoured, with a warning where they
  are emulated.

The choice is logged and recorded (feature-cache metadata, a run's ``run_info.json``), together with the CPU
that made it.

Low-precision inference also runs on a copy whose matmul weights are stored in the low-precision format
(`autocast_copy`): under CPU autocast every `linear` / `conv` casts its fp32 weight and bias on each call and
the cast cache lives only as long as one autocast context, so a per-frame loop would pay for casting all the
weights every frame. The copy gives bit-identical outputs under autocast (autocast would have made the same
cast) and skips that work. Norm parameters stay fp32: autocast runs those ops in fp32.
"""

from __future__ import annotations

import copy
import logging
from contextlib import nullcontext
from dataclasses import dataclass

from conditionnet.hardware import CpuInfo, cpu_info

log = logging.getLogger(__name__)

#: Accepted values wherever a precision is configured.
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
#: The formats a computation actually runs in.
CONCRETE = ("fp32", "bf16", "fp16")


class PrecisionError(ValueError):
    """An unknown or unsupported precision; the message says which values are accepted."""


@dataclass(frozen=True)
class PrecisionChoice:
    precision: str  # fp32 | bf16 | fp16: what runs
    requested: str  # what was asked for (auto or explicit)
    device: str
    reason: str

    def to_dict(self) -> dict:
        return {"precision": self.precision, "requested": self.requested, "device": self.device, "reason": self.reason}


def _device_type(device) -> str:
    return getattr(device, "type", None) or str(device).split(":")[0]


def check_precision(value: str, where: str = "precision") -> str:
    """``value`` if it is one of `PRECISIONS`, else a `PrecisionError` naming ``where``."""
    if value not in PRECISIONS:
        raise PrecisionError(
            f"{where}: {value!r} is not a precision; use one of {', '.join(PRECISIONS)} "
            "(auto: bf16 where the hardware computes it natively, else fp32)"
        )
    return value


def choose_precision(
    requested: str = "auto",
    device="cpu",
    purpose: str = "inference",
    cpu: CpuInfo | None = None,
    cuda_bf16: bool | None = None,
) -> PrecisionChoice:
    """Resolve ``requested`` for ``device``; ``cpu`` / ``cuda_bf16`` fake the hardware in tests."""
    check_precision(requested)
    dev = _device_type(device)
    if dev == "cuda":
        if cuda_bf16 is None:
            import torch

            cuda_bf16 = bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
        if requested != "auto":
            return PrecisionChoice(requested, requested, dev, "explicit")
        if cuda_bf16:
            return PrecisionChoice("bf16", requested, dev, "GPU supports bf16")
        if purpose == "training":
            return PrecisionChoice("fp32", requested, dev, "no bf16 on this GPU; fp16 training needs loss scaling")
        return PrecisionChoice("fp16", requested, dev, "no bf16 on this GPU")
    if requested == "fp16":
        raise PrecisionError("precision fp16 is only supported on CUDA; on a CPU use auto, fp32 or bf16")
    cpu = cpu or cpu_info()
    if requested == "auto":
        if cpu.native_bf16:
            return PrecisionChoice("bf16", requested, dev, f"native bf16 ({', '.join(cpu.bf16_units)})")
        return PrecisionChoice(
            "fp32",
            requested,
            dev,
            f"no native bf16 on this CPU (torch capability {cpu.torch_capability}); bf16 would be emulated",
        )
    if requested == "bf16" and not cpu.native_bf16:
        log.warning(
            "precision bf16 was asked for, but this CPU has no native bf16 (%s): it is emulated and "
            "several times slower than fp32; use --precision auto",
            cpu.describe(),
        )
    return PrecisionChoice(requested, requested, dev, "explicit")


def resolve_precision(
    requested: str = "auto",
    device="cpu",
    purpose: str = "inference",
    cpu: CpuInfo | None = None,
    cuda_bf16: bool | None = None,
    what: str = "",
) -> str:
    """The concrete precision (fp32 / bf16 / fp16) for ``requested``; logs the choice when it was ``auto``."""
    choice = choose_precision(requested, device, purpose, cpu, cuda_bf16)
    if requested == "auto":
        log.info("precision%s: auto -> %s (%s)", f" ({what})" if what else "", choice.precision, choice.reason)
    return choice.precision


def torch_dtype(precision: str):
    """The torch dtype of a concrete precision."""
    import torch

    return {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}[precision]


def autocast(precision: str, device="cpu"):
    """An autocast context for a concrete precision (a no-op for fp32)."""
    if precision not in CONCRETE:
        raise PrecisionError(
            f"autocast needs a concrete precision ({', '.join(CONCRETE)}), got {precision!r}; "
            "resolve 'auto' first with resolve_precision"
        )
    if precision == "fp32":
        return nullcontext()
    import torch

    return torch.autocast(_device_type(device), dtype=torch_dtype(precision))


def autocast_copy(module, precision: str):
    """The module to run under `autocast(precision)`: itself for fp32, else a frozen eval-mode copy whose
    Linear/Conv weights are pre-cast to ``precision`` (same outputs under autocast, no per-call casts)."""
    if precision == "fp32":
        return module
    from torch import nn

    out = copy.deepcopy(module).eval().requires_grad_(False)
    for m in out.modules():
        if isinstance(m, (nn.Linear, nn.Conv1d, nn.Conv2d)):
            m.to(torch_dtype(precision))
    return out
