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


def _casadi_openblas_files() -> list[str]:
    """The OpenBLAS files of the casadi wheel, the one IPOPT/MUMPS link (the soname, ``.so.0``
    on Linux) first: the wheel holds identical copies under several names, and loading another
    name would map a second, separate OpenBLAS."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return []
    files = []
    for folder in spec.submodule_search_locations:
        files += glob.glob(os.path.join(folder, "libcasadi-tp-openblas*"))
    return sorted(files, key=lambda f: (not f.endswith((".so.0", ".0.dylib")), f))


@functools.lru_cache(maxsize=1)
def _casadi_openblas():
    """The OpenBLAS shipped inside the casadi wheel (MUMPS's BLAS), or None: the copy already
    in the process if one is, else the linked file loaded now (the one IPOPT/MUMPS load
    later). NumPy's own OpenBLAS is a different library and is not touched."""
    files = _casadi_openblas_files()
    no_load = getattr(os, "RTLD_NOLOAD", 0)
    attempts = [(f, no_load) for f in files] if no_load else []
    attempts += [(f, 0) for f in files[:1]]
    for path, mode in attempts:
        try:
            library = ctypes.CDLL(path, mode=mode | ctypes.DEFAULT_MODE)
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
