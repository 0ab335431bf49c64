"""What this machine offers a run, read without starting JAX: the cores this process may
use, the host memory free now, the CPU's name, and a process's resident memory and its
peak (for the benchmarks and memory tests that measure them).

Without JAX on purpose: ``jaxstl sweep``'s own process sizes its Ray cluster from these and
then forks Ray's processes, and a process whose JAX backend has started must not fork (its
thread pools do not survive it; JAX warns on every fork).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
from typing import Optional

__all__ = ["usable_cores", "host_memory_available", "cpu_model", "vector_isa", "machine_name",
           "process_memory", "reset_peak_memory"]


def usable_cores() -> list[int]:
    """The cores this process may run on (its affinity mask, e.g. under ``taskset``); where
    the platform has no affinity masks, ``range(cpu_count)``."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def host_memory_available() -> Optional[int]:
    """Bytes of host memory available to a new allocation (Linux's ``MemAvailable``: free
    memory plus the page cache it could drop); None where the platform does not say."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _cpuinfo(field: str) -> Optional[str]:
    """The first value of ``field`` in ``/proc/cpuinfo`` (``model name``, ``flags``), None
    where the file does not say."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(field):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor name where
    that file does not say; for naming the machine a figure was measured on."""
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def vector_isa() -> Optional[str]:
    """The widest x86 vector extension the CPU reports (``/proc/cpuinfo``'s flags):
    ``AVX-512``, ``AVX2`` or ``AVX``; None where it reports none of them or the file does
    not say. XLA compiles for it, and the vector width decides how its reductions round:
    the example cart-pole's seed 0 satisfied 100 of 100 on an AVX2 AMD EPYC and 0 of 20 on
    an AVX-512 one of the same name (docs/your-robot.md), so a run's outcome is the
    machine's as much as its config's."""
    flags = set((_cpuinfo("flags") or "").split())
    for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX")):
        if flag in flags:
            return name
    return None


def machine_name(with_jax: bool = False) -> str:
    """The machine a figure was measured on, in the one form every benchmark writes: its
    core count, CPU and widest vector extension (``2-core AMD EPYC 7B13 (AVX2)``), and with
    ``with_jax`` the installed JAX version, read from the package metadata so that JAX need
    not start."""
    isa = vector_isa()
    name = f"{os.cpu_count()}-core {cpu_model()}" + (f" ({isa})" if isa else "")
    if with_jax:
        try:
            name += f", jax {importlib.metadata.version('jax')}"
        except importlib.metadata.PackageNotFoundError:
            name += ", jax not installed"
    return name


def process_memory(field: str = "VmRSS", pid: int | str = "self") -> Optional[int]:
    """Bytes of a ``/proc/PID/status`` memory field: ``VmRSS`` (resident now) or ``VmHWM``
    (its peak since the start, or since :func:`reset_peak_memory`). None where the process
    is gone or the platform has no such file; ValueError for a field it does not list."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            lines = fh.readlines()
    except OSError:
        return None
    for line in lines:
        name, _, value = line.partition(":")
        if name == field:
            number, unit = value.split()
            if unit != "kB":
                raise ValueError(f"/proc/{pid}/status gives {field} in {unit!r}, not kB")
            return int(number) * 1024
    raise ValueError(f"/proc/{pid}/status has no field {field!r}")


def reset_peak_memory() -> None:
    """Set this process's peak resident memory (``VmHWM``) to its resident memory now, so
    that the next peak measured is a stage's own (Linux's ``/proc/self/clear_refs``, 5)."""
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
