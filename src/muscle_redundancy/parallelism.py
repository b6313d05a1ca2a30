"""How many processes this process may start: the CPUs it may run on, and whether it may
start worker processes at all (a daemonic process, e.g. a Dask worker, may not)."""

from __future__ import annotations

import multiprocessing
import os


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def in_daemonic_process() -> bool:
    return bool(multiprocessing.current_process().daemon)
