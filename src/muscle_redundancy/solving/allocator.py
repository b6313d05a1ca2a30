"""How the C allocator serves the large, short-lived blocks of IPOPT's linear solver.

MUMPS allocates its factorization workspace afresh at every factorization, tens to hundreds
of MB (IPOPT asks for ten times MUMPS's estimate, ``mumps_mem_percent`` = 1000). glibc hands
out blocks above its mmap threshold (dynamic, at most 32 MB by default) as fresh ``mmap``
pages and unmaps them on ``free``, so every factorization faults its workspace in again and
the kernel zeroes it. Raising the mmap and trim thresholds to 2 GiB (``mallopt``'s largest
value) serves those blocks from the heap and keeps freed heap memory for the next
factorization.

Measured (this machine, 2 CPUs): a 3D walking leg (F3, trapezoidal, 40 muscles) spent
0.1-0.2 s of system time in IPOPT, now about 0.01 s, and took 0.84-0.95 s instead of
1.04-1.25 s; the gait2392 case (F3, 100 intervals, arbitrary guess) 4.1-4.4 s instead of
5.0-5.3 s with trapezoidal, 9.3-10.1 s instead of 11.0-11.3 s with Radau. Peak memory is
unchanged (about 200 MB for gait2392); up to 2 GiB of freed memory then stays with the process
instead of going back to the system, which only matters for a long-lived process that
allocates much more elsewhere. The thresholds were 1 GiB until the nineteenth session, when
the gait2392 case with Radau at 400 intervals (F3, hot start) was found asking for 1.2 GB
per factorization (ten times MUMPS's estimate): mapped afresh 45 times, 4-5 s of system time
in a 48 s solve; with 2 GiB 0.4 s, and the solve 45.2-45.6 s against 47.7-49.3 s (alternating
runs, the same iterations). Peak memory the same (760 MB).

Only glibc (Linux) has these knobs; elsewhere nothing changes. glibc releases that cap the
mmap threshold at 32 MiB (64-bit) get 32 MiB, which still fixes the threshold for blocks up to
that size. Threads other than the main one allocate from arenas of their own, where blocks
above 64 MiB are always mapped. The setting lasts for the process: ``reuse_freed_memory =
false`` in the settings only skips the call, it does not undo an earlier solve's.
"""

from __future__ import annotations

import ctypes
import functools
import sys

#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Blocks up to this size come from the heap, and this much freed memory stays with it
#: (mallopt takes a C int: 2 GiB less a byte is its largest value).
THRESHOLD_BYTES = 2**31 - 1
#: The largest mmap threshold older glibc releases accept (64-bit: HEAP_MAX_SIZE / 2).
_OLD_GLIBC_MAX_MMAP_THRESHOLD_BYTES = 32 << 20


@functools.lru_cache(maxsize=1)
def _mallopt():
    if not sys.platform.startswith("linux"):
        return None
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library the interpreter runs on
    except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
        return None
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt


@functools.lru_cache(maxsize=1)
def reuse_freed_memory() -> bool:
    """Serve large blocks from the heap and keep freed memory for reuse (once per process);
    returns whether the allocator took the setting (False where it has no such knobs)."""
    mallopt = _mallopt()
    if mallopt is None:
        return False
    mapped = mallopt(_M_MMAP_THRESHOLD, THRESHOLD_BYTES) or mallopt(
        _M_MMAP_THRESHOLD, _OLD_GLIBC_MAX_MMAP_THRESHOLD_BYTES
    )
    kept = mallopt(_M_TRIM_THRESHOLD, THRESHOLD_BYTES)
    return bool(mapped and kept)
