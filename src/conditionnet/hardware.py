"""What this machine's CPU can do, and how many threads to give torch.

The precision policy (`conditionnet.precision`) and every figure we print depend on the CPU, and CPUs differ
between machines: bf16 matmuls are native on AVX512-BF16 and AMX units but emulated (about 7x slower than fp32)
on AVX2-only CPUs; int8 matmuls have native signed kernels only with VNNI or AMX. So nothing here assumes a
CPU: it reads the flags the kernel reports, torch's own dispatch level, and the caps a user may set on the two
kernel libraries (``ATEN_CPU_CAPABILITY`` for ATen, ``ONEDNN_MAX_CPU_ISA`` for oneDNN), which is also how an
AVX2-only CPU is reproduced on a newer one.

Threads: one intra-op thread per physical core this process may run on (hyper-threads share one core's
vector units, so a second thread per core adds contention, not throughput). OpenMP threads are told to sleep
when idle (``OMP_WAIT_POLICY=PASSIVE``, see `configure_openmp`): GNU OpenMP's default is to spin after each
parallel region, which on a busy 2-core machine steals the CPU from the other process and more than doubles a
monitor step (docs/performance.md has the figures).
"""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass, field
from pathlib import Path

#: oneDNN's ISA levels in increasing order (ONEDNN_MAX_CPU_ISA values; oneDNN 3.x names).
ONEDNN_ISA_ORDER = (
    "SSE41",
    "AVX",
    "AVX2",
    "AVX2_VNNI",
    "AVX2_VNNI_2",
    "AVX512_CORE",
    "AVX512_CORE_VNNI",
    "AVX512_CORE_BF16",
    "AVX10_1_512",
    "AVX512_CORE_FP16",
    "AVX10_1_512_AMX",
    "AVX512_CORE_AMX",
    "AVX10_1_512_AMX_FP16",
    "AVX512_CORE_AMX_FP16",
)


def _isa_rank(name: str | None) -> int:
    """Rank of a ONEDNN_MAX_CPU_ISA value; unset, ALL or DEFAULT mean no cap."""
    if not name or name.upper() in ("ALL", "DEFAULT"):
        return len(ONEDNN_ISA_ORDER)
    try:
        return ONEDNN_ISA_ORDER.index(name.upper())
    except ValueError:
        return len(ONEDNN_ISA_ORDER)  # an unknown name: oneDNN ignores it, so do we


@dataclass(frozen=True)
class CpuInfo:
    """The CPU facts the precision and thread rules read. Build one by hand to fake a CPU in tests."""

    model: str = "unknown CPU"
    arch: str = "x86_64"
    flags: frozenset[str] = field(default_factory=frozenset)
    torch_capability: str = "DEFAULT"  # torch.backends.cpu.get_cpu_capability(): DEFAULT, AVX2, AVX512, ...
    onednn_max_isa: str | None = None  # the ONEDNN_MAX_CPU_ISA cap, if set
    physical_cores: int = 1  # physical cores this process may run on
    logical_cpus: int = 1

    def _onednn_allows(self, isa: str) -> bool:
        return _isa_rank(self.onednn_max_isa) >= ONEDNN_ISA_ORDER.index(isa)

    @property
    def bf16_units(self) -> tuple[str, ...]:
        """The bf16 matrix units present and usable: AMX and/or AVX512-BF16 (x86); empty elsewhere."""
        if self.arch not in ("x86_64", "AMD64", "amd64"):
            return ()
        units = []
        if "amx_bf16" in self.flags and self._onednn_allows("AVX512_CORE_AMX"):
            units.append("amx_bf16")
        if "avx512_bf16" in self.flags and self._onednn_allows("AVX512_CORE_BF16"):
            units.append("avx512_bf16")
        # ATen capped below AVX512 runs the elementwise bf16 ops (norms, softmax, casts) emulated
        if self.torch_capability.upper() in ("DEFAULT", "AVX2", "NO AVX"):
            return ()
        return tuple(units)

    @property
    def native_bf16(self) -> bool:
        return bool(self.bf16_units)

    @property
    def int8_units(self) -> tuple[str, ...]:
        """Units with native int8 dot products: AMX-INT8, AVX512-VNNI, AVX-VNNI (x86). Without them
        onnxruntime's u8 x s8 kernels can saturate, so the int8 recipe stores weights as u8 (encoders/int8.py)."""
        if self.arch not in ("x86_64", "AMD64", "amd64"):
            return ()
        found = []
        for flag, isa in (
            ("amx_int8", "AVX512_CORE_AMX"),
            ("avx512_vnni", "AVX512_CORE_VNNI"),
            ("avx_vnni", "AVX2_VNNI"),
        ):
            if flag in self.flags and self._onednn_allows(isa):
                found.append(flag)
        return tuple(found)

    @property
    def cpu_class(self) -> str:
        """The class docs/performance.md groups figures by: amx, avx512_bf16, avx512, avx2, other."""
        if "amx_bf16" in self.bf16_units:
            return "amx"
        if self.bf16_units:
            return "avx512_bf16"
        cap = self.torch_capability.upper()
        if cap.startswith("AVX512"):
            return "avx512"
        if cap == "AVX2":
            return "avx2"
        return "other"

    def describe(self) -> str:
        """One line for logs and figures: model, torch capability, bf16/int8 units, cores."""
        caps = []
        if self.onednn_max_isa:
            caps.append(f"ONEDNN_MAX_CPU_ISA={self.onednn_max_isa}")
        if os.environ.get("ATEN_CPU_CAPABILITY"):
            caps.append(f"ATEN_CPU_CAPABILITY={os.environ['ATEN_CPU_CAPABILITY']}")
        return (
            f"{self.model} ({self.arch}; torch capability {self.torch_capability}; "
            f"bf16 units: {', '.join(self.bf16_units) or 'none'}; int8 units: {', '.join(self.int8_units) or 'none'}; "
            f"{self.physical_cores} physical core(s), {self.logical_cpus} logical"
            + (f"; capped: {' '.join(caps)}" if caps else "")
            + ")"
        )

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "arch": self.arch,
            "torch_capability": self.torch_capability,
            "cpu_class": self.cpu_class,
            "bf16_units": list(self.bf16_units),
            "int8_units": list(self.int8_units),
            "onednn_max_isa": self.onednn_max_isa,
            "physical_cores": self.physical_cores,
            "logical_cpus": self.logical_cpus,
        }


def _read_cpuinfo(path: Path = Path("/proc/cpuinfo")) -> tuple[str, frozenset[str], int | None]:
    """(model name, flags, physical cores among the CPUs this process may use) from /proc/cpuinfo (Linux)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return platform.processor() or "unknown CPU", frozenset(), None
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        allowed = None
    model, flags, cores = "", set(), set()
    for block in text.strip().split("\n\n"):
        fields = {}
        for line in block.splitlines():
            key, _, value = line.partition(":")
            fields[key.strip()] = value.strip()
        model = model or fields.get("model name", "") or fields.get("Hardware", "")
        flags |= set((fields.get("flags") or fields.get("Features") or "").split())
        cpu = fields.get("processor", "")
        if allowed is not None and cpu.isdigit() and int(cpu) not in allowed:
            continue
        if "core id" in fields:
            cores.add((fields.get("physical id", "0"), fields["core id"]))
    return model or platform.processor() or "unknown CPU", frozenset(flags), (len(cores) or None)


def cpu_info() -> CpuInfo:
    """This machine's CPU, as torch and the kernel report it (cheap: reads /proc/cpuinfo once per call)."""
    import torch

    model, flags, physical = _read_cpuinfo()
    try:
        logical = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        logical = os.cpu_count() or 1
    return CpuInfo(
        model=model,
        arch=platform.machine() or "unknown",
        flags=flags,
        torch_capability=torch.backends.cpu.get_cpu_capability(),
        onednn_max_isa=os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA"),
        physical_cores=min(physical or logical, logical),
        logical_cpus=logical,
    )


def default_threads(cpu: CpuInfo | None = None) -> int:
    """The rule: one intra-op thread per physical core this process may run on."""
    return max(1, (cpu or cpu_info()).physical_cores)


def configure_threads(threads: int = 0, cpu: CpuInfo | None = None) -> int:
    """Set torch's intra-op threads: ``threads`` if > 0, else `default_threads`; returns the number set."""
    import torch

    if threads < 0:
        raise ValueError(f"threads must be >= 0 (0: one per physical core), got {threads}")
    n = threads or default_threads(cpu)
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return n


def configure_openmp(environ=os.environ) -> bool:
    """Make idle OpenMP threads sleep instead of spin (``OMP_WAIT_POLICY=PASSIVE``) unless the user chose.

    GNU OpenMP reads the variable once, when torch loads it, so this only takes effect if torch is not
    imported yet; returns whether it can still take effect. The command line calls it first thing.
    """
    import sys

    environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    return "torch" not in sys.modules
