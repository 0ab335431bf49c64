"""What this machine offers a run, read without starting JAX: the cores this process may
use and the host memory free now.

Without JAX on purpose: ``jaxstl sweep``'s own process sizes its Ray cluster from these and
then forks Ray's processes, and a process whose JAX backend has started must not fork (its
thread pools do not survive it; JAX warns on every fork).
"""

from __future__ import annotations

import os
from typing import Optional

__all__ = ["usable_cores", "host_memory_available"]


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
