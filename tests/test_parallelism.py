"""A task in a forked child beside this process: its report, and every way it can go wrong
(raises, hangs, is killed, is reaped by somebody else, this process fails meanwhile)."""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time

import pytest

from muscle_redundancy.parallelism import beside_forked_child, may_fork_a_helper

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="forked helpers are used on Linux only"
)


def _reaped(pid: int) -> bool:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def _pid_then(tmp_path, action):
    """A child task that writes its pid to a file, then does ``action()``."""

    def task():
        (tmp_path / "pid").write_text(str(os.getpid()))
        action()

    return task


def test_both_tasks_run_and_the_child_reports_success(tmp_path):
    def child():
        (tmp_path / "child.txt").write_text(f"{os.getpid()} gc={gc.isenabled()}")

    gc_before = gc.isenabled()
    assert beside_forked_child(child, lambda: (tmp_path / "own.txt").write_text("own")) is None
    pid, gc_state = (tmp_path / "child.txt").read_text().split()
    assert int(pid) != os.getpid() and _reaped(int(pid))
    assert gc_state == "gc=False"  # no finalizer of this process's objects runs in the child
    assert gc.isenabled() == gc_before
    assert (tmp_path / "own.txt").read_text() == "own"


def test_an_exception_of_the_child_is_reported():
    def child():
        raise ValueError("no space left (simulated)")

    why = beside_forked_child(child, lambda: None)
    assert why == "it raised ValueError('no space left (simulated)')"


def test_a_hanging_child_is_killed_after_the_timeout(tmp_path):
    started = time.monotonic()
    why = beside_forked_child(_pid_then(tmp_path, lambda: time.sleep(60)), lambda: None, 0.5)
    assert why == "it took more than 0.5 s and was killed"
    assert time.monotonic() - started < 20
    assert _reaped(int((tmp_path / "pid").read_text()))


def test_interrupts_take_their_default_action_in_the_child(tmp_path):
    """Not this process's KeyboardInterrupt handler (nor an event loop's wakeup fd)."""
    why = beside_forked_child(lambda: os.kill(os.getpid(), signal.SIGINT), lambda: None)
    assert why == "it ended without a report (killed?)"


def test_a_child_reaped_by_somebody_else_still_reports(tmp_path):
    previous = signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the kernel reaps the child
    try:
        assert beside_forked_child(lambda: (tmp_path / "c").write_text("c"), lambda: None) is None
        assert beside_forked_child(lambda: 1 / 0, lambda: None).startswith("it raised Zero")
    finally:
        signal.signal(signal.SIGCHLD, previous)
    assert (tmp_path / "c").read_text() == "c"


def test_a_failure_here_stops_the_child_and_is_raised(tmp_path):
    def own():
        while not (tmp_path / "pid").exists():
            time.sleep(0.01)
        raise KeyboardInterrupt  # Ctrl-C to this process only

    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        beside_forked_child(_pid_then(tmp_path, lambda: time.sleep(60)), own, 60.0)
    assert time.monotonic() - started < 20  # killed, not waited for
    assert _reaped(int((tmp_path / "pid").read_text()))


def test_no_fork_runs_this_process_task_and_says_why(monkeypatch):
    ran = []

    def no_fork():
        raise OSError("Resource temporarily unavailable (simulated)")

    monkeypatch.setattr(os, "fork", no_fork)
    why = beside_forked_child(lambda: ran.append("child"), lambda: ran.append("own"))
    assert ran == ["own"]
    assert why.startswith("could not fork") and "simulated" in why


def test_no_helper_beside_worker_threads(monkeypatch):
    monkeypatch.setattr("muscle_redundancy.parallelism.available_cpus", lambda: 2)
    assert may_fork_a_helper()
    release = threading.Event()
    worker = threading.Thread(target=release.wait)  # not a daemon: a thread pool's worker
    worker.start()
    try:
        assert not may_fork_a_helper()
    finally:
        release.set()
        worker.join()
    monkeypatch.setattr("muscle_redundancy.parallelism.available_cpus", lambda: 1)
    assert not may_fork_a_helper()
