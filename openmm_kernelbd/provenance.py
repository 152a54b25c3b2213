"""Where a number was measured: the machine and the versions, for result files."""

from __future__ import annotations

import os
import platform


def describe_machine() -> str:
    """One line: CPU model, core count, Python, OpenMM, numba and numpy versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = [f"Python {platform.python_version()}"]
    for name in ("openmm", "numba", "numpy"):
        try:
            versions.append(f"{name} {__import__(name).__version__}")
        except ImportError:
            versions.append(f"{name} absent")
    return f"{os.cpu_count()} x {cpu}; " + ", ".join(versions)
