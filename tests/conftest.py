"""Shared pytest fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels_in_a_fresh_folder(tmp_path_factory):
    """The compiled derivative kernels go to a folder of this test session, so that the tests
    neither depend on nor write into the user's cache."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MRS_COMPILED_DIR", str(tmp_path_factory.mktemp("compiled")))
        yield


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared data folder: $MRS_SHARED, else <project root>/../shared.

    Skips the test if the folder is absent, except under CI=true where that is a failure.
    """
    path = Path(os.environ.get("MRS_SHARED", PROJECT_ROOT.parent / "shared")).resolve()
    if not (path / "data").is_dir():
        reason = (
            f"shared data folder {str(path)!r} not found (set MRS_SHARED to the folder that "
            "holds data/ and reference/)"
        )
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def _skip_or_fail(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def opensim_required() -> None:
    """Skips the test when the OpenSim worker cannot import opensim (a failure under CI=true)."""
    from muscle_redundancy.io.muscle_analysis import opensim_available, opensim_python

    if not opensim_available():
        _skip_or_fail(
            f"opensim cannot be imported by {opensim_python()} (needed for muscle analysis; "
            'pip install "muscle-redundancy[opensim]" or set MRS_OPENSIM_PYTHON)'
        )


@pytest.fixture
def rounded_moments(tmp_path):
    """make(moments_file, end_s) -> a copy of the moments cut at end_s whose last time stamp
    is rounded down by 1.5 us, as OpenSim writes 2.4999985 for 2.5 s."""
    import numpy as np

    from muscle_redundancy.io.storage import read_storage, write_storage

    def make(source: Path, end_s: float) -> Path:
        table = read_storage(source)
        last = int(np.searchsorted(table.time_s, end_s + 1e-9))
        time = table.time_s[:last].copy()
        assert time[-1] == pytest.approx(end_s)
        time[-1] -= 1.5e-6
        rounded = tmp_path / "rounded_ID.sto"
        write_storage(rounded, time, (list(table.labels), table.values[:last]))
        return rounded

    return make


@pytest.fixture
def modules_after():
    """``modules_after(code, *modules)``: which of ``modules`` are imported after running
    ``code`` in a fresh interpreter (the import-time tests: what the package loads for a task)."""
    import subprocess
    import sys

    def run(code: str, *modules: str) -> dict[str, bool]:
        probe = f"{code}\nimport sys\nprint(*[m in sys.modules for m in {list(modules)!r}])\n"
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                             check=True)
        return dict(zip(modules, (word == "True" for word in out.stdout.split()), strict=True))

    return run
