"""solving.allocator: large blocks from the heap after ``reuse_freed_memory`` (glibc only)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving import allocator

# where a fresh malloc of argv[2] bytes lands: the [heap] (brk) or an anonymous mmap region
# (the block is never touched, so even a large one costs address space only)
WHERE_A_BIG_BLOCK_LANDS = """
import ctypes, sys
from muscle_redundancy.solving.allocator import reuse_freed_memory
if sys.argv[1] == "reuse":
    print(reuse_freed_memory())
else:
    print("untouched")
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.malloc.argtypes = [ctypes.c_size_t]
address = libc.malloc(int(sys.argv[2]))
for line in open("/proc/self/maps"):
    span, *rest = line.split()
    start, end = (int(v, 16) for v in span.split("-"))
    if start <= address < end:
        print(rest[-1] if len(rest) == 5 else "anonymous")
"""


def _where(mode: str, size_bytes: int) -> list[str]:
    run = subprocess.run(
        [sys.executable, "-c", WHERE_A_BIG_BLOCK_LANDS, mode, str(size_bytes)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    return run.stdout.split()


@pytest.mark.skipif(
    not (sys.platform.startswith("linux") and Path("/proc/self/maps").exists())
    or allocator._mallopt() is None,
    reason="glibc's mallopt and /proc/self/maps are Linux (glibc) features",
)
@pytest.mark.parametrize(
    "size_bytes",
    [
        16 << 20,  # above glibc's default mmap threshold, below any cap of it
        1200 << 20,  # MUMPS's workspace for gait2392, Radau, 400 intervals (above 1 GiB)
    ],
)
def test_big_blocks_come_from_the_heap_after_reuse_freed_memory(size_bytes):
    assert _where("untouched", size_bytes) == ["untouched", "anonymous"]  # glibc: mmap
    reused = _where("reuse", size_bytes)
    if reused[0] != "True":
        pytest.skip("this C library refused the mallopt settings")
    if size_bytes > allocator._OLD_GLIBC_MAX_MMAP_THRESHOLD_BYTES and not _takes_big_threshold():
        pytest.skip("this C library caps the mmap threshold at 32 MiB")
    assert reused == ["True", "[heap]"]


def _takes_big_threshold() -> bool:
    """Whether a fresh process's C library takes the 2 GiB threshold itself (not only the
    32 MiB fallback)."""
    check = (
        "from muscle_redundancy.solving import allocator\n"
        "print(allocator._mallopt()(allocator._M_MMAP_THRESHOLD, allocator.THRESHOLD_BYTES))"
    )
    run = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True,
                         timeout=120)
    return run.stdout.strip() == "1"


def test_setting_defaults_to_on_and_can_be_turned_off():
    assert Settings().solver.reuse_freed_memory is True
    assert Settings(solver={"reuse_freed_memory": False}).solver.reuse_freed_memory is False
    assert isinstance(allocator.reuse_freed_memory(), bool)  # idempotent, any platform
