"""OpenSim ``.mot`` / ``.sto`` tables, read and written without OpenSim.

An OpenSim storage file is a header of free text lines and ``key=value`` lines ended by a line
``endheader``, then one line of column labels (the first is ``time``), then one row per time
sample, separated by tabs or spaces. Version 1 files (OpenSim 3, most tools) start with a name
line; version 3 files (OpenSim 4 ``TimeSeriesTable``, Moco solutions) may start directly with
``key=value`` lines and often use full-path labels such as ``/jointset/hip_r/hip_flexion_r/value``.

Short labels
------------
Every column also has a *short label*, so that code can ask for ``hip_flexion_r`` whatever the
file's labelling style. The rule (see :func:`short_label`):

* ``/jointset/<joint>/<coordinate>/value``  -> ``<coordinate>``
* ``/jointset/<joint>/<coordinate>/speed``  -> ``<coordinate>_speed``
* ``/forceset/<force>``                     -> ``<force>`` (a Moco control, i.e. the excitation)
* ``/forceset/<force>/<output>``            -> ``<force>/<output>`` (e.g. ``soleus_r/activation``)
* anything else is kept as it is.

So in a Moco solution ``soleus_r`` is the muscle's excitation (control) and ``soleus_r/activation``
its activation state; plain-label files (Static Optimization, EMG) keep their plain labels.
"""

from __future__ import annotations

import difflib
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from muscle_redundancy.io.opensim_worker import split_label_line
from muscle_redundancy.io.temporary_files import create_temporary_file

__all__ = [
    "ColumnFormatter",
    "ColumnNotFoundError",
    "DuplicateColumnError",
    "StorageError",
    "StorageTable",
    "leftover_temporary_files",
    "read_storage",
    "short_label",
    "write_storage",
]


class StorageError(ValueError):
    """A storage (.mot/.sto) file that cannot be read, or data that cannot be written."""


class RepeatedTimeStampsError(StorageError):
    """Rows whose time stamp repeats the previous row's, refused (``drop_duplicate_times``)."""


class DuplicateColumnError(StorageError):
    """A column label asked for that a storage table has more than once."""


class ColumnNotFoundError(KeyError):
    """A column label that is not in a storage table."""

    def __str__(self) -> str:  # KeyError would show the message with quotes around it
        return str(self.args[0]) if self.args else ""


def short_label(label: str) -> str:
    """The short name of a column label (see the module docstring for the rule).

    >>> short_label("/jointset/hip_r/hip_flexion_r/value")
    'hip_flexion_r'
    >>> short_label("/jointset/hip_r/hip_flexion_r/speed")
    'hip_flexion_r_speed'
    >>> short_label("/forceset/soleus_r/activation")
    'soleus_r/activation'
    """
    parts = label.split("/")
    if label.startswith("/jointset/") and len(parts) == 5 and parts[3]:
        coordinate, output = parts[3], parts[4]
        if output == "value":
            return coordinate
        if output == "speed":
            return f"{coordinate}_speed"
        return label
    if label.startswith("/forceset/") and len(parts) >= 3 and parts[2]:
        return "/".join(parts[2:])
    return label


@dataclass
class StorageTable:
    """A table read from (or to be written to) an OpenSim storage file.

    Attributes
    ----------
    path: the file it was read from (None if built in memory).
    name: the first header line (OpenSim's table name); the file stem if the file has no
        name line (version 3 files may start directly with ``key=value`` lines).
    labels: the column labels as in the file, without ``time``.
    time_s: (n_times,) strictly increasing time stamps.
    values: (n_times, n_columns) the data, in the order of ``labels``.
    in_degrees: ``inDegrees=yes`` in the header, key in any case (angles in degrees); False if
        absent.
    header: the ``key=value`` header lines, as strings.
    notes: the free text header lines (other than the name line).
    """

    path: Path | None
    name: str
    labels: tuple[str, ...]
    time_s: np.ndarray
    values: np.ndarray
    in_degrees: bool = False
    header: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.labels = tuple(self.labels)
        self.time_s = np.asarray(self.time_s, dtype=float)
        self.values = np.asarray(self.values, dtype=float)
        if self.values.shape != (len(self.time_s), len(self.labels)):
            raise StorageError(
                f"{self._where()}: values have shape {self.values.shape}, expected "
                f"{(len(self.time_s), len(self.labels))} (n_times x n_labels)"
            )

    def _where(self) -> str:
        return f"storage file {str(self.path)!r}" if self.path is not None else "storage table"

    @property
    def in_degrees_declared(self) -> bool:
        """Whether the header says ``inDegrees`` at all, in any case, as OpenSim's worker reads
        it (if not, ``in_degrees`` is a default)."""
        return _in_degrees_key(self.header) is not None

    @property
    def short_labels(self) -> tuple[str, ...]:
        """The short label of each column (see :func:`short_label`)."""
        return tuple(short_label(label) for label in self.labels)

    def has_column(self, label: str) -> bool:
        """Whether :meth:`column` would find ``label``."""
        try:
            self._index(label)
        except ColumnNotFoundError:
            return False
        return True

    def _index(self, label: str) -> int:
        if label in self.labels:
            where = [i for i, name in enumerate(self.labels) if name == label]
            if len(where) > 1:
                raise DuplicateColumnError(
                    f"{self._where()}: the column {label!r} appears {len(where)} times (columns "
                    f"{', '.join(str(i + 1) for i in where)}), so which one holds the data is "
                    "unclear; remove the extra copies from the file"
                )
            return where[0]
        shorts = self.short_labels
        wanted = short_label(label)
        hits = [i for i, s in enumerate(shorts) if s == wanted]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise ColumnNotFoundError(
                f"{self._where()}: the label {label!r} is ambiguous; it matches the columns "
                f"{[self.labels[i] for i in hits]}. Ask for one of these full labels."
            )
        candidates = list(dict.fromkeys(list(self.labels) + list(shorts)))
        close = difflib.get_close_matches(wanted, candidates, n=5, cutoff=0.6)
        close_text = f" Close matches: {close}." if close else " No close matches."
        raise ColumnNotFoundError(
            f"{self._where()} has no column {label!r}.{close_text} "
            f"Available labels: {', '.join(self.labels)}. "
            "Check the name against the model and the file (spelling, side suffix _r/_l), "
            "or use one of the available labels."
        )

    def column(self, label: str) -> np.ndarray:
        """The 1-D data of one column, by its label in the file or its short label.

        Raises :class:`ColumnNotFoundError` (a KeyError) naming the file, the label, close
        matches and the available labels.
        """
        return self.values[:, self._index(label)]

    def to_dataframe(self, short: bool = False):
        """The table as a pandas DataFrame with index ``time``; ``short=True`` uses short labels."""
        import pandas as pd

        columns = self.short_labels if short else self.labels
        index = pd.Index(self.time_s, name="time")
        return pd.DataFrame(self.values, index=index, columns=list(columns))


_NAN_TOKENS = ("nan", "-nan", "+nan", "-nan(ind)", "nan(ind)", "1.#qnan", "-1.#ind", "1.#ind")


def _in_degrees_key(header: dict[str, str]) -> str | None:
    """The header's ``inDegrees`` key as the file spells it (any case), or None."""
    return next((key for key in header if key.lower() == "indegrees"), None)


def _parse_float(token: str) -> float:
    try:
        return float(token)
    except ValueError:
        if token.lower() in _NAN_TOKENS:
            return math.nan
        raise


_BYTE_ORDER_MARKS = (  # UTF-32 first: its little-endian mark begins with UTF-16's
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe", "UTF-16"),
    (b"\xfe\xff", "UTF-16"),
)


def _not_utf8_text(raw: bytes) -> str | None:
    """What makes a file's bytes other than UTF-8 text (a UTF-16 or UTF-32 byte-order mark,
    NUL bytes), said for an error message; None for text this reader reads."""
    for mark, encoding in _BYTE_ORDER_MARKS:
        if raw.startswith(mark):
            return f"is {encoding} text (it starts with a {encoding} byte-order mark)"
    nul = raw.find(b"\x00")
    if nul >= 0:
        return (
            f"has NUL bytes (the first at byte {nul}), so it is not UTF-8 text: UTF-16 text "
            "without a byte-order mark, or a binary file"
        )
    return None


def _is_key_value(line: str) -> bool:
    key, sep, _ = line.partition("=")
    return bool(sep) and bool(key.strip()) and " " not in key.strip()


def _blank_cells(line: str, labels: list[str]) -> str:
    """', blank in column(s) 'a', 'b'' where a tab-separated row with one field per label has
    empty fields (a spreadsheet's empty cell), else ''."""
    fields = line.rstrip("\r\n").split("\t")
    while len(fields) > len(labels) and not fields[-1].strip():
        fields.pop()  # trailing tabs
    if len(fields) != len(labels):
        return ""
    blank = [repr(labels[j]) for j, field in enumerate(fields) if not field.strip()]
    return f", blank in column(s) {', '.join(blank)}" if blank else ""


def read_storage(
    path: str | os.PathLike,
    *,
    drop_duplicate_times: bool = False,
    nan_checked_columns=None,
) -> StorageTable:
    """Read an OpenSim ``.mot``/``.sto`` file (version 1 or 3 header) into a :class:`StorageTable`.

    Parameters
    ----------
    path: the file.
    drop_duplicate_times: if True, a row whose time stamp equals the previous row's is dropped
        (the later duplicate is dropped; the warning says whether its values differed) with a
        ``warnings.warn`` naming the file. If False (default), repeated time stamps are an error.
    nan_checked_columns: labels (full or short) of the columns that must not hold NaN or inf; None
        (default): every column. The others may (a column nobody uses).

    Raises
    ------
    StorageError, naming the file and saying what to do, for: a missing or empty file, no
    ``endheader`` line, no ``time`` column, a row with fewer (or more) values than labels, a
    non-numeric value, NaN or infinite values, repeated or decreasing time stamps.
    A header ``nRows``/``nColumns`` that disagrees with the data only gives a warning.
    """
    path = Path(path)
    where = f"storage file {str(path)!r}"
    if not path.is_file():
        raise StorageError(f"{where} does not exist (or is not a file); check the path.")
    raw = path.read_bytes()
    not_text = _not_utf8_text(raw)
    if not_text:
        raise StorageError(
            f"{where} {not_text}; this reader takes UTF-8 (or ASCII) text: save the file as "
            "UTF-8 (in Excel: 'Text (Tab delimited)' rather than 'Unicode Text'), or re-export "
            "it from OpenSim."
        )
    lines = raw.decode("utf-8", errors="replace").splitlines()
    if not any(line.strip() for line in lines):
        raise StorageError(
            f"{where} is empty; re-export it from OpenSim (it needs a header, 'endheader', "
            "a label line starting with 'time' and data rows)."
        )

    end = next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)
    if end is None:
        raise StorageError(
            f"{where} has no 'endheader' line, so it is not an OpenSim storage file (or it was "
            "cut short); add the header (name, version, nRows, nColumns, inDegrees, endheader) "
            "or re-export the file from OpenSim."
        )

    header: dict[str, str] = {}
    notes: list[str] = []
    name: str | None = None
    for i, raw in enumerate(lines[:end]):
        line = raw.strip()
        if not line:
            continue
        if _is_key_value(line):
            key, _, value = line.partition("=")
            header[key.strip()] = value.strip()
        elif i == 0 or (name is None and not header and not notes):
            name = line
        else:
            notes.append(line)
    if name is None:
        name = path.stem
    declared = _in_degrees_key(header)
    in_degrees = declared is not None and header[declared].lower() in ("yes", "true", "1")

    # Label line: first non-blank line after endheader.
    label_i = next((i for i in range(end + 1, len(lines)) if lines[i].strip()), None)
    if label_i is None:
        raise StorageError(
            f"{where} has nothing after 'endheader' (no label line, no data); re-export it."
        )
    label_line = lines[label_i].strip()
    labels_all = split_label_line(label_line)  # the OpenSim worker's rule too
    if not labels_all or labels_all[0].lower() != "time":
        elsewhere = [s for s in labels_all if s.lower() == "time"]
        hint = " ('time' is there, but not as the first column; move it first)" if elsewhere else ""
        if "," in label_line and label_line.split(",")[0].strip().lower() == "time":
            hint = (
                " (the line is separated by commas: .sto and .mot files separate their columns "
                "by tabs; export the file from OpenSim or replace the commas by tabs)"
            )
        raise StorageError(
            f"{where}: the first column of the label line (line {label_i + 1}) must be 'time', "
            f"got {labels_all[:3]}...{hint}. The file needs a time column first."
        )
    labels = tuple(labels_all[1:])
    n_cols = len(labels_all)

    rows: list[list[float]] = []
    row_lines: list[int] = []
    for i in range(label_i + 1, len(lines)):
        tokens = lines[i].split()
        if not tokens:
            continue
        if len(tokens) != n_cols:
            few = len(tokens) < n_cols
            raise StorageError(
                f"{where}, line {i + 1}: {len(tokens)} values but {n_cols} labels (with time); "
                f"the row has {'too few' if few else 'too many'} values"
                f"{_blank_cells(lines[i], labels_all) if few else ''}"
                f"{' (the file may be truncated)' if few else ''}. Fix or remove that row, or "
                "re-export the file."
            )
        row = []
        for j, token in enumerate(tokens):
            try:
                row.append(_parse_float(token))
            except ValueError:
                raise StorageError(
                    f"{where}, line {i + 1}: the value {token!r} in column "
                    f"{labels_all[j]!r} is not a number; fix that value or re-export the file."
                ) from None
        rows.append(row)
        row_lines.append(i + 1)

    if not rows:
        raise StorageError(f"{where} has labels but no data rows; re-export it.")
    data = np.array(rows, dtype=float)
    time_s = data[:, 0]
    values = data[:, 1:]

    # Header counts: warnings only.
    n_rows_h = header.get("nRows") or header.get("datarows")
    n_cols_h = header.get("nColumns") or header.get("datacolumns")
    if n_rows_h is not None and n_rows_h.strip().lstrip("-").isdigit():
        if int(n_rows_h) != len(rows):
            warnings.warn(
                f"{where}: header says nRows={n_rows_h} but the file has {len(rows)} data rows; "
                "using the data rows.",
                stacklevel=2,
            )
    if n_cols_h is not None and n_cols_h.strip().lstrip("-").isdigit():
        if int(n_cols_h) != n_cols:
            warnings.warn(
                f"{where}: header says nColumns={n_cols_h} but the label line has {n_cols} "
                "columns (with time); using the label line.",
                stacklevel=2,
            )

    if not np.isfinite(time_s).all():
        k = int(np.flatnonzero(~np.isfinite(time_s))[0])
        raise StorageError(
            f"{where}, line {row_lines[k]}: the time stamp is {time_s[k]}; fix or remove that "
            "row."
        )
    # NaN and infinite values alike (an inf once reached the splines as a traceback)
    nan_cols = np.flatnonzero((~np.isfinite(values)).any(axis=0))
    if nan_checked_columns is not None:
        checked = {short_label(str(label)) for label in nan_checked_columns}
        nan_cols = np.array(
            [c for c in nan_cols if labels[c] in checked or short_label(labels[c]) in checked],
            dtype=int,
        )
    if nan_cols.size:
        details = []
        for c in nan_cols[:10]:
            k = int(np.flatnonzero(~np.isfinite(values[:, c]))[0])
            details.append(f"{labels[c]!r} ({values[k, c]} first at time {time_s[k]:g} s, "
                           f"line {row_lines[k]})")
        more = f" and {nan_cols.size - 10} more" if nan_cols.size > 10 else ""
        raise StorageError(
            f"{where} has NaN or infinite values in column(s) {', '.join(details)}{more}. Fill "
            "the gaps (e.g. interpolate) or cut the time range before using the file."
        )

    dt = np.diff(time_s)
    back = np.flatnonzero(dt < 0)
    if back.size:
        k = int(back[0]) + 1
        raise StorageError(
            f"{where}, line {row_lines[k]}: time {time_s[k]:.10g} s comes after "
            f"{time_s[k - 1]:.10g} s; time stamps must increase. Sort the rows or fix the file."
        )
    dup = np.flatnonzero(dt == 0)
    if dup.size:
        k = int(dup[0]) + 1
        if not drop_duplicate_times:
            raise RepeatedTimeStampsError(
                f"{where}, line {row_lines[k]} (row {k + 1}): time stamp {time_s[k]:.10g} s "
                f"repeats the previous row's ({dup.size} repeated time stamp(s) in all). Remove "
                "the repeated rows from (a copy of) the file, keeping the right one of each; "
                "`mrs inspect` shows the first and their number; from Python, read_storage(path, "
                "drop_duplicate_times=True) drops the later duplicates."
            )
        differ = [int(d) + 1 for d in dup if not np.array_equal(values[d], values[d + 1])]
        keep = np.ones(len(time_s), dtype=bool)
        keep[dup + 1] = False
        detail = (
            f"; {len(differ)} of them had values different from the kept row "
            f"(first at time {time_s[differ[0]]:.10g} s)"
            if differ
            else " (they were identical to the kept rows)"
        )
        warnings.warn(
            f"{where}: dropped {dup.size} row(s) repeating the previous time stamp "
            f"(first at time {time_s[k]:.10g} s, line {row_lines[k]}){detail}.",
            stacklevel=2,
        )
        time_s = time_s[keep]
        values = values[keep]

    return StorageTable(
        path=path,
        name=name,
        labels=labels,
        time_s=time_s,
        values=values,
        in_degrees=in_degrees,
        header=header,
        notes=tuple(notes),
    )


_RESERVED_KEYS = {"version", "nRows", "nColumns", "inDegrees"}


class ColumnFormatter:
    """The text of table columns (shortest round-trip floats, Python's ``repr``), each
    distinct column formatted once.

    Formatting is most of the cost of writing a table (about 1 us a value). The tables of one
    solution share many columns: the time stamps of every file, a static optimization's
    excitations (equal to its activations), the Moco-style file's copies of the other tables.
    A writer of several tables passes one formatter to every :func:`write_storage` call; a
    column whose values (bit for bit) were formatted before is then not formatted again.
    The texts are kept until the formatter is dropped.
    """

    def __init__(self) -> None:
        self._texts: dict[bytes, list[str]] = {}

    def column(self, values: np.ndarray) -> list[str]:
        """The texts of a (n_times,) column, one per value."""
        values = np.ascontiguousarray(values, dtype=float)
        if values.ndim != 1:
            raise ValueError(f"a column has one dimension, got shape {values.shape}")
        key = values.tobytes()
        texts = self._texts.get(key)
        if texts is None:
            texts = self._texts[key] = list(map(repr, values.tolist()))
        return texts

    def rows(self, time_s: np.ndarray, values: np.ndarray) -> list[str]:
        """The data lines of a table: time stamps then the (n_times, n_labels) values, tab
        separated."""
        columns = [self.column(time_s), *(self.column(column) for column in values.T)]
        return list(map("\t".join, zip(*columns, strict=True)))


def _temporary_prefix(path: Path) -> str:
    return f".{path.name}."


_TEMPORARY_SUFFIX = ".tmp"


def leftover_temporary_files(path: str | os.PathLike) -> list[Path]:
    """The temporary files of :func:`write_storage` for ``path`` that a killed writer left
    behind (a writer that raises removes its own)."""
    path = Path(path)
    return sorted(path.parent.glob(f"{_temporary_prefix(path)}*{_TEMPORARY_SUFFIX}"))


def write_storage(
    path: str | os.PathLike,
    time_s: Sequence[float] | np.ndarray,
    columns: Mapping[str, Sequence[float] | np.ndarray]
    | tuple[Sequence[str], Sequence[Sequence[float]] | np.ndarray],
    *,
    name: str = "muscle_redundancy",
    in_degrees: bool = False,
    extra_header: Mapping[str, object] | None = None,
    overwrite: bool = False,
    formatter: ColumnFormatter | None = None,
) -> Path:
    """Write an OpenSim version 1 storage file (tab separated, shortest round-trip floats).

    Parameters
    ----------
    path: the file to write. Its folder must exist.
    time_s: (n_times,) strictly increasing time stamps.
    columns: either a dict ``label -> (n_times,) values`` or a pair ``(labels, values)`` with
        ``values`` of shape (n_times, n_labels).
    name: the table name (first header line).
    in_degrees: written as ``inDegrees=yes/no``.
    extra_header: more ``key=value`` header lines (not version, nRows, nColumns, inDegrees).
    overwrite: replace an existing file; otherwise an existing file raises FileExistsError.
    formatter: a :class:`ColumnFormatter` shared by the files of one writer, so that columns
        they have in common are formatted once (default: a new one).

    The file is written to a temporary file in the same folder, then moved into place with
    ``os.replace``, so a reader never sees half a file. Returns the path written.
    """
    path = Path(path)
    where = f"storage file {str(path)!r}"
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"{where} already exists; pass overwrite=True to replace it, or choose another name."
        )
    if not path.parent.is_dir():
        raise FileNotFoundError(
            f"cannot write {where}: the folder {str(path.parent)!r} does not exist; "
            "create it first."
        )

    time = np.asarray(time_s, dtype=float).reshape(-1)
    if isinstance(columns, Mapping):
        labels = [str(k) for k in columns]
        arrays = [np.asarray(v, dtype=float).reshape(-1) for v in columns.values()]
        for label, v in zip(labels, arrays, strict=True):
            if v.shape != time.shape:
                raise StorageError(
                    f"cannot write {where}: column {label!r} has {v.size} values "
                    f"but there are {time.size} time stamps."
                )
        values = np.column_stack(arrays) if arrays else np.empty((time.size, 0))
    else:
        labels = [str(s) for s in columns[0]]
        values = np.asarray(columns[1], dtype=float)
        if values.ndim == 1 and len(labels) == 1:
            values = values.reshape(-1, 1)
        if values.shape != (time.size, len(labels)):
            raise StorageError(
                f"cannot write {where}: values have shape {values.shape}, expected "
                f"{(time.size, len(labels))} (n_times x n_labels)."
            )

    problems = []
    for label in labels:
        if (
            not label
            or label != label.strip()
            or any(c in label for c in "\t\n\r ")
            or (label.lower() == "time")
        ):
            problems.append(f"bad label {label!r} (empty, whitespace, or 'time')")
    dups = sorted({s for s in labels if labels.count(s) > 1})
    if dups:
        problems.append(f"repeated labels {dups}")
    if time.size == 0:
        problems.append("no time stamps")
    if not np.isfinite(time).all():
        problems.append("non-finite time stamps")
    elif time.size > 1 and not (np.diff(time) > 0).all():
        k = int(np.flatnonzero(np.diff(time) <= 0)[0]) + 1
        problems.append(f"time stamps not strictly increasing at row {k + 1} (t={time[k]:.10g})")
    if values.size and not np.isfinite(values).all():
        bad = [labels[c] for c in np.flatnonzero(~np.isfinite(values).all(axis=0))]
        problems.append(f"non-finite values in column(s) {bad}")
    if any(c in name for c in "\n\r") or "=" in name or name.strip().lower() == "endheader":
        problems.append(f"bad table name {name!r}")
    extra = {}
    for key, value in (extra_header or {}).items():
        key, text = str(key), str(value)
        if (
            key in _RESERVED_KEYS
            or not key
            or any(c in key for c in "=\n\r \t")
            or any(c in text for c in "\n\r")
        ):
            problems.append(f"bad extra header entry {key!r}={text!r}")
        extra[key] = text
    if problems:
        raise StorageError(f"cannot write {where}: " + "; ".join(problems) + ".")

    out = [
        name,
        "version=1",
        f"nRows={time.size}",
        f"nColumns={len(labels) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
    ]
    out += [f"{k}={v}" for k, v in extra.items()]
    out += ["endheader", "\t".join(["time", *labels])]
    out += (formatter or ColumnFormatter()).rows(time, values.reshape(time.size, -1))
    payload = "\n".join(out) + "\n"

    fd, tmp_name = create_temporary_file(path.parent, _temporary_prefix(path), _TEMPORARY_SUFFIX)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        if path.exists() and not overwrite:  # appeared while we were writing
            raise FileExistsError(
                f"{where} already exists; pass overwrite=True to replace it, or choose another "
                "name."
            )
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    return path
