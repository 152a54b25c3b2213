"""Where a number was measured: the machine and the versions, for result files."""

from __future__ import annotations

import os
import platform


def cpu_name(cpuinfo: str) -> str | None:
    """The CPU's model name from /proc/cpuinfo's text, with its family and model numbers.

    A virtual machine often reports only "AMD EPYC"; the family and model tell two
    generations apart (family 23 model 1 is Zen 1, family 25 is Zen 3), and timings
    are only comparable on the same one.
    """
    fields = {}
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())  # the first processor's value of each field
    name = fields.get("model name")
    if not name:
        return None
    if "cpu family" in fields and "model" in fields:
        name += f" (family {fields['cpu family']} model {fields['model']})"
    return name


def describe_machine() -> str:
    """One line: CPU model, core count, Python, OpenMM, numba and numpy versions, and numba's threading layer once a parallel pass ran."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = cpu_name(handle.read()) or cpu
    except OSError:
        pass
    versions = [f"Python {platform.python_version()}"]
    for name in ("openmm", "numba", "numpy"):
        try:
            versions.append(f"{name} {__import__(name).__version__}")
        except ImportError:
            versions.append(f"{name} absent")
    try:  # the layer numba's parallel passes ran on; a ValueError until one ran in this process
        import numba

        versions.append(f"numba threading layer {numba.threading_layer()}")
    except (ImportError, ValueError):
        pass
    return f"{os.cpu_count()} x {cpu}; " + ", ".join(versions)
