"""Writing a solution's .sto files: split between this process and a forked child, or not, the
files are the same; a child that fails, is killed or cannot be forked costs time and a
warning, never a file."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

import muscle_redundancy.io.solution_files as solution_files
import muscle_redundancy.io.storage as storage
from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.io.solution_files import check_replaceable
from muscle_redundancy.io.storage import read_storage
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.static_optimization import static_optimization_solution

needs_fork = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the tables are split with os.fork on Linux only"
)


@pytest.fixture(scope="module")
def solution():
    return static_optimization_solution(make_example().trial, Settings())


def _write(solution, folder, parallel):
    folder.mkdir()
    tables = solution_files.solution_tables(solution)
    solution_files.write_tables(folder, solution.time_s, tables, {"status": "x"}, parallel)
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def _in_the_child(action):
    """A ``write_storage`` that does ``action()`` first when it runs in a forked child."""
    real, parent = storage.write_storage, os.getpid()

    def write_storage(path, *args, **kwargs):
        if os.getpid() != parent:
            action()
        return real(path, *args, **kwargs)

    return write_storage


def test_tables_cover_every_file(solution):
    names = set(solution_files.solution_tables(solution))
    assert names == {*solution_files.TABLES, "moments_Nm.sto", solution_files.MOCO_SOLUTION}
    assert set(solution_files.CHILD_TABLES) < names


@needs_fork
def test_split_writing_gives_the_same_files(solution, tmp_path, monkeypatch):
    alone = _write(solution, tmp_path / "alone", parallel=False)
    written_here = []
    real = storage.write_storage
    parent = os.getpid()

    def spy(path, *args, **kwargs):
        if os.getpid() == parent:  # the child's list is its own copy
            written_here.append(path.name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(solution_files, "write_storage", spy)
    split = _write(solution, tmp_path / "split", parallel=True)
    assert split == alone
    assert len(alone) == len(solution_files.solution_tables(solution))
    assert set(written_here) == set(alone) - set(solution_files.CHILD_TABLES)  # the child did
    table = read_storage(tmp_path / "split" / "fiber_lengths_normalized.sto")
    assert table.values.shape == solution.fiber_lengths_normalized.shape


@needs_fork
def test_a_failing_child_is_replaced_by_this_process(solution, tmp_path, monkeypatch):
    def fail():
        raise OSError("disk full (simulated, in the child)")

    monkeypatch.setattr(solution_files, "write_storage", _in_the_child(fail))
    with pytest.warns(RuntimeWarning, match=r"tendon_forces_N\.sto.*disk full.*wrote them"):
        split = _write(solution, tmp_path / "split", parallel=True)
    monkeypatch.undo()
    assert split == _write(solution, tmp_path / "alone", parallel=False)


@needs_fork
def test_a_child_killed_mid_write_leaves_no_temporary_file(solution, tmp_path, monkeypatch):
    real_fsync, parent = os.fsync, os.getpid()

    def fsync(fd):
        if os.getpid() != parent:  # the temporary file exists and is half written
            os.kill(os.getpid(), signal.SIGKILL)
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)  # the one os module, storage's too
    with pytest.warns(RuntimeWarning, match="without a report"):
        split = _write(solution, tmp_path / "split", parallel=True)
    monkeypatch.undo()
    assert split == _write(solution, tmp_path / "alone", parallel=False)  # no .tmp among them


@needs_fork
def test_no_fork_writes_everything_here(solution, tmp_path, monkeypatch):
    def no_fork():
        raise OSError("Resource temporarily unavailable (simulated)")

    monkeypatch.setattr(os, "fork", no_fork)
    with pytest.warns(RuntimeWarning, match="could not fork"):
        written = _write(solution, tmp_path / "nofork", parallel=True)
    assert set(written) == set(solution_files.solution_tables(solution))


def test_the_default_splits_only_large_tables_where_a_helper_may_run(
    solution, tmp_path, monkeypatch
):
    calls = []
    monkeypatch.setattr(
        solution_files,
        "beside_forked_child",
        lambda child, own, timeout_s: calls.append(timeout_s) or own() or child(),
    )
    monkeypatch.setattr(solution_files, "may_fork_a_helper", lambda: True)
    _write(solution, tmp_path / "small", parallel=None)
    assert calls == []  # the example's tables are far below PARALLEL_MIN_VALUES
    monkeypatch.setattr(solution_files, "PARALLEL_MIN_VALUES", 0)
    _write(solution, tmp_path / "large", parallel=None)
    assert calls == [solution_files.CHILD_TIMEOUT_S]
    monkeypatch.setattr(solution_files, "may_fork_a_helper", lambda: False)
    _write(solution, tmp_path / "no_helper", parallel=None)
    assert len(calls) == 1


@needs_fork
def test_an_error_of_this_process_is_raised(solution, tmp_path):
    folder = tmp_path / "gone"  # never created: every write fails, in both processes
    tables = solution_files.solution_tables(solution)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        solution_files.write_tables(folder, solution.time_s, tables, {}, parallel=True)


@pytest.mark.skipif(os.name != "posix", reason="file modes and the umask are POSIX")
def test_result_files_are_readable_by_others_as_the_umask_allows(solution, tmp_path):
    """Written through temporary files, yet with the permissions a plain open() gives, not
    mkstemp's owner-only 0600 (colleagues on a shared file system must read the results)."""
    from muscle_redundancy.batch import BatchSummary
    from muscle_redundancy.io.solution_files import write_solution

    previous = os.umask(0o022)
    try:
        folder = write_solution(solution, tmp_path / "results")
        summary = BatchSummary(rows=[], output_root=tmp_path, wall_time_s=0.0)
        written = [*folder.iterdir(), *summary.write()]
        os.umask(0o077)
        private = storage.write_storage(tmp_path / "private.sto", [0.0, 1.0], {"a": [0.0, 1.0]})
    finally:
        os.umask(previous)
    assert any(p.suffix == ".sto" for p in written) and any(p.suffix == ".csv" for p in written)
    for path in written:
        assert path.stat().st_mode & 0o777 == 0o644, path.name
    assert folder.stat().st_mode & 0o777 == 0o755
    assert private.stat().st_mode & 0o777 == 0o600  # a stricter umask is respected


def test_a_static_optimization_says_why_its_ipopt_log_is_empty(solution, tmp_path):
    from muscle_redundancy.io.solution_files import write_solution

    log = (write_solution(solution, tmp_path / "so") / "ipopt.log").read_text()
    assert solution.formulation == "static-optimization" and not solution.ipopt_log
    assert log.startswith("no IPOPT log was recorded for this static-optimization solution")


def test_the_moco_solution_says_its_reserve_controls_are_normalized(tmp_path):
    """moco_solution.sto's reserve controls are the torques divided by reserve_scale_Nm; its
    header says so and names the optimal force a replay's CoordinateActuators need (a
    key=value line, as OpenSim's readers take)."""
    import numpy as np

    from muscle_redundancy.io.solution_files import MOCO_SOLUTION, write_solution

    solution = static_optimization_solution(make_example().trial, Settings(reserve_scale_Nm=2.5))
    folder = write_solution(solution, tmp_path / "so")
    moco = read_storage(folder / MOCO_SOLUTION)
    assert moco.header["reserve_controls"] == (
        "normalized: reserve torque (N m) / reserve_scale_Nm 2.5; replay with "
        "CoordinateActuators of optimal_force 2.5"
    )
    reserves = read_storage(folder / "reserve_torques_Nm.sto")
    controls = [moco.column(f"/forceset/reserve_{c}") for c in reserves.labels]
    np.testing.assert_allclose(np.column_stack(controls) * 2.5, reserves.values, rtol=1e-12)
    assert "reserve_controls" not in reserves.header  # the Moco-style file's own line
    default = solution_files.moco_header({}, 150.0)["reserve_controls"]
    assert "reserve_scale_Nm 150;" in default and default.endswith("optimal_force 150")


def _files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_overwrite_replaces_a_results_folder_or_an_empty_one(solution, tmp_path):
    results = solution.write(tmp_path / "results")
    (results / "activations.sto").write_text("stale")
    solution.write(results, overwrite=True)
    assert (results / "activations.sto").read_text() != "stale"
    (tmp_path / "empty").mkdir()
    solution.write(tmp_path / "empty", overwrite=True)
    assert "summary.json" in _files(tmp_path / "empty")


def test_overwrite_refuses_a_folder_that_is_not_results_and_deletes_nothing(
    solution, tmp_path, monkeypatch
):
    data = tmp_path / "subject01"
    data.mkdir()
    (data / "subject01.osim").write_text("<OpenSimDocument/>")
    with pytest.raises(FileExistsError, match="not a results folder.*no summary.json"):
        solution.write(data, overwrite=True)
    assert _files(data) == ["subject01.osim"]
    assert _files(tmp_path) == ["subject01"]  # no staging or backup folder left beside it
    (tmp_path / "a_file").write_text("keep")
    with pytest.raises(FileExistsError, match="is a file"):
        solution.write(tmp_path / "a_file", overwrite=True)
    assert (tmp_path / "a_file").read_text() == "keep"
    results = solution.write(tmp_path / "results")
    monkeypatch.chdir(results)
    for folder in (results, tmp_path, "."):
        with pytest.raises(FileExistsError, match="current folder"):
            solution.write(folder, overwrite=True)
    assert "summary.json" in _files(results)


def test_a_results_folder_holding_an_input_is_not_replaced(solution, tmp_path):
    results = solution.write(tmp_path / "results")
    model = results / "model.osim"
    model.write_text("<OpenSimDocument/>")
    with pytest.raises(FileExistsError, match="holds files of this trial.*model.osim"):
        check_replaceable(results, [model])
    with pytest.raises(FileExistsError, match="holds files of this trial"):
        check_replaceable(results, [results])  # a muscle-analysis folder given as the output
    model.unlink()
    check_replaceable(results, [tmp_path / "elsewhere.osim"])


def test_a_results_folder_holding_anything_else_is_not_replaced(solution, tmp_path):
    results = solution.write(tmp_path / "results")
    nested = solution.write(results / "static_optimization")  # results inside results
    (results / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"holds more than results.*notes.txt, "
                                              "static_optimization"):
        solution.write(results, overwrite=True)
    assert (results / "notes.txt").read_text() == "mine" and (nested / "summary.json").exists()
    (results / "notes.txt").unlink()
    import shutil

    shutil.rmtree(nested)
    (results / "report_png").mkdir()  # what the package itself writes there is replaced
    (results / "report_png" / "page01_summary.png").write_bytes(b"\x89PNG")
    (results / "report.pdf").write_text("%PDF")
    (results / "report_png" / "notes.txt").write_text("mine")  # but not the user's files
    with pytest.raises(FileExistsError, match=r"holds more than results.*report_png/notes.txt"):
        solution.write(results, overwrite=True)
    (results / "report_png" / "notes.txt").unlink()
    # what a report killed mid-write leaves is the package's too
    (results / ".report_png.k3x9.partial").mkdir()
    (results / ".report_png.k3x9.partial" / "page01_summary.png").write_bytes(b"\x89PNG")
    (results / ".report.pdf.partial").write_text("%PD")
    solution.write(results, overwrite=True)
    assert not (results / "report.pdf").exists()
    assert not any(p.name.startswith(".report") for p in results.iterdir())


def test_replacing_a_folder_that_cannot_be_moved_aside_leaves_nothing_behind(tmp_path, monkeypatch):
    from muscle_redundancy.io import solution_files as files

    old, new = tmp_path / "results", tmp_path / ".results.partial"
    old.mkdir()
    new.mkdir()
    real_replace = os.replace

    def refused(source, target):
        if Path(source) == old:
            raise PermissionError("moving the old folder aside is refused")
        return real_replace(source, target)

    monkeypatch.setattr(files.os, "replace", refused)
    with pytest.raises(PermissionError):
        files.replace_folder(new, old)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".results.partial", "results"]


def test_the_names_of_what_the_package_writes_are_known_to_the_guard():
    from muscle_redundancy import batch, workflow

    for name in (workflow.CONFIG_FILE, workflow.NOT_CONVERGED_FILE, batch.BATCH_MARKER,
                 "report.pdf", "report_png", "demo.png", *solution_files.TABLES):
        assert name in solution_files.RESULT_ENTRIES, name


def test_a_symbolic_link_is_not_replaced_and_a_users_old_folder_is_kept(solution, tmp_path):
    results = solution.write(tmp_path / "results")
    link = tmp_path / "link"
    link.symlink_to(results)
    with pytest.raises(FileExistsError, match="is a symbolic link"):
        solution.write(link, overwrite=True)
    assert link.is_symlink() and (results / "summary.json").exists()
    mine = tmp_path / ".results.old"  # the name the old results were once moved to
    mine.mkdir()
    (mine / "backup.txt").write_text("mine")
    solution.write(results, overwrite=True)
    assert (mine / "backup.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".results.old", "link", "results"]


def test_an_input_reached_through_a_link_is_still_held(solution, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "model.osim").write_text("<OpenSimDocument/>")
    results = solution.write(tmp_path / "results")
    (results / "model.osim").symlink_to(data / "model.osim")  # the trial names the link
    with pytest.raises(FileExistsError, match="holds files of this trial"):
        check_replaceable(results, [results / "model.osim"])
