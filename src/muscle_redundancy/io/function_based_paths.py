"""Muscle-tendon lengths and moment arms from a FunctionBasedPathSet, without OpenSim.

OpenSim (4.5 and later) can replace a model's geometric muscle paths by functions of the
coordinates: a ``FunctionBasedPath`` per muscle, as Moco's
``ModOpReplacePathsWithFunctionBasedPaths`` applies them from a ``.xml`` set (the files that
OpenSim's ``PolynomialPathFitter`` writes). When every length function is a
``MultivariatePolynomialFunction`` and no moment-arm or lengthening-speed functions are given,
OpenSim's path is

    lMT(q) = P(q_1, ..., q_n)          (m; q in the model's units, rad or m)
    d_j(q) = -dP/dq_j                  (moment arm about q_j; 0 about coordinates not listed)

with n the path's ``coordinate_paths`` in their order. Both are evaluated here in NumPy for
all frames at once: no OpenSim process, no cache needed (80 muscles x 1131 frames of the
Rajagopal walk in a few milliseconds), and the same numbers as OpenSim's worker to rounding
(4e-16 m in length, 7e-17 m in moment arms on that walk; tested to 1e-12 m).

Coefficient order (OpenSim's ``MultivariatePolynomialFunction``, "ascending powers starting
from the last independent component"): the exponent of q_1 is the outermost loop, that of q_n
the innermost, each running from 0 to what the total ``order`` leaves. For dimension 2 and
order 2 the terms are 1, q2, q2^2, q1, q1 q2, q1^2. :func:`polynomial_exponents` gives this
table; a set whose coefficient count does not match it is refused.

Coordinates are posed as OpenSim's worker poses them (``opensim_worker``): values from the
motion (degrees converted for rotational coordinates when the file or the configuration says
so), the model's default value for coordinates that are locked or absent from the motion.
Anything this module does not evaluate itself (another function type, moment-arm functions, a
muscle without a function-based path, a path coordinate that follows a coupler constraint or
whose unit is not known) makes :func:`native_geometry` return the reason instead, and the
caller runs OpenSim as before.
"""

from __future__ import annotations

import functools
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..problem.muscle_geometry import MuscleGeometry
from .opensim_worker import (
    ONE_TURN_RAD,
    coordinate_name_of_label,
    degrees_without_declaration,
    frames_in_window,
    largest_magnitude,
    no_frames_in_window,
)

__all__ = [
    "FunctionBasedPathSet",
    "FunctionBasedPathsError",
    "PolynomialPath",
    "evaluates_natively",
    "monomials",
    "native_geometry",
    "polynomial_exponents",
    "read_function_based_paths",
]


class FunctionBasedPathsError(ValueError):
    """A FunctionBasedPathSet file that cannot be read (the message names the file and path),
    or a motion or choice of coordinates that OpenSim's muscle analysis refuses too."""


def polynomial_exponents(dimension: int, order: int) -> np.ndarray:
    """(n_terms, dimension) exponents of OpenSim's ``MultivariatePolynomialFunction`` terms,
    in the order of its coefficients (see the module docstring); n_terms = C(dimension +
    order, order)."""
    if dimension < 1 or order < 0:
        raise ValueError(
            f"dimension {dimension} and order {order}: need dimension >= 1, order >= 0"
        )
    rows: list[tuple[int, ...]] = []

    def expand(prefix: tuple[int, ...], left: int) -> None:
        if len(prefix) == dimension:
            rows.append(prefix)
            return
        for power in range(left + 1):
            expand(prefix + (power,), left - power)

    expand((), order)
    return np.array(rows, dtype=int).reshape(len(rows), dimension)


def monomials(values: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """(n_frames, n_terms) the terms prod_j q_j^e_j at (n_frames, n_coordinates) values."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    order = int(exponents.max(initial=0))
    terms = np.ones((len(values), len(exponents)))
    for j in range(values.shape[1]):
        powers = np.ones((len(values), order + 1))
        for k in range(1, order + 1):
            powers[:, k] = powers[:, k - 1] * values[:, j]
        terms *= powers[:, exponents[:, j]]
    return terms


@dataclass(frozen=True)
class PolynomialPath:
    """One muscle's path length as a polynomial of its coordinates.

    muscle: the muscle name (the last part of the path's name, ``/forceset/<muscle>``).
    coordinates: the coordinate names, in argument order.
    exponents: (n_terms, n_coordinates) from :func:`polynomial_exponents`.
    coefficients: (n_terms,) in m per unit^k.
    coordinate_paths: the coordinates as the file names them (``/jointset/<joint>/<name>``).
    """

    muscle: str
    coordinates: tuple[str, ...]
    exponents: np.ndarray
    coefficients: np.ndarray
    coordinate_paths: tuple[str, ...] = ()

    def derivative_coefficients(self) -> np.ndarray:
        """(n_terms, n_coordinates): column j holds dP/dq_j in the same terms (the term with
        exponents e gets e_j times the coefficient of e + 1_j; the highest degree drops)."""
        index = {tuple(e): i for i, e in enumerate(self.exponents)}
        out = np.zeros((len(self.exponents), len(self.coordinates)))
        for i, e in enumerate(self.exponents):
            for j in range(len(self.coordinates)):
                if e[j] > 0:
                    lower = list(e)
                    lower[j] -= 1
                    out[index[tuple(lower)], j] += e[j] * self.coefficients[i]
        return out

    def length_m(self, values: np.ndarray) -> np.ndarray:
        """lMT (m) at (n_frames, n_coordinates) coordinate values (rad or m)."""
        return monomials(values, self.exponents) @ self.coefficients

    def length_derivatives(self, values: np.ndarray) -> np.ndarray:
        """(n_frames, n_coordinates) dlMT/dq_j (m per rad, or m per m)."""
        return monomials(values, self.exponents) @ self.derivative_coefficients()


@dataclass(frozen=True)
class FunctionBasedPathSet:
    """The polynomial paths of a set, and the paths it has that are not such polynomials
    (path name -> what they are), which only OpenSim evaluates."""

    path: Path
    paths: dict[str, PolynomialPath]
    other: dict[str, str]


def read_function_based_paths(path: str | os.PathLike) -> FunctionBasedPathSet:
    """Read a FunctionBasedPathSet ``.xml`` (see the module docstring). A file whose content
    was parsed before gives the same (shared: do not modify it) set again.

    Raises :class:`FunctionBasedPathsError` naming the file (and the path) for a missing file,
    malformed XML, a path without a name or coordinates, a polynomial with a non-numeric
    dimension, order or coefficient, or a coefficient count that does not match them.
    """
    file = Path(path)
    if not file.is_file():
        raise FunctionBasedPathsError(
            f"function-based path file {str(file)!r} does not exist; check 'function_based_paths'"
        )
    return _parse(file, file.read_bytes())


@functools.lru_cache(maxsize=8)
def _parse(file: Path, content: bytes) -> FunctionBasedPathSet:
    where = f"function-based path file {str(file)!r}"
    try:
        root = ET.fromstring(content)
    except ET.ParseError as error:
        raise FunctionBasedPathsError(f"{where} is not valid XML ({error})") from None
    paths: dict[str, PolynomialPath] = {}
    other: dict[str, str] = {}
    found = list(root.iter("FunctionBasedPath"))
    if not found:
        raise FunctionBasedPathsError(
            f"{where} has no FunctionBasedPath; is it a FunctionBasedPathSet (as written by "
            "OpenSim's PolynomialPathFitter)?"
        )
    for elem in found:
        name = (elem.get("name") or "").strip()
        if not name:
            raise FunctionBasedPathsError(f"{where}: a FunctionBasedPath has no name")
        muscle = name.rstrip("/").split("/")[-1]
        coordinate_paths = tuple((elem.findtext("coordinate_paths") or "").split())
        coordinates = tuple(c.rstrip("/").split("/")[-1] for c in coordinate_paths)
        if not coordinates:
            raise FunctionBasedPathsError(f"{where}: path {name!r} has no coordinate_paths")
        extra = [
            tag
            for tag in ("moment_arm_functions", "lengthening_speed_function")
            if elem.find(tag) is not None and len(elem.find(tag))
        ]
        function = elem.find("length_function")
        kinds = [child.tag for child in function] if function is not None else []
        if extra or kinds != ["MultivariatePolynomialFunction"]:
            other[name] = (
                f"has {' and '.join(extra)}" if extra else f"length_function {kinds or 'missing'}"
            )
            continue
        polynomial = function[0]
        try:
            dimension = int(polynomial.findtext("dimension") or "")
            order = int(polynomial.findtext("order") or "")
            coefficients = np.array(
                [float(c) for c in (polynomial.findtext("coefficients") or "").split()]
            )
        except ValueError as error:
            raise FunctionBasedPathsError(
                f"{where}: path {name!r}: unreadable polynomial ({error})"
            ) from None
        if dimension != len(coordinates) or order < 0:
            raise FunctionBasedPathsError(
                f"{where}: path {name!r} has {len(coordinates)} coordinate(s) but a polynomial of "
                f"dimension {dimension} and order {order}"
            )
        exponents = polynomial_exponents(dimension, order)
        if len(coefficients) != len(exponents) or not np.all(np.isfinite(coefficients)):
            raise FunctionBasedPathsError(
                f"{where}: path {name!r} has {len(coefficients)} coefficient(s); a polynomial of "
                f"dimension {dimension} and order {order} has {len(exponents)} (all finite)"
            )
        if muscle in paths:
            raise FunctionBasedPathsError(f"{where}: two paths for muscle {muscle!r}")
        paths[muscle] = PolynomialPath(
            muscle, coordinates, exponents, coefficients, coordinate_paths
        )
    return FunctionBasedPathSet(file, paths, other)


def evaluates_natively(path: str | os.PathLike) -> bool:
    """Whether every path of the set is a polynomial this module evaluates (a quick check of
    the file alone, before the model and the motion are read); False for unreadable files
    (their error is reported later, where the inputs are checked)."""
    try:
        found = read_function_based_paths(path)
    except FunctionBasedPathsError:
        return False
    return bool(found.paths) and not found.other


def native_geometry(
    function_based_paths: str | os.PathLike,
    model,
    motion,
    coordinates,
    time_window_s=None,
    motion_in_degrees: bool | None = None,
) -> tuple[MuscleGeometry | None, str | None]:
    """(geometry, None), or (None, why OpenSim is needed) for the model's enabled muscles.

    ``model``: an ``OsimModel`` (``read_osim_model``); ``motion``: the motion's
    ``StorageTable``; ``coordinates``: the chosen coordinates (moment arms about these);
    ``time_window_s``: only frames within it (as the OpenSim worker selects them);
    ``motion_in_degrees``: overrides the motion's ``inDegrees`` header.

    OpenSim is needed for: paths that are not such polynomials, an enabled muscle without a
    path, a path for a force the model does not have or on a coordinate path it does not have,
    a path coordinate that follows a coupler or is neither rotational nor translational, and
    models with other enforced constraints (OpenSim's assembly moves the coordinates then).

    Raises :class:`FunctionBasedPathsError` for an unreadable set, and for what OpenSim's
    worker refuses too, with its messages: a chosen coordinate that is locked or follows a
    coupler, no motion frame in the window, a motion without an ``inDegrees`` line whose
    rotational coordinates exceed 2 pi (degrees read as radians give wrong lengths silently).
    """
    found = read_function_based_paths(function_based_paths)
    if found.other:
        name, what = next(iter(found.other.items()))
        return None, f"path {name!r} {what}"
    forces = set(model.muscle_names) | set(model.disabled_muscles) | set(model.other_forces)
    strangers = [m for m in found.paths if m not in forces]
    if strangers:
        return None, f"path(s) for {strangers[:5]}, which the model does not have"
    missing = [m for m in model.muscle_names if m not in found.paths]
    if missing:
        return None, f"no function-based path for muscle(s) {missing[:5]}"
    if model.other_constraints:
        return None, f"the model has other constraints ({', '.join(model.other_constraints[:3])})"
    infos = model.coordinates
    where = f"model {str(model.path)!r}"
    for name in coordinates:
        info = infos.get(name)
        if info is not None and info.has_coupler_constraint:
            raise FunctionBasedPathsError(
                f"coordinate {name!r} of {where} is the dependent coordinate of a coordinate "
                "coupler constraint; choose its independent coordinate instead"
            )
        if info is not None and info.locked:
            raise FunctionBasedPathsError(f"coordinate {name!r} is locked in {where}")
    used: dict[str, None] = {}
    for muscle in model.muscle_names:
        poly = found.paths[muscle]
        for name, full in zip(poly.coordinates, poly.coordinate_paths, strict=True):
            info = infos.get(name)
            if info is None or full.rstrip("/") != f"/jointset/{info.joint}/{name}":
                return None, f"coordinate path {full!r} of {muscle!r} is not in the model"
            if info.has_coupler_constraint:
                return None, f"coordinate {name!r} follows a coupler constraint"
            if info.motion_type not in ("rotational", "translational"):
                return None, f"coordinate {name!r} has motion type {info.motion_type!r}"
            used[name] = None

    time = np.asarray(motion.time_s, dtype=float)
    keep = frames_in_window(time, time_window_s)
    if not keep.any():
        raise FunctionBasedPathsError(no_frames_in_window(motion.path, time, time_window_s))
    column_of: dict[str, int] = {}
    for j, label in enumerate(motion.labels):
        name = coordinate_name_of_label(label)
        if name is not None and name in infos and name not in column_of:
            column_of[name] = j
    if motion_in_degrees is not None:
        in_degrees = motion_in_degrees
    elif motion.in_degrees_declared:
        in_degrees = motion.in_degrees
    else:
        in_degrees = False
        for name, j in column_of.items():  # every coordinate OpenSim's worker would pose
            info = infos[name]
            if info.is_angle and not (info.locked or info.has_coupler_constraint):
                peak = largest_magnitude(motion.values[keep, j])
                if peak > ONE_TURN_RAD:
                    raise FunctionBasedPathsError(
                        degrees_without_declaration(motion.path, name, peak)
                    )
    values: dict[str, np.ndarray] = {}
    for name in used:
        info = infos[name]
        if info.locked or name not in column_of:
            values[name] = np.full(int(keep.sum()), info.default_value)
            continue
        column = motion.values[keep, column_of[name]]
        values[name] = column * (math.pi / 180.0) if (in_degrees and info.is_angle) else column

    muscles = model.muscle_names
    chosen = list(coordinates)
    lengths = np.empty((int(keep.sum()), len(muscles)))
    moment_arms = np.zeros((len(lengths), len(muscles), len(chosen)))
    # the paths that share coordinates and degree share their terms: one product for them all
    groups: dict[tuple, list[int]] = {}
    for m, muscle in enumerate(muscles):
        poly = found.paths[muscle]
        groups.setdefault((poly.coordinates, poly.exponents.tobytes()), []).append(m)
    for members in groups.values():
        first = found.paths[muscles[members[0]]]
        terms = monomials(np.column_stack([values[c] for c in first.coordinates]), first.exponents)
        blocks = [
            np.column_stack(
                [
                    found.paths[muscles[m]].coefficients,
                    found.paths[muscles[m]].derivative_coefficients(),
                ]
            )
            for m in members
        ]
        evaluated = terms @ np.hstack(blocks)  # per muscle: lMT, then dlMT/dq_j
        width = 1 + len(first.coordinates)
        for k, m in enumerate(members):
            lengths[:, m] = evaluated[:, k * width]
            for j, name in enumerate(first.coordinates):
                if name in chosen:
                    moment_arms[:, m, chosen.index(name)] = -evaluated[:, k * width + 1 + j]
    geometry = MuscleGeometry(
        time_s=time[keep],
        muscle_names=tuple(muscles),
        coordinate_names=tuple(chosen),
        lengths_m=lengths,
        moment_arms_m=moment_arms,
    )
    return geometry, None
