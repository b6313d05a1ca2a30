"""The command line's spinner stops (its thread ended) before every fork and turns again after."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import textwrap
import threading

from rich.console import Console

from muscle_redundancy import status_spinner
from muscle_redundancy.status_spinner import spinner


def _spinner_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if type(t).__name__ == "_RefreshThread"]


def test_the_fork_hooks_end_the_spinner_thread_and_start_a_new_one():
    console = Console(file=io.StringIO(), force_terminal=True)
    assert not _spinner_threads()
    with spinner(console, "solving..."):
        running = _spinner_threads()
        assert len(running) == 1 and running[0].is_alive()
        status_spinner._stop_before_fork()
        assert not running[0].is_alive() and not _spinner_threads()
        status_spinner._restart_after_fork()
        again = _spinner_threads()
        assert len(again) == 1 and again[0] is not running[0] and again[0].is_alive()
    for thread in _spinner_threads():  # Rich's own stop does not wait for its thread
        thread.join(1.0)
    assert not _spinner_threads() and not status_spinner._showing


def test_a_fork_under_the_spinner_leaves_the_parent_spinning_and_the_child_without():
    console = Console(file=io.StringIO(), force_terminal=True)
    with spinner(console, "solving..."):
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: no spinner thread, no spinner to restart
            os.write(write_fd, f"{len(_spinner_threads())} {len(status_spinner._showing)}".encode())
            os._exit(0)
        os.close(write_fd)
        reported = os.read(read_fd, 100).decode()
        os.close(read_fd)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
        assert reported == "0 0"
        assert len(_spinner_threads()) == 1


def test_parts_solved_under_the_spinner_are_forked_from_a_single_thread():
    """The forks of the independent parts, while the spinner turns, see this process's main
    thread alone (a hook registered before the spinner's runs after it; Python 3.12 warns of
    any other thread at that point, 3.13 only after its after-fork hooks, when the spinner
    turns again)."""
    code = textwrap.dedent(
        """
        import io, os, threading
        at_fork = []
        os.register_at_fork(before=lambda: at_fork.append(threading.active_count()))
        from rich.console import Console
        from muscle_redundancy.status_spinner import spinner
        from muscle_redundancy.solving import independent_parts

        independent_parts._solve_part = lambda part, settings: part * 10  # inherited by fork
        console = Console(file=io.StringIO(), force_terminal=True)
        with spinner(console, "solving..."):  # (which also takes over print)
            turning = threading.active_count()
            solved = independent_parts.solve_parts([1, 2], None, workers=2)
        print(solved, turning, at_fork)
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[10, 20] 2 [1, 1]"


def test_a_spinner_its_owner_stopped_stays_stopped_and_a_failing_one_does_not_stop_the_fork():
    console = Console(file=io.StringIO(), force_terminal=True)
    with spinner(console, "solving...") as status:
        status.stop()
        for thread in _spinner_threads():
            thread.join(1.0)
        status_spinner._stop_before_fork()
        status_spinner._restart_after_fork()
        assert not _spinner_threads()  # not restarted by a fork
        status.start()

        def broken_stop():
            raise SystemExit(1)  # what Rich raises on a broken pipe

        status.stop, real_stop = broken_stop, status.stop
        try:
            status_spinner._stop_before_fork()  # does not raise
            status_spinner._restart_after_fork()
        finally:
            status.stop = real_stop
