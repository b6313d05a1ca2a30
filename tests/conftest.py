"""Shared pytest fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]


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
