"""Writing a solution's .sto files: split between this process and a forked child, or not, the
files are the same; a child that fails or cannot be forked costs time, never a file."""

from __future__ import annotations

import os
import sys

import pytest

import muscle_redundancy.io.solution_files as solution_files
from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.io.storage import read_storage
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.static_optimization import static_optimization_solution

needs_fork = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the tables are split with os.fork on Linux only"
)


@pytest.fixture(scope="module")
def solution():
    return static_optimization_solution(make_example().trial, Settings())


def _record_forks(monkeypatch) -> list[int]:
    """The pids of the children write_tables forks from now on."""
    pids, real_fork = [], solution_files._fork

    def fork():
        pid = real_fork()
        if pid:
            pids.append(pid)
        return pid

    monkeypatch.setattr(solution_files, "_fork", fork)
    return pids


def _write(solution, folder, parallel):
    folder.mkdir()
    tables = solution_files.solution_tables(solution)
    solution_files.write_tables(folder, solution.time_s, tables, {"status": "x"}, parallel)
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def test_tables_cover_every_file(solution):
    names = set(solution_files.solution_tables(solution))
    assert names == {*solution_files.TABLES, "moments_Nm.sto", solution_files.MOCO_SOLUTION}
    assert set(solution_files.CHILD_TABLES) < names


@needs_fork
def test_split_writing_gives_the_same_files(solution, tmp_path, monkeypatch):
    alone = _write(solution, tmp_path / "alone", parallel=False)
    children = _record_forks(monkeypatch)
    split = _write(solution, tmp_path / "split", parallel=True)
    assert len(children) == 1
    assert split == alone
    assert len(alone) == len(solution_files.solution_tables(solution))
    table = read_storage(tmp_path / "split" / "fiber_lengths_normalized.sto")  # a child's file
    assert table.values.shape == solution.fiber_lengths_normalized.shape


@needs_fork
def test_a_failing_child_is_replaced_by_this_process(solution, tmp_path, monkeypatch):
    parent = os.getpid()
    real_write_storage = solution_files.write_storage

    def fails_in_the_child(path, *args, **kwargs):
        if os.getpid() != parent:
            raise OSError("disk full (simulated, in the child)")
        return real_write_storage(path, *args, **kwargs)

    monkeypatch.setattr(solution_files, "write_storage", fails_in_the_child)
    children = _record_forks(monkeypatch)
    split = _write(solution, tmp_path / "split", parallel=True)
    assert len(children) == 1
    monkeypatch.setattr(solution_files, "write_storage", real_write_storage)
    assert split == _write(solution, tmp_path / "alone", parallel=False)
    assert not [p for p in (tmp_path / "split").iterdir() if p.name.startswith(".")]


def test_no_fork_writes_everything_here(solution, tmp_path, monkeypatch):
    monkeypatch.setattr(solution_files, "_fork", lambda: None)
    written = _write(solution, tmp_path / "nofork", parallel=True)
    assert set(written) == set(solution_files.solution_tables(solution))


@needs_fork
def test_an_error_of_this_process_is_raised_after_the_child_ended(
    solution, tmp_path, monkeypatch
):
    folder = tmp_path / "gone"  # never created: every write fails, in both processes
    tables = solution_files.solution_tables(solution)
    children = _record_forks(monkeypatch)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        solution_files.write_tables(folder, solution.time_s, tables, {}, parallel=True)
    assert len(children) == 1
    with pytest.raises(ChildProcessError):
        os.waitpid(children[0], os.WNOHANG)  # the child was waited for: not even a zombie
