"""The command line's "solving..." spinner, paused around every fork of this process.

Rich's status spinner redraws itself from a thread of its own. A child forked while that
thread holds a lock (the console's, the stream's) would inherit the lock taken, and Python >=
3.12 warns at every fork of a process with another thread (the independent parts, the forked
table writer and figure child all fork while the spinner turns). So while a spinner shows, an
at-fork hook stops it and waits for its thread to end before the fork, and restarts it in the
parent afterwards; the child has no spinner. (Python 3.13 counts the threads only after the
after-fork hooks, when the spinner turns again, and so still warns; the command line does not
show deprecation warnings.)
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.status import Status

#: the spinners showing now (innermost last)
_showing: list[Status] = []
#: those the current fork stopped (to start again after it)
_stopped: list[Status] = []

#: how long a stopped spinner's thread may take to end before a fork goes on (s)
_THREAD_END_TIMEOUT_S = 1.0


def _is_running(status: Status) -> bool:
    live = getattr(status, "_live", None)
    return bool(getattr(live, "is_started", True))


def _stop_before_fork() -> None:
    _stopped.clear()
    for status in reversed(_showing):
        if not _is_running(status):  # stopped by its owner: left so
            continue
        # Rich's Live.stop() tells its refresh thread to end but does not wait for it
        thread = getattr(getattr(status, "_live", None), "_refresh_thread", None)
        try:
            status.stop()
            _stopped.append(status)
        except BaseException:  # e.g. SystemExit from a broken pipe: fork anyway
            pass
        finally:
            if thread is not None:
                thread.join(_THREAD_END_TIMEOUT_S)


def _restart_after_fork() -> None:
    for status in reversed(_stopped):
        try:
            status.start()
        except BaseException:  # (the output is gone): go on without a spinner
            pass
    _stopped.clear()


def _forget_in_child() -> None:
    _showing.clear()  # the parent's spinners; the child shows none
    _stopped.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(
        before=_stop_before_fork,
        after_in_parent=_restart_after_fork,
        after_in_child=_forget_in_child,
    )


@contextmanager
def spinner(console: Console, text: str) -> Iterator[Status]:
    """``console.status(text)``, stopped around forks (see the module's docstring)."""
    with console.status(text) as status:
        _showing.append(status)
        try:
            yield status
        finally:
            _showing.remove(status)
