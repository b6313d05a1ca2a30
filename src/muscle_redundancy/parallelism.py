"""How many processes this process may start: the CPUs it may run on, and whether it may
start worker processes at all (a daemonic process, e.g. a Dask worker, may not); and how many
threads the linear algebra inside IPOPT may use."""

from __future__ import annotations

import ctypes
import functools
import glob
import importlib.util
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


@functools.lru_cache(maxsize=1)
def _casadi_openblas():
    """The OpenBLAS shipped inside the casadi wheel (MUMPS's BLAS), or None. Loading it by its
    path gives the same library IPOPT/MUMPS load later (one copy per process); NumPy's own
    OpenBLAS is a different library and is not touched."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        for path in sorted(glob.glob(os.path.join(folder, "libcasadi-tp-openblas*"))):
            try:
                library = ctypes.CDLL(path)
                library.openblas_set_num_threads.argtypes = [ctypes.c_int]
                library.openblas_get_num_threads.restype = ctypes.c_int
                return library
            except (OSError, AttributeError):
                continue
    return None


def set_linear_algebra_threads(threads: int) -> int | None:
    """Set the BLAS threads used by MUMPS inside IPOPT; returns the count now in effect, or
    None where casadi's OpenBLAS is not found (then nothing changes).

    MUMPS itself runs on one thread here; only its dense front updates go to BLAS, and the
    fronts of these problems are a few hundred rows, too small for threads to pay off: one
    thread was 5-8 % faster on the gait2392 case (trapezoidal and Radau), and two solves side
    by side (the two legs) with two BLAS threads each oversubscribed two CPUs and sometimes
    took 1.5x as long.
    """
    library = _casadi_openblas()
    if library is None:
        return None
    library.openblas_set_num_threads(max(1, int(threads)))
    return int(library.openblas_get_num_threads())
