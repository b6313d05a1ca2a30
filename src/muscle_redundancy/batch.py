"""Many trials at once: a manifest of trials solved on Dask (one machine or a cluster), resumable.

Manifest
--------
A TOML file, either listing full trial configuration files::

    output_root = "results"                  # optional (relative to the manifest's folder)
    trials = ["stride1.toml", "stride2.toml"]

or giving a shared base configuration (a path, or an inline ``[base]`` table in the
:class:`~muscle_redundancy.io.config.TrialConfig` format) plus per-trial fields::

    base = "base.toml"                       # or a [base] table

    [[trials]]
    name = "stride1"                         # the results folder name; default: motion file stem
    motion = "trial_1_IK.mot"
    moments = "trial_1_ID.mot"
    window_s = [2.99, 3.39]
    settings.mesh_intervals = 50             # any override: a field, or a dotted key

    [[trials]]
    config = "special.toml"                  # a full configuration file, with overrides
    name = "special"

A CSV manifest has one row per trial; its header names the fields: ``name``, ``config`` (a full
configuration file) or ``base`` (a base configuration file), ``motion``, ``moments``,
``window_s`` (``"2.99 3.39"``) or ``window_start_s``/``window_end_s``, ``output``, and any other
configuration field, dotted for nested ones (``settings.mesh_intervals``). Cells are read as TOML
values (``50``, ``true``, ``[1, 2]``) if they parse, else as text; an empty cell is "not given".

Paths in the manifest are relative to the manifest's folder; paths inside a base or full
configuration file are relative to that file's folder. Per-trial fields replace the base's
(nested tables such as ``settings``, ``filter`` and ``overrides`` are merged key by key; a
trial's ``settings.mesh_interval_s`` clears the base's ``settings.mesh_intervals`` and the other
way round).

Results
-------
Each trial's results folder is ``<output_root>/<name>`` unless the manifest entry gives its own
``output`` (an ``output`` inside a base or full configuration file is ignored, so that a batch
keeps its results together). ``output_root`` is the argument, else the manifest's
``output_root``, else ``<manifest folder>/<manifest stem>_results``. ``batch_summary.csv`` and
``batch_summary.json`` are written in ``output_root``.

Resume
------
A trial is skipped when its results folder is complete: it holds ``batch_trial.json`` (written
last, by the batch), a parsable ``summary.json`` saying ``converged``, no ``NOT_CONVERGED.txt``,
a ``config.json`` equal to the trial's configuration (every field but ``output`` and
``cache_dir``, which do not change the results) and ``batch_trial.json``'s SHA-256 digests of the
input files (model, motion, moments, function-based paths, MuscleAnalysis folder) equal to the
files' current contents. Anything else is solved again and replaces the folder; ``force=True``
solves every trial again.

A worker solves into a hidden staging folder ``<output_root>/.<name>.<random>.partial`` (holding
``worker.json``: pid, host, start time) and renames the finished folder into place, so a trial
killed at any moment leaves either its previous folder or none, plus a hidden staging folder
that never looks finished and is removed by the next run. Running two batches on the same
output folder at the same time is not supported.

Crashes
-------
Futures are submitted with ``retries=0`` and collected with ``as_completed``; an exception in a
trial, or the death of the worker process running it (``KilledWorker``), is recorded for that
trial and the others go on. The local cluster is started with ``allowed_failures=0`` and a
worker saturation of 1 (one trial per worker at a time), so a crash is charged to the trial that
was running and is not retried elsewhere. On an existing cluster these are the scheduler's
settings (``distributed.scheduler.allowed-failures``, default 3 retries on other workers, and
``distributed.scheduler.worker-saturation``).

Interrupting
------------
Ctrl-C (SIGINT, which a terminal sends to the batch and its local workers alike) writes the
summary and ends with exit status 130; a rerun resumes. The local workers leave the signal to
the batch (:mod:`.batch_worker`, their Dask preload), which cancels the trials and stops the
workers (a trial running still gets the few seconds a worker is given to close: it may complete
its results folder meanwhile, or is cut short). Then the summary lists each trial whose results
folder was completed during this batch as finished (converged or not, as its ``summary.json``
says), the others ``cancelled``. On an existing cluster the batch cannot stop the trials its
workers are running (Dask does not stop a running task): one that completes its folder after
the summary is not in it, and a rerun finds it complete.
"""

from __future__ import annotations

import csv
import datetime as _dt
import difflib
import hashlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
import tomllib
import traceback
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .io.config import PATH_FIELDS, TrialConfig, TrialInputError, format_validation_error
from .io.solution_files import BATCH_MARKER, CONFIG_FILE, check_creatable
from .io.temporary_files import create_temporary_file
from .merging import merge_layer, nest_dotted_keys
from .parallelism import importing_the_main_module_in_a_spawned_child, in_daemonic_process
from .problem.formulation import Formulation

__all__ = [
    "BATCH_MARKER",
    "BatchSummary",
    "BatchTrial",
    "Manifest",
    "ManifestError",
    "batch_command",
    "check_results",
    "load_manifest",
    "solve_many",
]

#: BATCH_MARKER (from io.solution_files) is written last into a trial's results folder by the
#: batch: it marks the folder complete.
SUMMARY_CSV = "batch_summary.csv"
SUMMARY_JSON = "batch_summary.json"
#: Fields of a configuration that do not change a trial's results (ignored by resume).
_IGNORED_FOR_RESUME = ("output", "cache_dir")
_MANIFEST_KEYS = ("base", "output_root", "trials")
_ENTRY_KEYS = ("config", "base", "window_start_s", "window_end_s")
#: CSV cells of these fields may be plain names separated by spaces, commas or semicolons.
_LIST_FIELDS = ("coordinates", "muscles")
#: Statuses of a trial in the summary; "converged" and "skipped" are successes.
SUCCESS = ("converged", "skipped")
COLUMNS = (
    "trial",
    "status",
    "converged",
    "iterations",
    "objective",
    "max_reserve_Nm",
    "wall_time_s",
    "output",
    "worker",
    "note",
    "error",
)


class ManifestError(TrialInputError):
    """The manifest is invalid; the message names the manifest file and the trial."""


@dataclass
class BatchTrial:
    """One trial of a batch: its name, configuration and results folder."""

    name: str
    config: TrialConfig
    output: Path
    entry: int | None = None  # 1-based position in the manifest

    def payload(self) -> dict:
        """What is shipped to a worker: plain JSON data, no objects."""
        config = self.config.with_changes({"output": str(self.output)})
        return {
            "name": self.name,
            "output": str(self.output),
            "config": config.model_dump(mode="json"),
        }


@dataclass
class Manifest:
    path: Path | None
    trials: list[BatchTrial]
    output_root: Path


# ----------------------------------------------------------------------------- manifests
def _where(path, entry: int | None = None, name: str | None = None) -> str:
    where = f"manifest {str(path)!r}" if path is not None else "batch"
    if entry is not None:
        where += f", trial {entry}" + (f" ({name!r})" if name else "")
    elif name:
        where += f", trial {name!r}"
    return where


def _resolve_paths(data: dict, folder: Path) -> dict:
    data = dict(data)
    for key in PATH_FIELDS:
        value = data.get(key)
        if isinstance(value, str | os.PathLike) and str(value).strip():
            p = Path(value).expanduser()
            data[key] = str(p if p.is_absolute() else Path(os.path.normpath(folder / p)))
    return data


def _read_config_file(path: Path, where: str, what: str) -> dict:
    """A .toml/.json configuration as a dict, its paths made absolute; name defaults to stem."""
    if not path.is_file():
        raise ManifestError(
            f"{where}: {what} file {str(path)!r} does not exist; check the path "
            "(relative paths are relative to the manifest's folder)"
        )
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text(encoding="utf-8"))
        else:
            with open(path, "rb") as handle:
                data = tomllib.load(handle)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ManifestError(f"{where}: {what} file {str(path)!r} cannot be read: {error}") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{where}: {what} file {str(path)!r} does not hold a table")
    data = _resolve_paths(data, Path(os.path.abspath(path)).parent)
    data.setdefault("name", path.stem)
    return data


def _check_keys(keys: Iterable[str], allowed: Iterable[str], where: str, what: str) -> None:
    allowed = list(allowed)
    for key in keys:
        head = str(key).split(".")[0]
        if head not in allowed:
            close = difflib.get_close_matches(head, allowed, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ManifestError(
                f"{where}: unknown {what} {key!r}{hint}. Known: {', '.join(allowed)}."
            )


def _trial_fields() -> list[str]:
    return list(TrialConfig.model_fields)


def _parse_cell(text: str):
    text = text.strip()
    if text == "":
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _window_from(entry: dict, where: str) -> None:
    start, end = entry.pop("window_start_s", None), entry.pop("window_end_s", None)
    if start is not None or end is not None:
        if start is None or end is None:
            raise ManifestError(f"{where}: give both window_start_s and window_end_s")
        if "window_s" in entry:
            raise ManifestError(f"{where}: give window_s or window_start_s/window_end_s, not both")
        entry["window_s"] = [start, end]
    window = entry.get("window_s")
    if isinstance(window, str):
        parts = window.replace(",", " ").replace(";", " ").split()
        try:
            entry["window_s"] = [float(p) for p in parts]
        except ValueError:
            raise ManifestError(
                f"{where}: window_s {window!r}: expected two times in s, e.g. '2.99 3.39'"
            ) from None


def _safe_name(name: str, where: str) -> str:
    name = str(name).strip()
    if not name or name.startswith(".") or any(c in name for c in '/\\:*?"<>|'):
        raise ManifestError(
            f"{where}: trial name {name!r} cannot be a folder name; use letters, "
            "digits, '_', '-' (not starting with '.')"
        )
    return name


def _build_trial(
    entry: dict,
    index: int,
    manifest_path: Path | None,
    base_dir: Path,
    base: dict | None,
    output_root: Path,
) -> BatchTrial:
    name_hint = entry.get("name") if isinstance(entry.get("name"), str) else None
    where = _where(manifest_path, index, name_hint)
    allowed = [*_ENTRY_KEYS, *_trial_fields()]
    _check_keys(entry, allowed, where, "key")
    entry = nest_dotted_keys(entry)
    _window_from(entry, where)
    if "config" in entry and "base" in entry:
        raise ManifestError(f"{where}: give 'config' (a full configuration) or 'base', not both")
    own_output = entry.get("output")
    if "config" in entry:
        start = _read_config_file(
            Path(base_dir / Path(entry.pop("config")).expanduser()), where, "configuration"
        )
    elif "base" in entry:
        start = _read_config_file(
            Path(base_dir / Path(entry.pop("base")).expanduser()), where, "base configuration"
        )
        start.pop("name", None)
    elif base is not None:
        start = base
    else:
        start = {}
    start = {k: v for k, v in start.items() if k != "output"}
    # the trial's fields over its base (or full) configuration, as one layer
    data = merge_layer(start, _resolve_paths(entry, base_dir), settings_at=("settings",))
    if not data.get("name"):
        motion = data.get("motion")
        data["name"] = Path(motion).stem if motion else f"trial_{index}"
    name = _safe_name(data["name"], where)
    where = _where(manifest_path, index, name)
    missing = [k for k in ("model", "motion", "moments", "coordinates") if not data.get(k)]
    if missing:
        raise ManifestError(
            f"{where}: missing {', '.join(repr(m) for m in missing)}. Give a 'base' "
            "configuration for the manifest (a path or a [base] table), a 'config' file for the "
            "trial, or these fields in the trial itself."
        )
    output = Path(own_output).expanduser() if own_output else output_root / name
    if not output.is_absolute():
        output = Path(os.path.normpath(base_dir / output))
    data["output"] = str(output)
    try:
        config = TrialConfig.model_validate(data)
    except Exception as error:  # pydantic ValidationError
        from pydantic import ValidationError

        if isinstance(error, ValidationError):
            raise ManifestError(format_validation_error(error, where)) from None
        raise
    return BatchTrial(name=name, config=config, output=Path(os.path.abspath(output)), entry=index)


def _check_unique(trials: list[BatchTrial], path, output_root: Path) -> None:
    """Each trial its own name and its own results folder, none inside another's (through
    symbolic links too): a trial's folder is replaced when it is solved again. Nor may a
    trial's folder be the batch's summary file or hold the output root."""
    from .io.solution_files import holds

    for t in trials:
        for own in (SUMMARY_CSV, SUMMARY_JSON):
            if holds(output_root / own, t.output):
                raise ManifestError(
                    f"{_where(path, t.entry, t.name)}: its results folder {str(t.output)!r} is "
                    f"(or lies under) the file where the batch writes its summary ({own}); "
                    "rename the trial or give it another 'output' folder"
                )
        if holds(t.output, output_root):
            raise ManifestError(
                f"{_where(path, t.entry, t.name)}: its results folder {str(t.output)!r} holds "
                f"the batch's output root {str(output_root)!r}, where the other trials' results "
                "and the summary go; give the trial an 'output' folder of its own inside or "
                "beside the output root"
            )
    seen: dict = {}
    for t in trials:
        if ("name", t.name) in seen:
            raise ManifestError(
                f"{_where(path, t.entry, t.name)}: the same name {t.name!r} as trial "
                f"{seen[('name', t.name)]}; give each trial its own 'name'"
            )
        seen[("name", t.name)] = t.entry
    for i, t in enumerate(trials):
        for other in trials[:i]:
            if holds(other.output, t.output) or holds(t.output, other.output):
                same = holds(other.output, t.output) and holds(t.output, other.output)
                raise ManifestError(
                    f"{_where(path, t.entry, t.name)}: its results folder {str(t.output)!r} and "
                    f"trial {other.entry}'s {str(other.output)!r} "
                    f"{'are the same folder' if same else 'lie one inside the other'}; give "
                    "each trial its own 'output' folder, apart from the others' (a trial's "
                    "folder is replaced when it is solved again)"
                )


def _load_toml_manifest(path: Path) -> tuple[list[dict], Any, Any]:
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except tomllib.TOMLDecodeError as error:
        raise ManifestError(f"manifest {str(path)!r} is not valid TOML: {error}") from None
    _check_keys(data, _MANIFEST_KEYS, _where(path), "top-level key")
    trials = data.get("trials")
    if not isinstance(trials, list) or not trials:
        raise ManifestError(
            f"manifest {str(path)!r} lists no trials: add [[trials]] tables "
            '(or trials = ["a.toml", ...])'
        )
    entries = []
    for i, item in enumerate(trials, start=1):
        if isinstance(item, str):
            entries.append({"config": item})
        elif isinstance(item, dict):
            entries.append(dict(item))
        else:
            raise ManifestError(
                f"{_where(path, i)}: expected a configuration file path or a table, got {item!r}"
            )
    return entries, data.get("base"), data.get("output_root")


def _load_csv_manifest(path: Path) -> list[dict]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise ManifestError(f"manifest {str(path)!r}: {error}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.reader(lines)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ManifestError(
            f"manifest {str(path)!r} is empty; the first line must name the "
            "columns (name, base or config, motion, moments, ...)"
        ) from None
    allowed = [*_ENTRY_KEYS, *_trial_fields()]
    for column in header:
        head = column.split(".")[0]
        if not column or head not in allowed:
            close = difflib.get_close_matches(head, allowed, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ManifestError(
                f"manifest {str(path)!r}: bad CSV header: unknown column {column!r}{hint}. "
                f"Columns can be: {', '.join(allowed)}, or dotted fields "
                "(settings.mesh_intervals)"
            )
    repeated = sorted({h for h in header if header.count(h) > 1})
    if repeated:
        raise ManifestError(
            f"manifest {str(path)!r}: bad CSV header: repeated column(s) {repeated}"
        )
    entries = []
    for i, row in enumerate(reader, start=1):
        if len(row) != len(header):
            # a short row would leave its last columns to the base (e.g. no window: all data)
            missing = ("; give every column a cell (an empty one, between commas, takes the "
                       f"base's value): missing {', '.join(header[len(row):])}"
                       if len(row) < len(header) else "")
            raise ManifestError(
                f"{_where(path, i)}: {len(row)} cells but the header has {len(header)} "
                f"columns{missing}"
            )
        entry = {}
        for column, cell in zip(header, row, strict=False):
            value = _parse_cell(cell)
            if value is not None:
                if column in PATH_FIELDS or column in ("config", "base", "name"):
                    value = cell.strip()
                elif column in _LIST_FIELDS and isinstance(value, str):
                    value = value.replace(",", " ").replace(";", " ").split()
                entry[column] = value
        entries.append(entry)
    if not entries:
        raise ManifestError(f"manifest {str(path)!r} lists no trials (only a header)")
    return entries


def load_manifest(
    path: str | os.PathLike, output_root: str | os.PathLike | None = None
) -> Manifest:
    """Read and validate a TOML or CSV manifest (every trial's configuration is validated).

    Raises :class:`ManifestError` naming the manifest file and the trial.
    """
    path = Path(path)
    if not path.is_file():
        raise ManifestError(f"manifest {str(path)!r} does not exist; check the path")
    folder = Path(os.path.abspath(path)).parent
    base = root = None
    if path.suffix.lower() == ".csv":
        entries = _load_csv_manifest(path)
    elif path.suffix.lower() == ".toml":
        entries, base, root = _load_toml_manifest(path)
    else:
        raise ManifestError(f"manifest {str(path)!r}: expected a .toml or .csv file")
    if output_root is not None:
        out_root = Path(output_root).expanduser()
    elif root:
        out_root = Path(str(root)).expanduser()
        out_root = out_root if out_root.is_absolute() else folder / out_root
    else:
        out_root = folder / f"{path.stem}_results"
    out_root = Path(os.path.abspath(out_root))
    if isinstance(base, str):
        base = _read_config_file(
            folder / Path(base).expanduser(), _where(path), "base configuration"
        )
        base.pop("name", None)
    elif isinstance(base, dict):
        _check_keys(nest_dotted_keys(base), _trial_fields(), f"{_where(path)}, [base]", "field")
        base = _resolve_paths(nest_dotted_keys(base), folder)
    elif base is not None:
        raise ManifestError(f"{_where(path)}: 'base' must be a configuration file path or a table")
    trials = [
        _build_trial(e, i, path, folder, base, out_root) for i, e in enumerate(entries, start=1)
    ]
    _check_unique(trials, path, out_root)
    return Manifest(path=path, trials=trials, output_root=out_root)


def _as_manifest(manifest_or_configs, output_root) -> Manifest:
    if isinstance(manifest_or_configs, Manifest):
        if output_root is None:
            return manifest_or_configs
        if manifest_or_configs.path is not None:
            return load_manifest(manifest_or_configs.path, output_root)
        manifest_or_configs = [t.config for t in manifest_or_configs.trials]
    if isinstance(manifest_or_configs, str | os.PathLike):
        return load_manifest(manifest_or_configs, output_root)
    root = Path(os.path.abspath(output_root if output_root is not None else "batch_results"))
    trials = []
    for i, item in enumerate(manifest_or_configs, start=1):
        if isinstance(item, BatchTrial):
            trials.append(item)
            continue
        if isinstance(item, TrialConfig):
            config = item
        elif isinstance(item, Mapping):
            try:
                config = TrialConfig.from_dict(dict(item))
            except TrialInputError as error:
                raise ManifestError(f"{_where(None, i)}: {error}") from None
        elif isinstance(item, str | os.PathLike):
            config = TrialConfig.load(item)
        else:
            raise ManifestError(
                f"{_where(None, i)}: expected a TrialConfig, a dict or a "
                f"configuration file, got {type(item).__name__}"
            )
        name = _safe_name(config.trial_name, _where(None, i))
        trials.append(BatchTrial(name=name, config=config, output=root / name, entry=i))
    if not trials:
        raise ManifestError("no trials given")
    _check_unique(trials, None, root)
    return Manifest(path=None, trials=trials, output_root=root)


# ----------------------------------------------------------------------------- resume
def _digest_path(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_file():
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    if path.is_dir():
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(str(p.relative_to(path)).encode())
            h.update(_digest_path(p).encode())
        return h.hexdigest()
    return "missing"


def input_digests(config: TrialConfig) -> dict[str, str]:
    """SHA-256 of each input file (a folder: of its files) of a configuration, and of the
    files the model reads objects from (``<ForceSet file="forces.xml"/>``: its muscles), as
    ``model file <name>``."""
    from .io.muscle_analysis import included_files

    digests = {key: _digest_path(path) for key, path in config.input_paths().items()}
    model = Path(config.model)
    if model.is_file():
        for name, path in included_files(model).items():
            digests[f"model file {name}"] = _digest_path(path)
    return digests


def _comparable(config: TrialConfig) -> dict:
    data = config.model_dump(mode="json")
    for key in _IGNORED_FOR_RESUME:
        data.pop(key, None)
    # how many processes solved the independent parts, how many BLAS threads MUMPS had, how
    # the allocator served its memory or whether the derivatives ran compiled does not change
    # the results; nor does the weight on
    # uF / uv where the formulation has no such control (rigid tendon, F1, F2)
    if isinstance(data.get("settings"), dict):
        data["settings"].pop("parallel_workers", None)
        if not Formulation(config.settings.formulation).is_implicit:
            data["settings"].pop("extra_control_weight", None)
        if isinstance(data["settings"].get("solver"), dict):
            data["settings"]["solver"].pop("linear_algebra_threads", None)
            data["settings"]["solver"].pop("reuse_freed_memory", None)
            data["settings"]["solver"].pop("compiled_derivatives", None)
    return data


def check_results(folder: str | os.PathLike, config: TrialConfig) -> tuple[bool, str]:
    """Whether ``folder`` holds complete, converged results of ``config`` (and why not)."""
    return _check_results(folder, config, require_converged=True)


def _check_results(
    folder: str | os.PathLike, config: TrialConfig, require_converged: bool
) -> tuple[bool, str]:
    """:func:`check_results`; with ``require_converged=False`` the complete results of a solve
    that did not converge pass too (a trial that finished as the batch was interrupted)."""
    folder = Path(folder)
    if not folder.is_dir():
        return False, "no results yet"
    marker = folder / BATCH_MARKER
    if not marker.is_file():
        return False, f"results incomplete or not written by a batch (no {BATCH_MARKER})"
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False, "summary.json missing or unreadable"
    if require_converged and (
        summary.get("converged") is not True or (folder / "NOT_CONVERGED.txt").exists()
    ):
        return False, "the earlier solve did not converge"
    try:
        found = TrialConfig.from_json(folder / CONFIG_FILE)
        written = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    except (TrialInputError, OSError, json.JSONDecodeError):
        return False, "config.json missing or unreadable"
    if "padding_min_s" not in (written.get("settings") or {}):
        # solved before the setting existed: padded by exactly padding_samples
        found = found.with_changes({"settings.padding_min_s": 0.0})
    if "corrector" not in ((written.get("settings") or {}).get("solver") or {}):
        # solved before the setting existed: without IPOPT's corrector
        found = found.with_changes({"settings.solver.corrector": "none"})
    if _comparable(found) != _comparable(config):
        a, b = _comparable(found), _comparable(config)
        changed = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        return False, f"configuration changed ({', '.join(changed)})"
    try:
        recorded = json.loads(marker.read_text(encoding="utf-8")).get("input_digests")
    except (OSError, json.JSONDecodeError):
        return False, f"{BATCH_MARKER} unreadable"
    current = input_digests(config)
    if recorded != current:
        changed = sorted(
            k
            for k in set(current) | set(recorded or {})
            if (recorded or {}).get(k) != current.get(k)
        )
        return False, f"input file(s) changed: {', '.join(changed)}"
    return True, "complete results found"


def _stale(folder: Path) -> list[Path]:
    parent = folder.parent
    if not parent.is_dir():
        return []
    pattern = f".{folder.name}."
    return [
        p
        for p in parent.iterdir()
        if p.name.startswith(pattern) and (p.name.endswith(".partial") or ".old-" in p.name)
    ]


def _clean_stale(folder: Path) -> int:
    removed = 0
    for p in _stale(folder):
        shutil.rmtree(p, ignore_errors=True)
        removed += 1
    return removed


# ----------------------------------------------------------------------------- the worker
def _row(name: str, status: str, output=None, **values) -> dict:
    row = {c: None for c in COLUMNS}
    row.update(trial=name, status=status, output=str(output) if output else None)
    row.update(values)
    return row


def run_trial(payload: dict) -> dict:
    """Solve one trial on a worker: build it from the JSON configuration, solve, write the
    results folder atomically; returns a small JSON-ready dict (never raises for a bad trial)."""
    from .solving.solution import non_convergence_advice
    from .workflow import check_output_folder, solve_config

    started = time.perf_counter()
    name, final = payload["name"], Path(payload["output"])
    worker = f"{socket.gethostname()}:{os.getpid()}"
    notes: list[str] = []
    staging = None
    try:
        config = TrialConfig.model_validate(payload["config"])
        # replaced at the end: only a results folder that holds none of the inputs
        check_output_folder(final, True, config)
        final.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(
            tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".partial", dir=final.parent)
        )
        (staging / "worker.json").write_text(
            json.dumps(
                {
                    "trial": name,
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "started": _dt.datetime.now().isoformat(timespec="seconds"),
                }
            ),
            encoding="utf-8",
        )
        result = staging / "result"
        to_solve = config
        requested = getattr(config.settings, "parallel_workers", 1)
        if requested not in (1, "auto") and in_daemonic_process():
            # A daemonic worker process cannot start processes; the parts give the same result
            # one after the other (the batch already runs trials in parallel).
            to_solve = config.with_changes({"settings.parallel_workers": 1})
            notes.append(
                "settings.parallel_workers ignored on this Dask worker (a daemonic process "
                "cannot start processes; start workers with distributed.worker.daemon: false): "
                "independent parts solved one after the other"
            )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # the libraries' deprecations are addressed to their developers, not in the notes
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            solution = solve_config(to_solve, output=result)
            if payload.get("report"):
                try:
                    from .report import report_command

                    report_command(result)
                except Exception as error:  # a figure problem must not fail the trial
                    notes.append(f"report not written: {type(error).__name__}: {error}")
        notes += list(dict.fromkeys(str(w.message) for w in caught))
        # and what the solve said of its results (edges, reserves, passive-force activations)
        notes += [n for n in solution.info.get("solution_notes", []) if n not in notes]
        effective = config.with_changes({"output": str(final)})
        (result / CONFIG_FILE).write_text(effective.to_json() + "\n", encoding="utf-8")
        wall = time.perf_counter() - started
        (result / BATCH_MARKER).write_text(
            json.dumps(
                {
                    "trial": name,
                    "worker": worker,
                    "wall_time_s": wall,
                    "finished": _dt.datetime.now().isoformat(timespec="seconds"),
                    "input_digests": input_digests(config),
                },
                indent=2,
            ),
            encoding="utf-8",
        )
        if final.exists():
            aside = final.with_name(f".{final.name}.old-{os.getpid()}-{time.time_ns()}")
            os.replace(final, aside)
            os.replace(result, final)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            os.replace(result, final)
        status = "converged" if solution.converged else "not converged"
        return _row(
            name,
            status,
            final,
            converged=bool(solution.converged),
            iterations=int(solution.iterations),
            objective=float(solution.objective),
            max_reserve_Nm=float(solution.max_reserve_torque_Nm),
            wall_time_s=wall,
            worker=worker,
            note="; ".join(notes)[:4000] or None,
            error=None
            if solution.converged
            else f"IPOPT: {solution.status} after {solution.iterations} iterations. "
            f"{non_convergence_advice(solution)}",
        )
    except TrialInputError as error:
        return _row(
            name,
            "input error",
            final,
            converged=False,
            worker=worker,
            wall_time_s=time.perf_counter() - started,
            error=str(error),
        )
    except Exception as error:  # any failure of this trial is recorded, not raised
        return _row(
            name,
            "error",
            final,
            converged=False,
            worker=worker,
            wall_time_s=time.perf_counter() - started,
            error=f"{type(error).__name__}: {error}",
            traceback=traceback.format_exc(limit=8),
        )
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)


# ----------------------------------------------------------------------------- the batch
@dataclass
class BatchSummary:
    """The outcome of :func:`solve_many`: one row per trial (manifest order)."""

    rows: list[dict]
    output_root: Path
    wall_time_s: float
    workers: int | None = None
    scheduler: str | None = None
    manifest: str | None = None
    csv_path: Path | None = None
    json_path: Path | None = None
    extra: dict = field(default_factory=dict)

    def _count(self, *statuses) -> int:
        return sum(r["status"] in statuses for r in self.rows)

    @property
    def n_solved(self) -> int:
        """Trials solved in this run (converged or not)."""
        return self._count("converged", "not converged")

    @property
    def n_converged(self) -> int:
        """Trials solved and converged in this run (not the skipped ones: ``n_skipped``)."""
        return self._count("converged")

    @property
    def n_skipped(self) -> int:
        """Trials whose complete, converged results from an earlier run were kept."""
        return self._count("skipped")

    @property
    def n_failed(self) -> int:
        return len(self.rows) - self._count(*SUCCESS)

    @property
    def all_succeeded(self) -> bool:
        return self.n_failed == 0

    @property
    def exit_code(self) -> int:
        return 0 if self.all_succeeded else 1

    def row(self, trial: str) -> dict:
        for r in self.rows:
            if r["trial"] == trial:
                return r
        raise KeyError(trial)

    def counts(self) -> dict:
        statuses = [r["status"] for r in self.rows]
        return {s: statuses.count(s) for s in dict.fromkeys(statuses)}

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame([{c: r.get(c) for c in COLUMNS} for r in self.rows])

    def to_dict(self) -> dict:
        return {
            "manifest": self.manifest,
            "output_root": str(self.output_root),
            "wall_time_s": self.wall_time_s,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "counts": self.counts(),
            "all_succeeded": self.all_succeeded,
            **self.extra,
            "trials": self.rows,
        }

    def write(self, folder: str | os.PathLike | None = None) -> tuple[Path, Path]:
        """``batch_summary.csv`` and ``batch_summary.json`` (written atomically)."""
        folder = Path(folder) if folder is not None else self.output_root
        folder.mkdir(parents=True, exist_ok=True)
        csv_path, json_path = folder / SUMMARY_CSV, folder / SUMMARY_JSON
        fd, tmp = create_temporary_file(folder, ".batch_summary.", ".csv")
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(COLUMNS), extrasaction="ignore")
            writer.writeheader()
            for r in self.rows:
                writer.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in COLUMNS})
        os.replace(tmp, csv_path)
        fd, tmp = create_temporary_file(folder, ".batch_summary.", ".json")
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(self.to_dict(), handle, indent=2, default=str)
        os.replace(tmp, json_path)
        self.csv_path, self.json_path = csv_path, json_path
        return csv_path, json_path

    def table(self):
        """The summary as a Rich table."""
        from rich.table import Table

        colors = {"converged": "green", "skipped": "cyan", "not converged": "yellow"}
        table = Table(
            title=f"batch: {len(self.rows)} trials, {self.n_converged} solved now, "
            f"{self.n_skipped} skipped (done), {self.n_failed} failed, "
            f"{self.wall_time_s:.1f} s"
        )
        for column, justify in (
            ("trial", "left"),
            ("status", "left"),
            ("iterations", "right"),
            ("objective", "right"),
            ("max reserve N m", "right"),
            ("wall s", "right"),
        ):
            table.add_column(column, justify=justify)

        def fmt(value, spec):
            return "" if value is None else format(value, spec)

        for r in self.rows:
            color = colors.get(r["status"], "red")
            table.add_row(
                r["trial"],
                f"[{color}]{r['status']}[/{color}]",
                fmt(r.get("iterations"), "d"),
                fmt(r.get("objective"), ".6g"),
                fmt(r.get("max_reserve_Nm"), ".3f"),
                fmt(r.get("wall_time_s"), ".1f"),
            )
        return table

    def print(self, console=None) -> None:
        from rich.console import Console
        from rich.markup import escape

        console = console or Console()
        console.print(self.table())
        for r in self.rows:
            if r["status"] not in SUCCESS and r.get("error"):
                console.print(
                    f"[red]{escape(r['trial'])}[/red] ({escape(r['status'])}): "
                    f"{escape(str(r['error']))}",
                    soft_wrap=True,
                )
        noted = [r["trial"] for r in self.rows
                 if r["status"] in ("converged", "not converged") and r.get("note")]
        if noted:  # said per trial in the files only: a line here, so they are not missed
            where = (f"the 'note' column of {escape(self.csv_path.name)}" if self.csv_path
                     else "each row's 'note'")
            shown = ", ".join(noted[:8]) + (f" and {len(noted) - 8} more" if len(noted) > 8
                                             else "")
            console.print(
                f"[yellow]notes[/yellow] on the inputs or results of {len(noted)} solved "
                f"trial(s), {escape(shown)}: see {where}, or mrs inspect on a trial's "
                "results folder",
                soft_wrap=True,
            )
        if self.csv_path:
            console.print(
                f"summary written to {escape(str(self.csv_path))} and {escape(self.json_path.name)}"
            )


def _report_for_earlier_results(folder: Path, reason: str) -> str:
    """Write the report of a complete results folder that has none; the row's note (with the
    report's own notes, as ``run_trial`` keeps them)."""
    try:
        from .report import report_command

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            figures = report_command(folder)
    except Exception as error:  # a figure problem must not fail the batch
        return f"{reason}; report not written: {type(error).__name__}: {error}"
    said = [*getattr(figures, "notes", []), *(str(w.message) for w in caught)]
    return "; ".join([reason, "its report written now", *dict.fromkeys(said)])


def _skipped_row(trial: BatchTrial, note: str) -> dict:
    """The row of a trial whose complete, converged results from an earlier run are kept."""
    return _row_from_folder(trial, note, "skipped")


def _row_from_folder(trial: BatchTrial, note: str, status: str | None = None) -> dict:
    """A trial's row read from its complete results folder (summary.json, batch_trial.json).
    ``status`` None: "converged" or "not converged" as its summary says (a trial that finished
    as the batch was interrupted: ``run_trial``'s answer was lost), with the same error."""
    summary = json.loads((trial.output / "summary.json").read_text(encoding="utf-8"))
    try:
        marker = json.loads((trial.output / BATCH_MARKER).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        marker = {}
    converged = summary.get("converged") is True and not (
        trial.output / "NOT_CONVERGED.txt").exists()
    status = status or ("converged" if converged else "not converged")
    error = None
    if not converged:
        from types import SimpleNamespace

        from .solving.solution import non_convergence_advice

        solved = SimpleNamespace(  # what the advice reads of a Solution, from its summary.json
            settings=summary.get("settings"),
            status=summary.get("status"),
            formulation=summary.get("formulation"),
            info=summary,  # the solve's info is written into summary.json
        )
        error = (
            f"IPOPT: {summary.get('status')} after {summary.get('iterations')} iterations. "
            f"{non_convergence_advice(solved)}"
        )
    return _row(
        trial.name,
        status,
        trial.output,
        converged=converged,
        error=error,
        iterations=summary.get("iterations"),
        objective=summary.get("objective"),
        max_reserve_Nm=summary.get("max_reserve_torque_Nm"),
        wall_time_s=marker.get("wall_time_s"),
        worker=marker.get("worker"),
        # the notes its solve gave, kept in its summary.json, after this row's own note
        note="; ".join(dict.fromkeys(
            [note, *map(str, summary.get("input_notes") or []),
             *map(str, summary.get("solution_notes") or [])]
        ))[:4000],
    )


#: The Dask preload of the batch's local workers (they leave SIGINT to the driver).
WORKER_SETUP = "muscle_redundancy.batch_worker"

UNGUARDED_SCRIPT = (
    "a script that calls solve_many must call it under `if __name__ == \"__main__\":`: the "
    "local Dask workers are new Python processes that import the script, and without the "
    "guard each of them starts the batch again"
)


def _client_for(scheduler, workers: int):
    """(client, things to close): a new LocalCluster, an address, a Client or a Cluster."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is None:
        try:
            with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
                cluster = LocalCluster(
                    n_workers=int(workers),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # any free port: batches may run side by side
                    silence_logs=logging.ERROR,
                    scheduler_kwargs={"allowed_failures": 0},
                    # Ctrl-C reaches the workers too (one process group): they leave it to
                    # this process, which stops them (no traceback of theirs on the terminal)
                    preload=[WORKER_SETUP],
                )
        except RuntimeError as error:
            if "failed to start" not in str(error):
                raise
            main = sys.modules.get("__main__")
            hint = ("; if the script calls solve_many outside `if __name__ == \"__main__\":`,"
                    " move the call under it" if getattr(main, "__file__", None) else "")
            raise RuntimeError(
                f"the local Dask workers did not start ({error}){hint}"
            ) from None
        client = Client(cluster)
        return client, [client, cluster], f"LocalCluster({int(workers)} workers)"
    if isinstance(scheduler, Client):
        return scheduler, [], str(getattr(scheduler.scheduler, "address", scheduler))
    if isinstance(scheduler, str | os.PathLike):
        client = Client(str(scheduler), timeout="30s")
        return client, [client], str(scheduler)
    if hasattr(scheduler, "scheduler_address"):  # a dask Cluster (e.g. dask_jobqueue)
        client = Client(scheduler)
        return client, [client], str(scheduler.scheduler_address)
    raise TypeError(
        "scheduler must be None, an address 'tcp://host:port', a distributed "
        f"Client or a Cluster, not {type(scheduler).__name__}"
    )


def _crash_row(trial: BatchTrial, error: BaseException, started: float | None) -> dict:
    from distributed import KilledWorker

    if isinstance(error, KilledWorker):
        status, text = (
            "crashed",
            (
                "the worker process running this trial died (crashed, killed or out of memory); "
                f"{type(error).__name__}: {error}"
            ),
        )
    else:
        status, text = "error", f"{type(error).__name__}: {error}"
    return _row(
        trial.name,
        status,
        trial.output,
        converged=False,
        error=text,
        wall_time_s=None if started is None else time.perf_counter() - started,
    )


def _check_own_root(root: Path, manifest: Manifest) -> None:
    """An output root whose summary was written for another manifest file is refused: this
    batch would replace that summary, and that manifest's trials of the same names."""
    try:
        earlier = json.loads((root / SUMMARY_JSON).read_text(encoding="utf-8")).get("manifest")
    except (OSError, ValueError, AttributeError):
        return  # no summary yet (or not one of ours to read): nothing to protect
    ours = os.path.abspath(manifest.path) if manifest.path else None
    if earlier is None or ours is None:
        return
    # (summaries before 2026-12-18 recorded the path as given: then its name is compared)
    same = (
        os.path.abspath(earlier) == ours
        if os.path.isabs(earlier)
        else Path(earlier).name == Path(ours).name
    )
    if not same:
        raise TrialInputError(
            f"the output root {str(root)!r} holds the results of another manifest ({earlier!r}, "
            f"see its {SUMMARY_JSON}); this batch would replace that summary and its trials of "
            "the same names. Give this manifest its own output root (--output-root, or "
            f"output_root in the manifest), or remove {SUMMARY_JSON} there if that manifest "
            "was moved or renamed"
        )


def solve_many(
    manifest_or_configs,
    output_root=None,
    workers: int = 2,
    scheduler=None,
    force: bool = False,
    progress: bool = True,
    console=None,
    report: bool = False,
) -> BatchSummary:
    """Solve every trial of a manifest (or a list of TrialConfig / dicts / config files) on Dask.

    scheduler: None (start ``LocalCluster(n_workers=workers, threads_per_worker=1,
    processes=True)``), an address ``"tcp://host:8786"``, or a distributed ``Client`` or Cluster
    (e.g. ``dask_jobqueue.SLURMCluster``). Trials whose results folder is complete are skipped
    unless ``force``. Returns the :class:`BatchSummary` (also written as ``batch_summary.csv``
    and ``.json`` in the output root); ``progress`` shows a progress bar and the summary table.
    """
    from rich.console import Console

    if scheduler is None and importing_the_main_module_in_a_spawned_child():
        raise SystemExit(f"{UNGUARDED_SCRIPT} (this worker process stops here)")
    started = time.perf_counter()
    manifest = _as_manifest(manifest_or_configs, output_root)
    root = manifest.output_root
    if root.exists() and not root.is_dir():
        raise TrialInputError(
            f"the batch's output root {str(root)!r} is a file; name a folder (output_root or "
            "--output-root)"
        )
    try:
        check_creatable(root, "the batch's output root")
    except ValueError as error:
        raise TrialInputError(f"{error}; name another folder (--output-root)") from None
    _check_own_root(root, manifest)
    console = console or Console()
    rows: dict[str, dict] = {}
    todo: list[BatchTrial] = []
    unreported: list[BatchTrial] = []
    reasons: dict[str, str] = {}
    for trial in manifest.trials:
        _clean_stale(trial.output)
        done, reason = check_results(trial.output, trial.config)
        if done and not force:
            rows[trial.name] = _skipped_row(trial, reason)
            if report and not (trial.output / "report.pdf").is_file():
                unreported.append(trial)  # solved earlier with --no-report
        else:
            todo.append(trial)
            if trial.output.exists():
                reasons[trial.name] = "solved again: " + ("force" if force else reason)
    label: list = [None]
    interrupted = False
    try:
        # the reports of results kept from an earlier run without one, made here from them
        for trial in unreported:
            rows[trial.name]["note"] = _report_for_earlier_results(
                trial.output, rows[trial.name]["note"]
            )
    except KeyboardInterrupt:
        interrupted = True
    if todo and not interrupted:
        try:
            _run(
                todo,
                rows,
                label,
                scheduler,
                workers,
                progress,
                console,
                len(manifest.trials),
                len(manifest.trials) - len(todo),
                report,
            )
        except KeyboardInterrupt:
            interrupted = True
        for name, reason in reasons.items():
            if name in rows:
                note = rows[name].get("note")
                rows[name]["note"] = reason + (f"; {note}" if note else "")
    summary = BatchSummary(
        rows=[rows[t.name] for t in manifest.trials if t.name in rows],
        output_root=manifest.output_root,
        wall_time_s=time.perf_counter() - started,
        workers=int(workers) if scheduler is None else None,
        scheduler=label[0],
        manifest=os.path.abspath(manifest.path) if manifest.path else None,
        extra={
            "finished": _dt.datetime.now().isoformat(timespec="seconds"),
            "force": force,
            "interrupted": interrupted,
        },
    )
    summary.write()
    if progress:
        summary.print(console)
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _run(
    todo: list[BatchTrial],
    rows: dict,
    label: list,
    scheduler,
    workers,
    progress,
    console,
    total,
    done_before,
    report=False,
) -> None:
    """Solve ``todo``, filling ``rows`` (trial name -> row) as trials finish."""
    from distributed import as_completed
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    client, to_close, label[0] = _client_for(scheduler, workers)
    bar = Progress(
        TextColumn("[bold]solving trials"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
        console=console,
        disable=not progress,
    )
    futures: dict = {}
    started: dict = {}
    submitted: dict = {}
    pending = list(todo)
    # On our own cluster, at most one trial per worker is handed to the scheduler at a time:
    # otherwise it may assign a second trial to a busy worker (queuing only applies to large
    # task groups), and with allowed_failures=0 a crash of that worker would fail both.
    window = len(pending) if scheduler is not None else max(1, int(workers))
    completed = as_completed()

    def submit_next() -> None:
        trial = pending.pop(0)
        payload = trial.payload()
        payload["report"] = report
        future = client.submit(
            run_trial,
            payload,
            retries=0,
            pure=False,
            key=f"mrs-trial-{trial.name}-{time.time_ns()}",
        )
        futures[future] = trial
        started[trial.name] = time.perf_counter()
        submitted[trial.name] = time.time()
        completed.add(future)

    try:
        with bar:
            task = bar.add_task("trials", total=total, completed=done_before, last="")
            for _ in range(min(window, len(pending))):
                submit_next()
            try:
                for future in completed:
                    trial = futures[future]
                    try:
                        row = future.result()
                    except BaseException as error:  # KilledWorker, CancelledError, ...
                        if isinstance(error, KeyboardInterrupt):
                            raise
                        row = _crash_row(trial, error, started[trial.name])
                    rows[trial.name] = row
                    color = "green" if row["status"] in SUCCESS else "red"
                    bar.update(
                        task, advance=1, last=f"[{color}]{trial.name}: {row['status']}[/{color}]"
                    )
                    if pending:
                        submit_next()
            except KeyboardInterrupt:
                try:
                    _take_finished(futures, rows, started)
                    # The local workers stop (a trial running still may complete its folder
                    # meanwhile, or is cut short): only then do the folders say what finished.
                    _close_all(to_close)
                finally:  # (also if Ctrl-C is pressed again meanwhile)
                    _count_written_folders(futures, rows, submitted)
                    for trial in todo:
                        if trial.name not in rows:
                            rows[trial.name] = _row(
                                trial.name,
                                "cancelled",
                                trial.output,
                                converged=False,
                                error="interrupted",
                            )
                raise
    finally:
        _close_all(to_close)


def _close_all(to_close: list) -> None:
    """Close the client and the cluster the batch opened (best effort), once."""
    while to_close:
        thing = to_close.pop(0)
        try:
            thing.close()
        except Exception:  # closing a broken cluster is best effort
            pass


def _take_finished(futures: dict, rows: dict, started: dict) -> None:
    """On Ctrl-C, while the workers still hold their answers: the rows of trials whose futures
    finished but were not yet counted (their results, or the trial's own crash); the other
    futures are cancelled."""
    for future, trial in futures.items():
        if trial.name in rows:
            continue
        if future.done() and not future.cancelled():
            try:
                rows[trial.name] = future.result(timeout=1)
                continue
            except TimeoutError:  # its worker is gone: see its folder later
                pass
            except KeyboardInterrupt:  # pressed again: the folders will tell
                raise
            except BaseException as error:  # the trial's own crash
                rows[trial.name] = _crash_row(trial, error, started.get(trial.name))
                continue
        future.cancel()


def _count_written_folders(futures: dict, rows: dict, submitted: dict) -> None:
    """On Ctrl-C, once the local workers are stopped: the rows of submitted trials not counted
    yet whose results folder was completed during this batch (``submitted``: trial name ->
    wall-clock time of its submission; older results solved again with force do not count),
    converged or not as their summary.json says; the others stay to be marked cancelled."""
    for trial in futures.values():
        if trial.name in rows:
            continue
        marker = trial.output / BATCH_MARKER
        try:
            fresh = marker.stat().st_mtime >= submitted[trial.name] - 1.0
        except (OSError, KeyError):
            fresh = False
        if fresh and _check_results(trial.output, trial.config, require_converged=False)[0]:
            rows[trial.name] = _row_from_folder(trial, "finished as the batch was interrupted")


def batch_command(
    manifest,
    workers: int = 2,
    scheduler: str | None = None,
    force: bool = False,
    output_root=None,
    *,
    console=None,
    report: bool = True,
) -> int:
    """``mrs batch MANIFEST``: solve, print the progress and summary; returns the exit code:
    0 if every trial converged (now or earlier), 1 if any failed, 2 if the manifest is invalid
    or the scheduler cannot be reached (nothing solved), 130 if interrupted (Ctrl-C; the
    summary of what finished is written, the rest is marked cancelled)."""
    from rich.console import Console
    from rich.markup import escape

    console = console or Console()
    try:
        summary = solve_many(
            manifest,
            output_root=output_root,
            workers=workers,
            scheduler=scheduler,
            force=force,
            progress=True,
            console=console,
            report=report,
        )
    except TrialInputError as error:
        console.print(f"[bold red]error:[/bold red] {escape(str(error))}", soft_wrap=True)
        return 2
    except OSError as error:  # e.g. the scheduler address cannot be reached
        console.print(f"[bold red]error:[/bold red] {escape(str(error))}", soft_wrap=True)
        return 2
    except KeyboardInterrupt:
        console.print("[bold red]interrupted[/bold red]: rerun the same command to resume")
        return 130
    if not summary.all_succeeded:
        console.print(f"[bold red]{summary.n_failed} of {len(summary.rows)} trial(s) failed[/]")
    return summary.exit_code
