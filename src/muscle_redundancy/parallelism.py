"""How many processes this process may start: the CPUs it may run on, and whether it may
start worker processes at all (a daemonic process, e.g. a Dask worker, may not) or fork a
helper; and how many threads the linear algebra inside IPOPT may use."""

from __future__ import annotations

import ctypes
import functools
import glob
import importlib.util
import multiprocessing
import os
import sys
import threading


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def in_daemonic_process() -> bool:
    return bool(multiprocessing.current_process().daemon)


def importing_the_main_module_in_a_spawned_child() -> bool:
    """Whether this is a spawned child process (a Dask worker, a ``multiprocessing`` child)
    still importing the parent's main script: a script that starts workers without the
    ``if __name__ == "__main__":`` guard reaches that call again here."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def fork_is_safe() -> bool:
    """Whether this process may fork a child that goes on running Python: only on Linux, and
    only when every other thread is a daemon helper (a progress spinner, a kernel heartbeat).
    Not from a process running worker threads of its own (a Dask worker), whose locks the
    child could inherit taken, nor on macOS, where system frameworks and Accelerate make fork
    unsafe. Used for the independent parts solved in parallel and for writing large tables."""
    if (
        not sys.platform.startswith("linux")
        or "fork" not in multiprocessing.get_all_start_methods()
    ):
        return False
    main = threading.main_thread()
    return all(t.daemon for t in threading.enumerate() if t is not main)


def may_fork_a_helper() -> bool:
    """Whether a forked helper child could run beside this process at all: fork is safe here
    (:func:`fork_is_safe`), this is not a daemonic worker, and there is a second CPU."""
    return fork_is_safe() and not in_daemonic_process() and available_cpus() >= 2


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
