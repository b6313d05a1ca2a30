"""Muscle geometry from the output folder of an OpenSim MuscleAnalysis run.

OpenSim's MuscleAnalysis writes, for a run named ``<prefix>``, the files
``<prefix>_MuscleAnalysis_Length.sto`` (muscle-tendon lengths, m) and one
``<prefix>_MuscleAnalysis_MomentArm_<coordinate>.sto`` per coordinate (moment arms, m), each with
a ``time`` column and one column per muscle. This module turns them into a
:class:`~muscle_redundancy.problem.muscle_geometry.MuscleGeometry`.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

import numpy as np

from muscle_redundancy.io.storage import StorageTable, read_storage
from muscle_redundancy.problem.muscle_geometry import MuscleGeometry

__all__ = [
    "MuscleAnalysisFolderError",
    "is_muscle_analysis_folder",
    "moment_arm_coordinates",
    "read_muscle_analysis_folder",
]

_LENGTH_SUFFIX = "_MuscleAnalysis_Length.sto"
_MOMENT_ARM_TAG = "_MuscleAnalysis_MomentArm_"


class MuscleAnalysisFolderError(ValueError):
    """A MuscleAnalysis output folder that cannot be turned into muscle geometry."""


def _find_length_file(folder: Path, prefix: str | None) -> tuple[Path, str]:
    if prefix is not None:
        path = folder / f"{prefix}{_LENGTH_SUFFIX}"
        if not path.is_file():
            raise MuscleAnalysisFolderError(
                f"MuscleAnalysis folder {str(folder)!r} has no file {path.name!r} (prefix "
                f"{prefix!r}); check the prefix, or run OpenSim's MuscleAnalysis into this folder."
            )
        return path, prefix
    found = sorted(folder.glob(f"*{_LENGTH_SUFFIX}"))
    if not found:
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r} has no '*{_LENGTH_SUFFIX}' file; run "
            "OpenSim's MuscleAnalysis (with moment arms for your coordinates) into this folder, "
            "or point to the folder that holds its output."
        )
    if len(found) > 1:
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r} holds several Length files "
            f"({', '.join(p.name for p in found)}); pass prefix=... to choose one run."
        )
    return found[0], found[0].name[: -len(_LENGTH_SUFFIX)]


def is_muscle_analysis_folder(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` holds an OpenSim MuscleAnalysis Length file."""
    return Path(folder).is_dir() and any(Path(folder).glob(f"*{_LENGTH_SUFFIX}"))


def moment_arm_coordinates(folder: str | os.PathLike, prefix: str | None = None) -> list[str]:
    """The run's prefix-free coordinates with a MomentArm file in ``folder`` (sorted); raises
    :class:`MuscleAnalysisFolderError` as ``read_muscle_analysis_folder`` does for a folder
    without a (single) Length file."""
    folder = Path(folder)
    _, prefix = _find_length_file(folder, prefix)
    start = f"{prefix}{_MOMENT_ARM_TAG}"
    return sorted(
        p.name[len(start) : -len(".sto")] for p in folder.glob(f"{start}*.sto") if p.is_file()
    )


def read_muscle_analysis_folder(
    folder: str | os.PathLike,
    coordinates: list[str],
    muscles: list[str] | None = None,
    *,
    prefix: str | None = None,
    time_tolerance_s: float = 1e-9,
) -> MuscleGeometry:
    """Read lengths and moment arms written by OpenSim's MuscleAnalysis into MuscleGeometry.

    Parameters
    ----------
    folder: the MuscleAnalysis output folder.
    coordinates: the coordinates whose moment arms to read (one MomentArm file each).
    muscles: the muscles to keep, in this order; None keeps all muscles of the Length file.
    prefix: the run name before ``_MuscleAnalysis_``; needed only if the folder holds
        several runs.
    time_tolerance_s: how far the time stamps of the files may differ.

    Raises :class:`MuscleAnalysisFolderError`, naming the folder or file and what to do, for:
    a missing folder, no Length file, a coordinate without MomentArm file (listing those that
    have one), muscle columns that differ between files, time stamps that differ between files.
    Problems inside a file raise :class:`~muscle_redundancy.io.storage.StorageError`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r} does not exist (or is not a folder); "
            "check the path."
        )
    coordinates = list(coordinates)
    if not coordinates:
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r}: no coordinates asked for; pass the "
            "coordinates whose moment arms you need."
        )
    length_path, prefix = _find_length_file(folder, prefix)
    start = f"{prefix}{_MOMENT_ARM_TAG}"
    available = moment_arm_coordinates(folder, prefix)
    missing = [c for c in coordinates if c not in available]
    if missing:
        hints = []
        for c in missing:
            close = difflib.get_close_matches(c, available, n=3)
            hints.append(f"{c!r}" + (f" (close: {close})" if close else ""))
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r} has no MomentArm file for coordinate(s) "
            f"{', '.join(hints)} (expected e.g. '{start}{missing[0]}.sto'). Coordinates with "
            f"a MomentArm file: {', '.join(available) or 'none'}. Choose among those, or rerun "
            "the MuscleAnalysis with moment arms for these coordinates."
        )

    length = read_storage(length_path)
    arms: list[StorageTable] = [read_storage(folder / f"{start}{c}.sto") for c in coordinates]

    if muscles is None:
        names = list(length.labels)
    else:
        names = list(muscles)
        absent = [m for m in names if m not in length.labels]
        if absent:
            close = {m: difflib.get_close_matches(m, length.labels, n=3) for m in absent}
            raise MuscleAnalysisFolderError(
                f"Length file {str(length_path)!r} has no column for muscle(s) {absent} "
                f"(close matches: {close}); check the names against the model. Muscles in the "
                f"file: {', '.join(length.labels)}."
            )
        dups = sorted({m for m in names if names.count(m) > 1})
        if dups:
            raise MuscleAnalysisFolderError(
                f"MuscleAnalysis folder {str(folder)!r}: muscle(s) {dups} asked for twice; "
                "list each muscle once."
            )

    if not names:
        raise MuscleAnalysisFolderError(
            f"MuscleAnalysis folder {str(folder)!r}: no muscles to read (muscles=[] or an empty "
            "Length file); pass the muscles you need."
        )
    for table in arms:
        if muscles is None and set(table.labels) != set(length.labels):
            only_len = [m for m in length.labels if m not in table.labels]
            only_arm = [m for m in table.labels if m not in length.labels]
            raise MuscleAnalysisFolderError(
                f"muscle columns disagree between {str(length_path)!r} and "
                f"{str(table.path)!r}: only in the Length file: {only_len or 'none'}; only in "
                f"the MomentArm file: {only_arm or 'none'}. Use files from the same "
                "MuscleAnalysis run, or pass muscles=[...] with muscles present in all files."
            )
        absent = [m for m in names if m not in table.labels]
        if absent:
            raise MuscleAnalysisFolderError(
                f"muscle columns disagree: MomentArm file {str(table.path)!r} has no column for "
                f"muscle(s) {absent}, which {str(length_path)!r} has. Use files from the same "
                "MuscleAnalysis run, or leave those muscles out."
            )
        if table.time_s.shape != length.time_s.shape or not np.allclose(
            table.time_s, length.time_s, rtol=0.0, atol=time_tolerance_s
        ):
            if table.time_s.shape != length.time_s.shape:
                detail = f"{table.time_s.size} time stamps vs {length.time_s.size}"
            else:
                k = int(np.flatnonzero(np.abs(table.time_s - length.time_s) > time_tolerance_s)[0])
                detail = (
                    f"first difference at row {k + 1}: {table.time_s[k]:.10g} s vs "
                    f"{length.time_s[k]:.10g} s"
                )
            raise MuscleAnalysisFolderError(
                f"time stamps disagree between {str(table.path)!r} and {str(length_path)!r} "
                f"({detail}). Use files from the same MuscleAnalysis run."
            )

    lengths_m = np.column_stack([length.column(m) for m in names])
    moment_arms_m = np.stack(
        [np.column_stack([t.values[:, t.labels.index(m)] for m in names]) for t in arms], axis=2
    )
    return MuscleGeometry(
        time_s=length.time_s.copy(),
        muscle_names=tuple(names),
        coordinate_names=tuple(coordinates),
        lengths_m=lengths_m,
        moment_arms_m=moment_arms_m,
    )
