"""What the CPU offers onnxruntime's integer kernels, and the int8 weight range that is safe on it.

onnxruntime runs a u8s8 (uint8 activations, int8 weights) convolution on x86-64 in one of two ways. With
VNNI (AVX512-VNNI, AVX-VNNI) or AMX, each u8 x s8 product is accumulated straight into int32. Without them
(AVX2, AVX-512 without VNNI) it uses VPMADDUBSW, which adds two adjacent u8 x s8 products into a *saturating*
int16 first: 255 x 127 x 2 = 64770 overflows 32767, and outputs silently clip. With 7-bit weights
("reduce_range", |w| <= 64) the pair sum is at most 255 x 64 x 2 = 32640, so it cannot overflow. Which range a
model was quantised with therefore decides where it may run, and travels in its sidecar.
"""

from __future__ import annotations

import platform
from collections.abc import Sequence
from pathlib import Path

ISA_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16")
INT8_DOT_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")  # u8 x s8 accumulated in int32: no int16 step


def _cpuinfo(text: str | None) -> str:
    if text is not None:
        return text
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model(cpuinfo_text: str | None = None) -> str:
    for line in _cpuinfo(cpuinfo_text).splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def cpu_flags(wanted: Sequence[str] = ISA_FLAGS, cpuinfo_text: str | None = None) -> list[str]:
    """The flags of `wanted` that the first CPU in /proc/cpuinfo lists, in `wanted`'s order."""
    for line in _cpuinfo(cpuinfo_text).splitlines():
        if line.startswith("flags"):
            have = set(line.split(":", 1)[1].split())
            return [f for f in wanted if f in have]
    return []


def has_int8_dot(flags: Sequence[str]) -> bool:
    return any(f in flags for f in INT8_DOT_FLAGS)


def int8_reduce_range(flags: Sequence[str]) -> bool:
    """True where full-range int8 weights could saturate: every CPU without an int32-accumulating int8 dot.

    Unknown CPUs (no /proc/cpuinfo, another architecture) get the safe 7-bit range too: it costs a little
    accuracy, never a wrong output.
    """
    return not has_int8_dot(flags)
