"""How many processes this process may start: the CPUs it may run on, and whether it may
start worker processes at all (a daemonic process, e.g. a Dask worker, may not); a task run in
a forked child beside this process; and how many threads the linear algebra inside IPOPT may
use."""

from __future__ import annotations

import ctypes
import functools
import gc
import glob
import importlib.util
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def in_daemonic_process() -> bool:
    return bool(multiprocessing.current_process().daemon)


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


_INTERRUPTS = (signal.SIGINT, signal.SIGTERM)


def beside_forked_child(
    child_task: Callable[[], None], own_task: Callable[[], None], timeout_s: float = 60.0
) -> str | None:
    """Run ``own_task()`` here while a forked child runs ``child_task()``; returns None if
    the child completed its task, else why not (no child could be forked, it raised, it was
    killed, it took more than ``timeout_s`` and was killed): the caller then does the child's
    work itself. An exception of ``own_task`` is raised once the child is killed and reaped.

    The child must need no lock another thread of this process may hold (no imports, no
    BLAS, no logging, no printing): fork copies the calling thread only. The garbage
    collector is off in the child (no finalizer of this process's objects runs twice),
    SIGINT and SIGTERM take their default action there and no wakeup fd of an event loop is
    inherited; interrupts are blocked around the fork, so either the child exists and is
    waited for or it does not. The child reports success through a pipe, not its exit status,
    so a SIGCHLD handler that reaps it first changes nothing.
    """
    if not hasattr(os, "fork"):
        own_task()
        return "this platform cannot fork"
    try:
        read_fd, write_fd = os.pipe()
    except OSError as error:
        own_task()
        return f"could not open a pipe ({error})"
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _INTERRUPTS)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        pid = os.fork()
    except OSError as error:
        pid, why_not = -1, f"could not fork ({error})"
    if pid == 0:
        _run_child(child_task, read_fd, write_fd, old_mask)  # never returns
    if gc_was_enabled:
        gc.enable()
    os.close(write_fd)
    if pid < 0:
        os.close(read_fd)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        own_task()
        return why_not
    try:
        pidfd = os.pidfd_open(pid)  # signals the child, never a process that reused its pid
    except (AttributeError, OSError):
        pidfd = None
    try:
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
            own_task()
        except BaseException:
            _collect(pid, pidfd, read_fd, 0.0)  # this write fails anyway: stop the child
            raise
        return _collect(pid, pidfd, read_fd, timeout_s)
    finally:
        if pidfd is not None:
            os.close(pidfd)


def _run_child(task, read_fd: int, write_fd: int, old_mask) -> None:
    try:
        os.close(read_fd)
        signal.set_wakeup_fd(-1)
        for interrupt in _INTERRUPTS:
            signal.signal(interrupt, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        task()
        os.write(write_fd, b"ok")
    except BaseException as error:
        try:
            os.write(write_fd, f"it raised {error!r}"[:2000].encode("utf-8", "replace"))
        except BaseException:
            pass
    finally:
        os._exit(0)


def _collect(pid: int, pidfd: int | None, read_fd: int, timeout_s: float) -> str | None:
    """The child's report (None: done), after waiting up to ``timeout_s`` for it to end (then
    it is killed) and reaping it."""
    message, deadline, ended = b"", time.monotonic() + timeout_s, False
    try:
        while True:
            ready, _, _ = select.select([read_fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            chunk = os.read(read_fd, 4096)
            if not chunk:
                ended = True
                break
            message += chunk
    finally:
        os.close(read_fd)
        if not ended:  # still running (its end of the pipe is open): not reaped by anyone
            try:
                if pidfd is not None:
                    signal.pidfd_send_signal(pidfd, signal.SIGKILL)
                else:
                    os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:  # reaped already (SIGCHLD ignored or handled elsewhere)
            pass
    if message == b"ok":
        return None
    if not ended:
        return f"it took more than {timeout_s:g} s and was killed"
    return message.decode("utf-8", "replace") or "it ended without a report (killed?)"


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
