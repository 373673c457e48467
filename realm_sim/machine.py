"""The machine a benchmark ran on: the CPU's model name, its CPU count and the load average, read in one place."""

from __future__ import annotations

import os
import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")


def cpu_model(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name: the first `model name` of /proc/cpuinfo (Linux), else the platform's
    processor or machine name (e.g. 'arm', 'x86_64'), else 'unknown'."""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "model name" and value.strip():
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def cpu_count() -> int:
    """Logical CPUs of the machine (os.cpu_count; 1 when it cannot tell)."""
    return os.cpu_count() or 1


def load_average() -> float | None:
    """The 1-minute load average (other jobs slow a benchmark down); None where the system has none."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None
