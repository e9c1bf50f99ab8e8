"""Which number format the learner's matmuls run in (``ddpg.precision``), and what the CPU has.

bfloat16 pays only on a CPU that multiplies it in hardware (AVX512_BF16 or AMX): elsewhere
it is emulated and a DDPG update runs many times slower than in float32 (measured on an
AVX2-only host: ``benchmarks/results/learning.json``). So ``auto`` picks bfloat16 only where
``/proc/cpuinfo`` lists one of those units.

Whatever runs the matmuls, master weights, Adam moments, targets, the TD target and every
tensor that leaves the learner (uploads, checkpoints, averages) stay float32.
"""

from __future__ import annotations

import contextlib
from functools import cache
from pathlib import Path
from typing import Literal

import torch

from fl_swarm_agent.config import PrecisionName

ComputePrecision = Literal["float32", "bfloat16"]

NATIVE_BFLOAT16_FLAGS = ("avx512_bf16", "amx_bf16")
"""/proc/cpuinfo flags of units that multiply bfloat16 in hardware."""

CPU_FLAGS_REPORTED = ("avx2", "avx512f", "avx512bw", *NATIVE_BFLOAT16_FLAGS, "amx_tile")
"""The flags benchmarks record beside their figures."""


@cache
def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The first CPU's feature flags (empty where there is no /proc/cpuinfo)."""
    try:
        text = cpuinfo.read_text(encoding="utf-8")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def native_bfloat16(flags: frozenset[str] | None = None) -> bool:
    """True when the CPU has a bfloat16 multiply unit."""
    present = cpu_flags() if flags is None else flags
    return any(flag in present for flag in NATIVE_BFLOAT16_FLAGS)


def resolve_precision(
    precision: PrecisionName, flags: frozenset[str] | None = None
) -> ComputePrecision:
    """``auto`` → bfloat16 on a CPU with native bf16 units, float32 elsewhere."""
    if precision == "auto":
        return "bfloat16" if native_bfloat16(flags) else "float32"
    return precision


def compute_context(precision: ComputePrecision) -> contextlib.AbstractContextManager[None]:
    """Forward passes inside run their matmuls in ``precision`` (autocast for bfloat16)."""
    if precision == "bfloat16":
        return torch.autocast("cpu", dtype=torch.bfloat16)
    return contextlib.nullcontext()
