"""The machine a benchmark ran on, recorded beside its figures."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

import numpy as np

__all__ = ["cpu_name", "machine", "load", "other_busy_processes"]


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> dict:
    """CPU, core count, Python, numpy and numba thread count."""
    cpu = cpu_name()
    try:
        nproc = int(subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip())
    except (OSError, ValueError):
        nproc = os.cpu_count() or 0
    threads = None
    try:
        import numba

        threads = int(numba.get_num_threads())
    except ImportError:
        pass
    return {"nproc": nproc, "cpu": cpu, "python": platform.python_version(),
            "numpy": np.__version__, "numba_threads": threads, "platform": platform.platform()}


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def other_busy_processes() -> list[str]:
    """Processes other than this one using > 20 % CPU (a snapshot, ps)."""
    try:
        out = subprocess.run(["ps", "-eo", "pid,pcpu,comm", "--sort=-pcpu"], capture_output=True,
                             text=True).stdout.splitlines()[1:]
    except OSError:
        return []
    busy = []
    for line in out:
        parts = line.split(None, 2)
        if len(parts) == 3 and int(parts[0]) != os.getpid() and float(parts[1]) > 20.0:
            busy.append(f"{parts[2]} ({parts[1]} %)")
    return busy[:8]
