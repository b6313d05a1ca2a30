"""A task run in a forked child process beside this one, with a report of how it went.

Used to write half of a large solution's tables on the second CPU (``io.solution_files``).
Forking a Python process that has other threads is safe only for a child that takes no lock
those threads may hold; :func:`~muscle_redundancy.parallelism.may_fork_a_helper` says where a
helper may be forked at all, and this module makes sure that whatever happens (the child
raises, hangs, is killed; an interrupt arrives at any point; somebody else reaps the child)
the caller gets its answer and no child, signal mask, garbage-collector state or file
descriptor is left behind.
"""

from __future__ import annotations

import gc
import os
import select
import signal
import time
from collections.abc import Callable

_INTERRUPTS = (signal.SIGINT, signal.SIGTERM)


def beside_forked_child(
    child_task: Callable[[], None], own_task: Callable[[], None], timeout_s: float = 60.0
) -> str | None:
    """Run ``own_task()`` here while a forked child runs ``child_task()``; returns None if
    the child completed its task, else why not (no child could be forked, it raised, it was
    killed, it was still running ``timeout_s`` after the fork and was killed): the caller
    then does the child's work itself. If ``own_task`` raises, the child is killed and reaped
    and the exception goes on.

    The child must need no lock another thread of this process may hold (no imports, no
    BLAS, no logging, no printing): fork copies the calling thread only (Python >= 3.12 may
    say so with a DeprecationWarning when BLAS threads exist). In the child the cyclic garbage
    collector is off (no finalizer of this process's garbage cycles runs there), SIGINT and
    SIGTERM take their default action, and the wakeup fd of an event loop is cleared.
    Interrupts are blocked in this thread from before the fork until the child's pid is
    known, and everything set up (signal mask, garbage collector, pipe, pidfd) is undone on
    every way out. The child reports through a pipe, not its exit status, so a SIGCHLD
    handler that reaps it first changes nothing; it is signalled through a pidfd where the
    system has them, never a process that reused its pid.
    """
    if not hasattr(os, "fork"):
        own_task()
        return "this platform cannot fork"
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, ())  # read it, change nothing
    gc_was_enabled = gc.isenabled()
    open_fds: list[int] = []
    pid = pidfd = None
    why_not, collected = None, False
    try:
        try:
            read_fd, write_fd = os.pipe()
            open_fds += [read_fd, write_fd]
        except OSError as error:
            why_not = f"could not open a pipe ({error})"
        if why_not is None:
            signal.pthread_sigmask(signal.SIG_BLOCK, _INTERRUPTS)
            gc.disable()
            parent = os.getpid()
            try:
                pid = os.fork()
            except BaseException as error:
                # an interrupt taken by another thread can be raised by os.fork after the
                # fork, from an at-fork hook (logging's, concurrent.futures'): the child then
                # exists but its pid is lost; it reports it first thing
                if os.getpid() != parent:
                    os._exit(1)  # raised in the child: never back into the caller's frames
                open_fds.remove(write_fd)
                os.close(write_fd)
                _stop_child_of_unknown_pid(read_fd)
                if not isinstance(error, OSError):
                    raise
                why_not = f"could not fork ({error})"
            if pid == 0:
                try:
                    _run_child(child_task, read_fd, write_fd, old_mask)
                finally:
                    os._exit(1)  # never back into the caller's frames
            deadline = time.monotonic() + timeout_s
            if gc_was_enabled:
                gc.enable()
            if write_fd in open_fds:
                open_fds.remove(write_fd)
                os.close(write_fd)
            if pid is not None:
                pidfd = _open_pidfd(pid)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        try:
            own_task()
        except BaseException:
            if pid is not None:
                open_fds.remove(read_fd)
                collected = True
                _collect(pid, pidfd, read_fd, time.monotonic())  # own_task failed: stop it
            raise
        if pid is None:
            return why_not
        open_fds.remove(read_fd)
        collected = True
        return _collect(pid, pidfd, read_fd, deadline, timeout_s)
    finally:
        if pid and not collected:  # an interrupt between the fork and own_task
            _kill(pid, pidfd)
            _reap(pid)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        if gc_was_enabled:
            gc.enable()
        for fd in open_fds:
            os.close(fd)
        if pidfd is not None:
            os.close(pidfd)


def _open_pidfd(pid: int) -> int | None:
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


def _run_child(task, read_fd: int, write_fd: int, old_mask) -> None:
    """The child's side: its pid, then ``ok`` or what went wrong, through ``write_fd``; then
    it exits."""
    try:
        os.write(write_fd, b"%d\n" % os.getpid())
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


def _collect(
    pid: int, pidfd: int | None, read_fd: int, deadline: float, timeout_s: float = 0.0
) -> str | None:
    """The child's report (None: done), read until the child ends or ``deadline`` (monotonic
    clock) passes; then a child still running is killed, and it is reaped. Closes
    ``read_fd``."""
    poller = select.poll()  # not select(): no limit on the fd numbers
    poller.register(read_fd, select.POLLIN)
    if pidfd is not None:  # readable once the child has exited, whoever holds the pipe
        poller.register(pidfd, select.POLLIN)
    message, ended = b"", False
    try:
        while not ended:
            wait_ms = max(0, int((deadline - time.monotonic()) * 1000))
            events = dict(poller.poll(wait_ms))
            if not events:
                break
            if read_fd in events:
                chunk = os.read(read_fd, 4096)
                message += chunk
                ended = not chunk
            elif pidfd in events:  # exited: whatever it wrote is in the pipe already
                os.set_blocking(read_fd, False)
                try:
                    while chunk := os.read(read_fd, 4096):
                        message += chunk
                except BlockingIOError:
                    pass
                ended = True
    finally:
        os.close(read_fd)
        try:
            if not ended:
                _kill(pid, pidfd)
        finally:
            _reap(pid)
    report = message.partition(b"\n")[2]  # after the pid line
    if report == b"ok":
        return None
    if not ended:
        return f"it was still running {timeout_s:g} s after the fork and was killed"
    return report.decode("utf-8", "replace") or "it ended without a report (killed?)"


def _stop_child_of_unknown_pid(read_fd: int, wait_s: float = 10.0) -> None:
    """Kill and reap the child whose pid it writes first to the pipe ``read_fd`` (whose
    write end this process has closed), if there is one; no child: the pipe ends at once."""
    poller = select.poll()
    poller.register(read_fd, select.POLLIN)
    deadline, head = time.monotonic() + wait_s, b""
    while b"\n" not in head and poller.poll(max(0, int((deadline - time.monotonic()) * 1000))):
        chunk = os.read(read_fd, 64)
        if not chunk:
            break
        head += chunk
    pid_text = head.partition(b"\n")[0]
    if pid_text.isdigit():
        pid = int(pid_text)
        pidfd = _open_pidfd(pid)
        try:
            _kill(pid, pidfd)
            _reap(pid)
        finally:
            if pidfd is not None:
                os.close(pidfd)


def _reap(pid: int) -> None:
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:  # reaped already (SIGCHLD ignored or handled elsewhere)
        pass


def _kill(pid: int, pidfd: int | None) -> None:
    """SIGKILL to the child, through its pidfd where there is one."""
    if pidfd is not None:
        try:
            signal.pidfd_send_signal(pidfd, signal.SIGKILL)
            return
        except ProcessLookupError:
            return
        except (AttributeError, OSError):
            pass
    try:
        os.kill(pid, signal.SIGKILL)  # not reaped yet (its pipe was open): the pid is its own
    except OSError:
        pass
