"""Writing a solution as OpenSim files: one .sto table per quantity, a Moco-style solution
file, ``summary.json`` and the IPOPT log.

The folder is written under a temporary name beside its destination and moved into place at
the end, so an interrupted write never leaves a folder that looks complete. An existing folder
is refused unless ``overwrite=True``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .storage import ColumnFormatter, write_storage

#: file name -> (Solution attribute, table name)
TABLES = {
    "excitations.sto": ("excitations", "excitations"),
    "activations.sto": ("activations", "activations"),
    "tendon_forces_normalized.sto": ("tendon_forces_normalized", "normalized tendon force FT/FM0"),
    "tendon_forces_N.sto": ("tendon_forces_N", "tendon force (N)"),
    "fiber_lengths_normalized.sto": ("fiber_lengths_normalized", "normalized fiber length lM/lM0"),
    "fiber_velocities_normalized.sto": (
        "fiber_velocities_normalized",
        "normalized fiber velocity vM/vMmax",
    ),
    "reserve_torques_Nm.sto": ("reserve_torques_Nm", "reserve torques (N m)"),
}

SUMMARY = "summary.json"
MOCO_SOLUTION = "moco_solution.sto"


def _versions() -> dict:
    import casadi

    from .. import __version__

    return {"muscle_redundancy": __version__, "casadi": casadi.__version__, "numpy": np.__version__}


def write_solution(solution, folder, overwrite: bool = False) -> Path:
    """Write ``solution`` into ``folder`` (created); returns the folder."""
    folder = Path(folder)
    if folder.exists() and not overwrite:
        raise FileExistsError(
            f"output folder {folder} already exists; choose another folder or pass "
            "--overwrite (overwrite=True) to replace it"
        )
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial", dir=folder.parent)
    )
    try:
        status = {"status": solution.status, "converged": str(solution.converged).lower()}
        time = solution.time_s
        formatter = ColumnFormatter()  # the files share columns: each is formatted once
        for file_name, (attribute, title) in TABLES.items():
            table = getattr(solution, attribute)
            write_storage(
                staging / file_name,
                time,
                (list(table.columns), table.to_numpy()),
                name=title,
                extra_header=status,
                formatter=formatter,
            )
        moments = {}
        for coordinate in solution.moments_id_Nm.columns:
            moments[f"{coordinate}_moment_id"] = solution.moments_id_Nm[coordinate].to_numpy()
            moments[f"{coordinate}_moment_muscles"] = solution.muscle_moments_Nm[
                coordinate
            ].to_numpy()
            moments[f"{coordinate}_moment_reserve"] = solution.reserve_torques_Nm[
                coordinate
            ].to_numpy()
        write_storage(
            staging / "moments_Nm.sto",
            time,
            moments,
            name="joint moments (N m)",
            extra_header=status,
            formatter=formatter,
        )
        write_storage(
            staging / MOCO_SOLUTION,
            time,
            moco_columns(solution),
            name="muscle_redundancy solution",
            extra_header=status,
            formatter=formatter,
        )
        summary = solution.summary()
        summary["versions"] = _versions()
        (staging / SUMMARY).write_text(json.dumps(summary, indent=2, default=_json_default))
        (staging / "ipopt.log").write_text(solution.ipopt_log or "")
        os.chmod(staging, 0o755)
        if folder.exists():
            backup = folder.with_name(f".{folder.name}.old")
            if backup.exists():
                shutil.rmtree(backup)
            os.replace(folder, backup)
            os.replace(staging, folder)
            shutil.rmtree(backup)
        else:
            os.replace(staging, folder)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return folder


def moco_columns(solution) -> dict:
    """Columns labelled as in a MocoSolution: /forceset/<muscle>/activation (state),
    /forceset/<muscle> (excitation, the control), /forceset/<muscle>/normalized_tendon_force,
    /forceset/reserve_<coordinate> (reserve control)."""
    columns = {}
    for muscle in solution.activations.columns:
        columns[f"/forceset/{muscle}/activation"] = solution.activations[muscle].to_numpy()
        columns[f"/forceset/{muscle}/normalized_tendon_force"] = solution.tendon_forces_normalized[
            muscle
        ].to_numpy()
    for muscle in solution.excitations.columns:
        columns[f"/forceset/{muscle}"] = solution.excitations[muscle].to_numpy()
    scale = solution.settings.get("reserve_scale_Nm", 1.0)
    for coordinate in solution.reserve_torques_Nm.columns:
        columns[f"/forceset/reserve_{coordinate}"] = (
            solution.reserve_torques_Nm[coordinate].to_numpy() / scale
        )
    return columns


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
