"""Writing a solution as OpenSim files: one .sto table per quantity, a Moco-style solution
file, ``summary.json`` and the IPOPT log.

The folder is written under a temporary name beside its destination and moved into place at
the end, so an interrupted write never leaves a folder that looks complete. An existing folder
is refused unless ``overwrite=True``, and even then only a results folder of this package (or
an empty folder) is replaced: see :func:`check_replaceable`.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ..forked_child import beside_forked_child
from ..parallelism import may_fork_a_helper
from .storage import ColumnFormatter, leftover_temporary_files, write_storage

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
IPOPT_LOG = "ipopt.log"
#: written beside the solution by ``workflow.solve_config``: the effective configuration (JSON,
#: absolute paths), and the mark of a solve that did not converge
CONFIG_FILE = "config.json"
NOT_CONVERGED_FILE = "NOT_CONVERGED.txt"
#: a batch trial's record of how its results came about (``batch``)
BATCH_MARKER = "batch_trial.json"
#: what else the package writes into a results folder: the report and its pages (``report``),
#: the demo's figure
OTHER_RESULT_ENTRIES = (
    CONFIG_FILE,
    NOT_CONVERGED_FILE,
    BATCH_MARKER,
    "report.pdf",
    "report_png",
    "demo.png",
)
#: every name a results folder of this package may hold: only such a folder is replaced
RESULT_ENTRIES = frozenset(
    [*TABLES, "moments_Nm.sto", MOCO_SOLUTION, SUMMARY, IPOPT_LOG, *OTHER_RESULT_ENTRIES]
)
#: the report's page files (``page01_summary.png`` ...), all its PNG folder may hold
REPORT_PAGE_PNG = re.compile(r"page\d{2}_.*\.png")
#: what a report killed mid-write (SIGKILL, power loss) leaves in a results folder: its PNG
#: staging folder, the old pages set aside, the PDF's temporary file (still ours to replace)
REPORT_LEFTOVER = re.compile(r"\.report_png\..+\.(partial|old)|\.report\.pdf\.partial")


def _versions() -> dict:
    import casadi

    from .. import __version__

    return {"muscle_redundancy": __version__, "casadi": casadi.__version__, "numpy": np.__version__}


def _locations(path) -> set[Path]:
    """Where a path is: as written (absolute) and with its symbolic links resolved."""
    return {Path(os.path.abspath(path)), Path(path).resolve()}


def holds(folder, path) -> bool:
    """Whether ``path`` is ``folder`` or inside it, through symbolic links or not."""
    return any(f == p or f in p.parents for f in _locations(folder) for p in _locations(path))


def check_creatable(path, what: str) -> None:
    """Raise ``ValueError`` unless ``path`` (a folder or file to make) can be made: its nearest
    existing parent is a folder this process may write in. ``what`` names it in the message
    ("the output folder")."""
    parent = Path(os.path.abspath(path)).parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        problem = "is a file"
    elif not os.access(parent, os.W_OK | os.X_OK):
        problem = "is not writable"
    else:
        return
    raise ValueError(f"cannot make {what} {str(path)!r}: {str(parent)!r} {problem}")


def check_replaceable(folder, keep=()) -> None:
    """Raise ``FileExistsError`` unless the existing ``folder`` may be replaced by new results:
    a real folder (not a symbolic link), either empty or a results folder of this package (it
    has ``summary.json`` and nothing but what the package writes there, ``RESULT_ENTRIES``),
    holding none of the paths in ``keep`` (the trial's inputs, its configuration file:
    replacing the folder would delete them), neither the current folder nor one that holds
    it."""
    folder = Path(folder)
    nothing = "Nothing was overwritten or deleted"
    if folder.is_symlink():
        raise FileExistsError(
            f"output folder {str(folder)!r} is a symbolic link; name the folder it points to, "
            f"or another one. {nothing}."
        )
    if not folder.is_dir():
        raise FileExistsError(
            f"output {str(folder)!r} is a file, not a results folder. {nothing}; choose "
            "another output folder."
        )
    if holds(folder, Path.cwd()):
        raise FileExistsError(
            f"output folder {str(folder)!r} is (or holds) the current folder, which cannot be "
            f"replaced. {nothing}; choose another output folder."
        )
    inside = [str(p) for p in keep if holds(folder, p)]
    if inside:
        raise FileExistsError(
            f"output folder {str(folder)!r} holds files of this trial ({', '.join(inside)}); "
            f"replacing the folder would delete them. {nothing}; choose an output folder that "
            "does not contain them."
        )
    entries = sorted(p.name for p in folder.iterdir())
    if entries and SUMMARY not in entries:
        raise FileExistsError(
            f"output folder {str(folder)!r} is not a results folder of muscle-redundancy (it has "
            f"no {SUMMARY}), and only those are replaced. {nothing}; choose another output "
            "folder, or empty it yourself."
        )
    foreign = [
        name
        for name in entries
        if name not in RESULT_ENTRIES and not REPORT_LEFTOVER.fullmatch(name)
    ]
    pages = folder / "report_png"
    if pages.is_dir() and not pages.is_symlink():
        foreign += [f"report_png/{p.name}" for p in sorted(pages.iterdir())
                    if not (REPORT_PAGE_PNG.fullmatch(p.name) and p.is_file())]
    elif pages.exists():
        foreign.append("report_png")
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5
                                          else "")
        raise FileExistsError(
            f"output folder {str(folder)!r} holds more than results of muscle-redundancy "
            f"({shown}); replacing the folder would delete them. {nothing}; move them out, or "
            "choose another output folder."
        )


def write_solution(solution, folder, overwrite: bool = False) -> Path:
    """Write ``solution`` into ``folder`` (created); returns the folder. An existing folder is
    an error, unless ``overwrite`` and it may be replaced (:func:`check_replaceable`)."""
    folder = Path(folder)
    if folder.exists() and not overwrite:
        raise FileExistsError(
            f"output folder {folder} already exists; choose another folder or pass "
            "--overwrite (overwrite=True) to replace it"
        )
    if folder.exists():
        check_replaceable(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial", dir=folder.parent)
    )
    try:
        status = {"status": solution.status, "converged": str(solution.converged).lower()}
        write_tables(staging, solution.time_s, solution_tables(solution), status)
        summary = solution.summary()
        summary["versions"] = _versions()
        (staging / SUMMARY).write_text(json.dumps(summary, indent=2, default=_json_default))
        (staging / IPOPT_LOG).write_text(
            solution.ipopt_log
            or f"no IPOPT log was recorded for this {solution.formulation} solution (static "
            "optimization solves its frames by a Newton method, with a silent IPOPT fallback)\n"
        )
        os.chmod(staging, 0o755)
        replace_folder(staging, folder)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return folder


def replace_folder(staging: Path, folder: Path) -> None:
    """Move the complete ``staging`` folder to ``folder``. An existing ``folder`` is moved
    aside first, under a fresh name (an existing '.NAME.old' may be the user's), and deleted
    once the new one is in place; if that move fails, the old folder goes back."""
    folder = Path(folder)
    if not folder.exists():
        os.replace(staging, folder)
        return
    backup = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
    try:
        os.replace(folder, backup)
    except BaseException:
        backup.rmdir()
        raise
    try:
        os.replace(staging, folder)
    except BaseException:
        os.replace(backup, folder)  # the old folder back in its place
        raise
    shutil.rmtree(backup)


def solution_tables(solution) -> dict:
    """file name -> (table name, {label: (n_times,) values}[, header]) of every .sto file of a
    solution (the header: keys of that file's own, besides those all files get)."""
    tables = {}
    for file_name, (attribute, title) in TABLES.items():
        table = getattr(solution, attribute)
        tables[file_name] = (title, {str(c): table[c].to_numpy() for c in table.columns})
    moments = {}
    for coordinate in solution.moments_id_Nm.columns:
        moments[f"{coordinate}_moment_id"] = solution.moments_id_Nm[coordinate].to_numpy()
        moments[f"{coordinate}_moment_muscles"] = solution.muscle_moments_Nm[coordinate].to_numpy()
        moments[f"{coordinate}_moment_reserve"] = solution.reserve_torques_Nm[coordinate].to_numpy()
    tables["moments_Nm.sto"] = ("joint moments (N m)", moments)
    moco = moco_columns(solution)
    scale = solution.settings.get("reserve_scale_Nm", 1.0)
    tables[MOCO_SOLUTION] = ("muscle_redundancy solution", moco, moco_header(moco, scale))
    return tables


#: tables a forked child writes while this process writes the others: they share no column
#: with the others (the rest share the activations, excitations and normalized tendon forces
#: with the Moco-style file, formatted once by one ColumnFormatter); the two parts take about
#: as long for a static optimization (0.36 s and 0.29 s for the 3D case)
CHILD_TABLES = (
    "fiber_lengths_normalized.sto",
    "fiber_velocities_normalized.sto",
    "tendon_forces_N.sto",
)
#: below this many values the tables are written in this process alone (forking the command
#: line's process takes about 10 ms, a large process's longer)
PARALLEL_MIN_VALUES = 200_000
#: a child that takes longer than this is killed and its tables are written here
CHILD_TIMEOUT_S = 60.0


def write_tables(folder: Path, time_s, tables: dict, header: dict, parallel: bool | None = None):
    """Write ``tables`` (see :func:`solution_tables`) as .sto files into ``folder``.

    Formatting the numbers is most of the time (about 1 us a value; a 1131-frame 3D static
    optimization has 900,000). ``parallel`` (default: for at least ``PARALLEL_MIN_VALUES``
    values, where :func:`~muscle_redundancy.parallelism.may_fork_a_helper`) splits the work:
    a forked child process writes the ``CHILD_TABLES`` while this process writes the rest
    (:func:`~muscle_redundancy.forked_child.beside_forked_child`; the child only formats
    numbers and writes files). If the child fails, is killed or takes longer than
    ``CHILD_TIMEOUT_S``, this process removes its temporary files and writes its tables
    itself, with a warning that says why; an error is then raised here, with its usual
    message, and a complete folder never depends on the child.
    Files of the same names in ``folder`` are replaced: it is meant for a fresh staging folder.
    """
    if parallel is None:
        size = sum(len(time_s) * len(table[1]) for table in tables.values())
        parallel = size >= PARALLEL_MIN_VALUES and may_fork_a_helper()
    child_part = [name for name in tables if name in CHILD_TABLES] if parallel else []
    own_part = [name for name in tables if name not in child_part]

    def write(names) -> None:
        formatter = ColumnFormatter()  # the files share columns: each is formatted once
        for name in names:
            title, columns, *own = tables[name]  # (title, columns[, the file's own header])
            write_storage(
                folder / name,
                time_s,
                columns,
                name=title,
                extra_header={**header, **(own[0] if own else {})},
                overwrite=True,  # a file of a failed child, in our own staging folder
                formatter=formatter,
            )

    if not child_part:
        write(own_part)
        return
    try:
        why_not = beside_forked_child(
            lambda: write(child_part), lambda: write(own_part), CHILD_TIMEOUT_S
        )
    except BaseException:
        _remove_temporary_files(folder, child_part)
        raise
    if why_not is not None:
        _remove_temporary_files(folder, child_part)
        warnings.warn(
            f"writing {', '.join(child_part)} in a helper process did not work ({why_not}); "
            "this process wrote them instead",
            RuntimeWarning,
            stacklevel=3,
        )
        write(child_part)


def _remove_temporary_files(folder: Path, names) -> None:
    """The temporary files ``write_storage`` left for ``names`` (a child killed mid-write)."""
    for name in names:
        for leftover in leftover_temporary_files(folder / name):
            leftover.unlink(missing_ok=True)


#: formulations whose solution has no tendon state (MocoInverse's rigid tendon has none)
RIGID_FORMULATIONS = ("rigid", "static-optimization")


def moco_columns(solution) -> dict:
    """Columns labelled and ordered as in a MocoTrajectory file: the states
    /forceset/<muscle>/activation and, for a compliant tendon, /forceset/<muscle>/
    normalized_tendon_force; then the controls /forceset/<muscle> (excitation) and
    /forceset/reserve_<coordinate> (reserve control)."""
    columns = {}
    compliant = str(solution.formulation) not in RIGID_FORMULATIONS
    for muscle in solution.activations.columns:
        columns[f"/forceset/{muscle}/activation"] = solution.activations[muscle].to_numpy()
        if compliant:
            columns[f"/forceset/{muscle}/normalized_tendon_force"] = (
                solution.tendon_forces_normalized[muscle].to_numpy()
            )
    for muscle in solution.excitations.columns:
        columns[f"/forceset/{muscle}"] = solution.excitations[muscle].to_numpy()
    scale = solution.settings.get("reserve_scale_Nm", 1.0)
    for coordinate in solution.reserve_torques_Nm.columns:
        columns[f"/forceset/reserve_{coordinate}"] = (
            solution.reserve_torques_Nm[coordinate].to_numpy() / scale
        )
    return columns


def moco_header(columns, reserve_scale_Nm: float = 1.0) -> dict:
    """The header keys that let ``opensim.MocoTrajectory(path)`` read ``moco_columns``: how
    many of the columns are states, controls, and (none) multipliers, derivatives, slacks and
    parameters; and ``reserve_controls``, which says that the reserve controls are the torques
    divided by ``reserve_scale_Nm`` (a replay needs CoordinateActuators of that optimal
    force)."""
    state_names = ("/activation", "/normalized_tendon_force")
    states = sum(1 for label in columns if label.endswith(state_names))
    scale = f"{reserve_scale_Nm:g}"
    if float(scale) != reserve_scale_Nm:
        scale = repr(float(reserve_scale_Nm))
    return {
        "reserve_controls": (
            f"normalized: reserve torque (N m) / reserve_scale_Nm {scale}; replay with "
            f"CoordinateActuators of optimal_force {scale}"
        ),
        "num_states": states,
        "num_controls": len(columns) - states,
        "num_multipliers": 0,
        "num_derivatives": 0,
        "num_slacks": 0,
        "num_parameters": 0,
    }


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
