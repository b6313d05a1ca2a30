"""Reading results back for plotting and comparison.

Two sources end up in the same structure, :class:`LoadedResults`:

* a results folder written by :func:`muscle_redundancy.io.solution_files.write_solution`
  (``load_results``): every table the folder holds plus ``summary.json``;
* a reference solution from another tool (``load_reference``): a MocoInverse solution ``.sto``
  (activations from ``/forceset/<m>/activation``, excitations from ``/forceset/<m>``, normalized
  tendon forces from ``/forceset/<m>/normalized_tendon_force`` when the muscles are compliant) or
  an OpenSim Static Optimization ``*_activation.sto`` (plain muscle columns).

Tables are pandas DataFrames indexed by ``time`` (s), one column per muscle (or coordinate),
named as the attributes of :class:`muscle_redundancy.solving.solution.Solution`:
``excitations``, ``activations``, ``tendon_forces_normalized``, ``tendon_forces_N``,
``fiber_lengths_normalized``, ``fiber_velocities_normalized``, ``reserve_torques_Nm``,
``moments_id_Nm`` and ``muscle_moments_Nm``. A table a source does not have is absent.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .solution_files import MOCO_SOLUTION, SUMMARY, TABLES
from .storage import StorageError, read_storage

__all__ = [
    "TABLE_NAMES",
    "LoadedResults",
    "ResultsError",
    "load_reference",
    "load_results",
    "load_any",
]

MOMENTS_FILE = "moments_Nm.sto"

#: every table name a LoadedResults may hold, in a fixed order
TABLE_NAMES = tuple(attribute for attribute, _ in TABLES.values()) + (
    "moments_id_Nm",
    "muscle_moments_Nm",
)

#: plain-label actuators of a Static Optimization file that are not muscles: residuals,
#: reserves and the usual torque actuators of OpenSim gait models (trunk and arms)
_NOT_MUSCLE = re.compile(
    r"^(residual_|reserve_|lumbar_|shoulder_|elbow_|pro_sup|wrist_|arm_|neck_|"
    r"pelvis_|FX$|FY$|FZ$|MX$|MY$|MZ$)"
)


class ResultsError(ValueError):
    """A folder or file that cannot be read as results."""


@dataclass
class LoadedResults:
    """Tables, summary and a label for one set of results.

    Attributes
    ----------
    label: the name shown in legends.
    tables: table name -> DataFrame (index ``time`` in s); only the tables the source has.
    summary: the solver's summary (``summary.json`` of a results folder; for a reference, what
        its file says: status, iterations, objective ...). Always has ``kind``.
    source: the folder or file it was read from.
    kind: ``"results"`` (this package), ``"moco"`` (MocoInverse) or ``"static_optimization"``.
    notes: remarks made while reading (e.g. columns that were not taken as muscles).
    """

    label: str
    tables: dict[str, pd.DataFrame]
    summary: dict
    source: Path | None = None
    kind: str = "results"
    notes: list[str] = field(default_factory=list)

    def __contains__(self, name: str) -> bool:
        return name in self.tables

    def table(self, name: str) -> pd.DataFrame | None:
        """The table ``name`` or None if this source does not have it."""
        if name not in TABLE_NAMES:
            raise KeyError(f"unknown table {name!r}; tables are named {', '.join(TABLE_NAMES)}")
        return self.tables.get(name)

    @property
    def muscles(self) -> list[str]:
        """Muscle names, in the order of the activations table."""
        table = self.tables.get("activations")
        return [] if table is None else list(table.columns)

    @property
    def coordinates(self) -> list[str]:
        """Coordinate names (of the reserve or moment tables; empty if there are none)."""
        for name in ("reserve_torques_Nm", "moments_id_Nm"):
            if name in self.tables:
                return list(self.tables[name].columns)
        return []

    @property
    def converged(self) -> bool | None:
        """Whether the solver converged (None if the source does not say)."""
        value = self.summary.get("converged")
        if value is None:
            return None
        if isinstance(value, str):
            return value.strip().lower() in ("true", "yes", "1")
        return bool(value)

    @property
    def time_range_s(self) -> tuple[float, float]:
        index = self.tables["activations"].index
        return float(index[0]), float(index[-1])


def _frame(table, columns=None) -> pd.DataFrame:
    frame = table.to_dataframe(short=False)
    if columns is not None:
        frame = frame[list(columns)]
    return frame


def load_results(folder: str | os.PathLike, label: str | None = None) -> LoadedResults:
    """Read a results folder written by ``Solution.write`` / ``write_solution``.

    ``label`` defaults to ``"<folder name> (<formulation>)"``. Raises ``FileNotFoundError`` if
    the folder does not exist and :class:`ResultsError` (naming the folder and what is missing)
    if it is not a results folder.
    """
    folder = Path(folder)
    if not folder.exists():
        raise FileNotFoundError(f"results folder {str(folder)!r} does not exist; check the path")
    if not folder.is_dir():
        hint = (
            " It is a .sto file: read a MocoInverse solution or a Static Optimization "
            "activation file with load_reference()."
            if folder.suffix.lower() in (".sto", ".mot")
            else ""
        )
        raise ResultsError(
            f"{str(folder)!r} is a file, not a results folder (a folder holding "
            f"activations.sto, {SUMMARY}, ... as written by 'mrs solve').{hint}"
        )
    required = ["activations.sto", SUMMARY]
    missing = [name for name in required if not (folder / name).is_file()]
    if missing:
        present = sorted(p.name for p in folder.iterdir())
        if len(present) > 12:
            present = present[:12] + [f"... ({len(present) - 12} more)"]
        raise ResultsError(
            f"{str(folder)!r} is not a muscle_redundancy results folder: it has no "
            f"{' and no '.join(missing)}. A results folder is written by 'mrs solve' or "
            f"Solution.write(folder) and holds {', '.join(TABLES)}, {MOMENTS_FILE}, "
            f"{MOCO_SOLUTION}, {SUMMARY}. The folder holds: {', '.join(present) or 'nothing'}."
        )
    try:
        summary = json.loads((folder / SUMMARY).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ResultsError(
            f"{str(folder / SUMMARY)!r} is not valid JSON ({error}); the results folder is "
            "damaged: write it again"
        ) from None
    if not isinstance(summary, dict):
        raise ResultsError(f"{str(folder / SUMMARY)!r} does not hold a JSON object")
    tables: dict[str, pd.DataFrame] = {}
    notes: list[str] = []
    for file_name, (attribute, _) in TABLES.items():
        path = folder / file_name
        if path.is_file():
            tables[attribute] = _frame(read_storage(path))
        else:
            notes.append(f"{file_name} is missing")
    moments_path = folder / MOMENTS_FILE
    if moments_path.is_file():
        frame = _frame(read_storage(moments_path))
        parts = (("_moment_id", "moments_id_Nm"), ("_moment_muscles", "muscle_moments_Nm"))
        for suffix, name in parts:
            columns = [c for c in frame.columns if c.endswith(suffix)]
            if columns:
                part = frame[columns].copy()
                part.columns = [c[: -len(suffix)] for c in columns]
                tables[name] = part
    else:  # the report's joint-moments page needs it
        notes.append(f"{MOMENTS_FILE} is missing")
    summary = dict(summary)
    summary.setdefault("kind", "results")
    if label is None:
        formulation = summary.get("formulation")
        label = f"{folder.name} ({formulation})" if formulation else folder.name
    return LoadedResults(
        label=label, tables=tables, summary=summary, source=folder, kind="results", notes=notes
    )


def _moco_summary(table, path: Path) -> dict:
    header = table.header
    summary: dict = {"kind": "moco", "trial": path.stem.removesuffix("_solution")}
    if "status" in header:
        summary["status"] = header["status"]
    if "success" in header:
        summary["converged"] = header["success"].strip().lower() in ("true", "yes", "1")
    for key, target, kind in (
        ("num_iterations", "iterations", int),
        ("objective", "objective", float),
        ("solver_duration", "wall_time_s", float),
    ):
        if key in header:
            try:
                summary[target] = kind(float(header[key]))
            except ValueError:
                pass
    summary["formulation"] = "MocoInverse"
    summary["transcription"] = "Moco"
    return summary


def _reference_sidecar(path: Path) -> dict:
    """A JSON summary next to a reference file (``<stem>_summary.json``), if there is one."""
    stem = path.stem
    for suffix in ("_solution", "_StaticOptimization_activation"):
        stem = stem.removesuffix(suffix)
    sidecar = path.with_name(f"{stem}_summary.json")
    if not sidecar.is_file():
        return {}
    try:
        data = json.loads(sidecar.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def load_reference(
    path: str | os.PathLike,
    label: str | None = None,
    muscles: list[str] | None = None,
) -> LoadedResults:
    """Read a MocoInverse solution or an OpenSim Static Optimization activation file.

    The kind is recognized from the labels: ``/forceset/<m>/activation`` columns make a Moco
    solution; plain labels a Static Optimization file, whose muscle columns are all but the
    residual, reserve and trunk/arm torque actuators (and any column outside [0, 1]); pass
    ``muscles`` to choose them yourself. ``label`` defaults to the file stem.
    """
    path = Path(path)
    if path.is_dir():
        raise ResultsError(
            f"{str(path)!r} is a folder; load_reference reads one .sto file (a MocoInverse "
            "solution or a Static Optimization activation file). Read a results folder with "
            "load_results()."
        )
    try:
        table = read_storage(path)
    except StorageError as error:
        raise ResultsError(f"cannot read the reference {str(path)!r}: {error}") from None
    label = label or path.stem.removesuffix("_solution")
    shorts = table.short_labels
    activation_columns = [
        (full, short[: -len("/activation")])
        for full, short in zip(table.labels, shorts, strict=True)
        if full.startswith("/forceset/") and short.endswith("/activation")
    ]
    tables: dict[str, pd.DataFrame] = {}
    notes: list[str] = []
    index = pd.Index(table.time_s, name="time")
    if activation_columns:
        names = [name for _, name in activation_columns]
        if muscles is not None:
            unknown = sorted(set(muscles) - set(names))
            if unknown:
                raise ResultsError(f"{str(path)!r} has no activation for the muscles {unknown}")
            names = list(muscles)
        by_short = dict(zip(shorts, range(len(shorts)), strict=True))

        def gather(suffix: str) -> pd.DataFrame | None:
            keys = [f"{name}{suffix}" for name in names]
            if not all(key in by_short for key in keys):
                return None
            data = np.column_stack([table.values[:, by_short[key]] for key in keys])
            return pd.DataFrame(data, index=index, columns=names)

        tables["activations"] = gather("/activation")
        excitations = gather("")
        if excitations is not None:
            tables["excitations"] = excitations
        tendon = gather("/normalized_tendon_force")
        if tendon is not None:
            tables["tendon_forces_normalized"] = tendon
        summary = _moco_summary(table, path)
        kind = "moco"
    elif not any(label_.startswith("/") for label_ in table.labels):
        frame = _frame(table)
        if muscles is not None:
            unknown = sorted(set(muscles) - set(frame.columns))
            if unknown:
                raise ResultsError(f"{str(path)!r} has no column for the muscles {unknown}")
            names = list(muscles)
        else:
            names = []
            for column in frame.columns:
                values = frame[column].to_numpy()
                if _NOT_MUSCLE.match(column):
                    continue
                if values.min() < -1e-6 or values.max() > 1 + 1e-6:
                    notes.append(f"column {column!r} is outside [0, 1]: not taken as a muscle")
                    continue
                names.append(column)
            skipped = [c for c in frame.columns if c not in names]
            if skipped:
                notes.append(f"not muscles: {', '.join(skipped)}")
        if not names:
            inside = (
                f" It lies in a results folder: read that with load_results({str(path.parent)!r})."
                if (path.parent / SUMMARY).is_file()
                else ""
            )
            raise ResultsError(
                f"{str(path)!r} has no muscle activation columns: each of "
                f"{list(frame.columns)[:10]} is a residual, reserve or torque actuator or has "
                f"values outside [0, 1]. Compare with a results folder, a MocoInverse solution or "
                "a Static Optimization activation file (from Python, muscles=[...] chooses "
                f"columns).{inside}"
            )
        tables["activations"] = frame[names]
        trial = path.stem.removesuffix("_activation").removesuffix("_StaticOptimization")
        summary = {
            "kind": "static_optimization",
            "trial": trial,
            "formulation": "static optimization",
            "transcription": "per frame",
        }
        kind = "static_optimization"
    else:
        raise ResultsError(
            f"{str(path)!r} is neither a MocoInverse solution (no /forceset/<muscle>/activation "
            "columns) nor an OpenSim Static Optimization activation file (plain muscle "
            f"labels); its first labels are {list(table.labels[:5])}"
        )
    sidecar = _reference_sidecar(path)
    if sidecar:
        summary["reference_summary"] = sidecar.get("name", "")
        for key, target in (
            ("status", "status"),
            ("iterations", "iterations"),
            ("objective", "objective"),
            ("solve_wall_s", "wall_time_s"),
            ("wall_s", "wall_time_s"),
            ("success", "converged"),
            ("ok", "converged"),
        ):
            if key in sidecar and target not in summary:
                summary[target] = sidecar[key]
    summary["muscles"] = list(tables["activations"].columns)
    return LoadedResults(
        label=label, tables=tables, summary=summary, source=path, kind=kind, notes=notes
    )


def load_any(source, label: str | None = None) -> LoadedResults:
    """A results folder (``load_results``) or a reference file (``load_reference``).

    ``source`` may be a LoadedResults (returned as it is, relabelled if ``label`` is given), a
    path, or a string ``"label=path"``.
    """
    if isinstance(source, LoadedResults):
        if label is not None:
            source.label = label
        return source
    text = os.fspath(source)
    if label is None and "=" in text and not Path(text).exists():
        label, _, text = text.partition("=")
        label = label.strip() or None
    path = Path(text)
    if path.is_dir():
        return load_results(path, label=label)
    if path.is_file():
        return load_reference(path, label=label)
    raise FileNotFoundError(
        f"{text!r} does not exist: give a results folder or a MocoInverse / Static "
        "Optimization .sto file"
    )
