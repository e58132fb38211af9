"""The machine a result was made on: its CPU's name and the widest vector instruction set it has.

The GNN's float results differ between instruction sets (AVX2 and AVX-512 sum in other orders), so
every run records its instruction set, and the reports name the CPU (docs/reliability.md says which
outputs are byte-stable across machines and which only within one kind of CPU).
"""

from __future__ import annotations

import platform
from pathlib import Path


def _cpuinfo() -> list[str]:
    try:
        return Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return []


def cpu_name() -> str:
    names = [line.split(":", 1)[1].strip() for line in _cpuinfo() if line.startswith("model name")]
    return names[0] if names else (platform.processor() or platform.machine() or "unknown CPU")


def instruction_set() -> str:
    """AVX-512, AVX2, or the machine's architecture where it has neither."""
    flags = {flag for line in _cpuinfo() if line.startswith("flags") for flag in line.split(":", 1)[1].split()}
    return "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else platform.machine() or "unknown"


def cpu_description() -> str:
    return f"{cpu_name()} ({instruction_set()})"
