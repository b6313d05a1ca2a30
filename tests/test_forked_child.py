"""A task in a forked child beside this process: its report, and every way it can go wrong
(raises, hangs, is killed, is reaped by somebody else, this process fails meanwhile)."""

from __future__ import annotations

import gc
import os
import resource
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from muscle_redundancy.forked_child import beside_forked_child
from muscle_redundancy.parallelism import may_fork_a_helper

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


def _wait_for(path, seconds=20.0):
    deadline = time.monotonic() + seconds
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.01)


def test_a_hanging_child_is_killed_after_the_timeout(tmp_path):
    started = time.monotonic()
    why = beside_forked_child(
        _pid_then(tmp_path, lambda: time.sleep(60)), lambda: _wait_for(tmp_path / "pid"), 2.0
    )
    assert why == "it was still running 2 s after the fork and was killed"
    assert time.monotonic() - started < 30
    assert _reaped(int((tmp_path / "pid").read_text()))


def test_interrupts_take_their_default_action_in_the_child(tmp_path):
    """Not this process's KeyboardInterrupt handler."""
    why = beside_forked_child(lambda: os.kill(os.getpid(), signal.SIGINT), lambda: None)
    assert why == "it ended without a report (killed?)"


def _run_python(code: str) -> str:
    """``code`` in a fresh interpreter (for what would touch this test process's other
    children or stay registered for good); returns its output."""
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_a_child_reaped_by_somebody_else_still_reports():
    output = _run_python(
        """
        import signal
        from muscle_redundancy.forked_child import beside_forked_child
        signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the kernel reaps every child
        print(beside_forked_child(lambda: None, lambda: None))
        print(beside_forked_child(lambda: 1 / 0, lambda: None))
        """
    )
    assert output.splitlines() == [
        "None",
        "it raised ZeroDivisionError('division by zero')",
    ]


def test_an_interrupt_raised_by_fork_after_forking_leaves_nothing_behind(tmp_path, monkeypatch):
    """Ctrl-C taken by another thread can be raised by os.fork itself once the child exists
    (from an at-fork hook such as logging's): the child, whose pid is lost, is killed and
    reaped, and the signal mask, the garbage collector and the fds are as before."""
    real_fork, children = os.fork, []

    def fork():
        pid = real_fork()
        if pid:
            children.append(pid)
            raise KeyboardInterrupt  # in this process, after the fork
        return pid

    fds = sorted(os.listdir("/proc/self/fd"))
    gc_before = gc.isenabled()
    ran = []
    monkeypatch.setattr(os, "fork", fork)
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        beside_forked_child(_pid_then(tmp_path, lambda: time.sleep(60)), lambda: ran.append(1), 5)
    monkeypatch.undo()
    assert time.monotonic() - started < 20
    assert ran == [] and len(children) == 1
    assert _reaped(children[0])
    assert gc.isenabled() == gc_before
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, ())
    assert sorted(os.listdir("/proc/self/fd")) == fds


def test_file_descriptors_above_1024_are_fine(tmp_path):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if max(soft, hard if hard != resource.RLIM_INFINITY else 4096) < 1200:
        pytest.skip(f"this process may open only {soft} / {hard} files")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1200), hard))
    held = []
    try:
        while len(held) < 1100:
            held.append(os.open(os.devnull, os.O_RDONLY))
        assert beside_forked_child(lambda: (tmp_path / "c").write_text("c"), lambda: None) is None
    finally:
        for fd in held:
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    assert (tmp_path / "c").read_text() == "c"


def test_a_failure_here_stops_the_child_and_is_raised(tmp_path):
    def own():
        _wait_for(tmp_path / "pid")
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
    main = threading.main_thread()
    others = [t for t in threading.enumerate() if t is not main and not t.daemon]
    assert may_fork_a_helper() == (not others)  # threads an earlier test may have left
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
