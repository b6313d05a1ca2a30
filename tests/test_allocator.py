"""solving.allocator: large blocks from the heap after ``reuse_freed_memory`` (glibc only)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving import allocator

# where a fresh 16 MB malloc lands (above glibc's default mmap threshold, below any cap of
# it): the [heap] (brk) or an anonymous mmap region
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
address = libc.malloc(16 << 20)
for line in open("/proc/self/maps"):
    span, *rest = line.split()
    start, end = (int(v, 16) for v in span.split("-"))
    if start <= address < end:
        print(rest[-1] if len(rest) == 5 else "anonymous")
"""


def _where(mode: str) -> list[str]:
    run = subprocess.run(
        [sys.executable, "-c", WHERE_A_BIG_BLOCK_LANDS, mode],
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
def test_big_blocks_come_from_the_heap_after_reuse_freed_memory():
    assert _where("untouched") == ["untouched", "anonymous"]  # glibc's default: mmap
    reused = _where("reuse")
    if reused[0] != "True":
        pytest.skip("this C library refused the mallopt settings")
    assert reused == ["True", "[heap]"]


def test_setting_defaults_to_on_and_can_be_turned_off():
    assert Settings().solver.reuse_freed_memory is True
    assert Settings(solver={"reuse_freed_memory": False}).solver.reuse_freed_memory is False
    assert isinstance(allocator.reuse_freed_memory(), bool)  # idempotent, any platform
