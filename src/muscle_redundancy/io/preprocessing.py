"""Preparing measured inputs for a solve: low-pass filtering, resampling onto common times,
automatic muscle selection and per-muscle parameter overrides.

Filtering is a zero-phase Butterworth low-pass (second-order sections applied forward and
backward: ``scipy.signal.butter`` with ``sosfiltfilt``, computed in :mod:`.butterworth` without
importing ``scipy.signal``), 6 Hz by default as in the authors' MATLAB solver. Because the
filter runs twice, the effective order is twice the designed order and the cutoff is where the
combined gain is 0.5 (-6 dB) rather than -3 dB. The filter needs uniform sampling; unevenly
sampled signals are first resampled onto a uniform grid of the median step.

Nothing here imports casadi or opensim.
"""

from __future__ import annotations

import difflib
import fnmatch
from collections.abc import Mapping, Sequence
from dataclasses import fields

import numpy as np

from muscle_redundancy.io.butterworth import edge_extension_samples, zero_phase_lowpass
from muscle_redundancy.problem.cubic_spline import CubicSpline
from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
from muscle_redundancy.problem.muscles import Muscle

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_MOMENT_ARM_THRESHOLD_M",
    "OVERRIDABLE_PARAMETERS",
    "TrialInputError",
    "accepted_override_names",
    "apply_overrides",
    "filter_geometry",
    "lowpass",
    "resample",
    "resample_geometry",
    "select_spanning_muscles",
    "spanned_coordinates",
    "unused_override_notes",
]

DEFAULT_CUTOFF_HZ = 6.0
DEFAULT_MOMENT_ARM_THRESHOLD_M = 1e-4


class TrialInputError(ValueError):
    """Input files or options that cannot make a trial; the message names the file, column or
    muscle and says what to do."""


def _uniform(time: np.ndarray, rtol: float = 1e-3) -> bool:
    dt = np.diff(time)
    return bool(dt.size) and float(np.ptp(dt)) <= rtol * float(np.median(dt))


#: a sampling rate below this is implausible for motion data (time stamps in milliseconds?)
IMPLAUSIBLE_RATE_HZ = 10.0  # 1 kHz data stamped in ms read as 1 Hz


def lowpass(
    time_s: Sequence[float] | np.ndarray,
    values: np.ndarray,
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    order: int = 4,
    *,
    what: str = "signal",
    source: str | None = None,
    setting: str | None = None,
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``values`` (time along axis 0) sampled at ``time_s``.

    ``cutoff_hz`` None (or 0) returns a copy unfiltered. ``order`` is the designed order (the
    forward-backward pass doubles it). Raises :class:`TrialInputError` if the cutoff is not
    below the Nyquist frequency or there are too few samples for the filter; the message names
    ``source`` (where the data come from, e.g. ``"moments file 'ID.sto'"``) and ``setting``
    (the configuration key(s) that set this cutoff), when given.
    """
    time = np.asarray(time_s, dtype=float)
    data = np.asarray(values, dtype=float)
    if not cutoff_hz:
        return data.copy()
    of = f" of {source}" if source else ""
    if order < 1:
        raise TrialInputError(f"filter order for the {what} must be at least 1, got {order}")
    if time.size < 2 or np.any(np.diff(time) <= 0):
        raise TrialInputError(f"cannot filter the {what}{of}: time stamps must increase")
    if not _uniform(time):
        grid = np.linspace(
            time[0], time[-1], int(round((time[-1] - time[0]) / np.median(np.diff(time)))) + 1
        )
        filtered = lowpass(
            grid,
            CubicSpline(time, data)(grid),
            cutoff_hz,
            order,
            what=what,
            source=source,
            setting=setting,
        )
        return CubicSpline(grid, filtered)(time)
    fs = 1.0 / float(np.median(np.diff(time)))
    nyquist = fs / 2
    switch_off = (
        f"lower {setting} below {nyquist:.3g} Hz, or set it to false to switch this filter off"
        if setting
        else "lower the cutoff or switch the filter off"
    )
    if not 0 < cutoff_hz < nyquist:
        data_were = f"{source}, sampled at {fs:g} Hz" if source else f"sampled at {fs:g} Hz"
        remedy = switch_off
        if fs < IMPLAUSIBLE_RATE_HZ:
            remedy = (
                f"a rate below {IMPLAUSIBLE_RATE_HZ:g} Hz is implausible for motion data: the "
                "time column may not be in seconds (milliseconds?); give the time stamps in "
                f"seconds. If the rate is right, {switch_off}"
            )
        raise TrialInputError(
            f"the {what} filter cutoff {cutoff_hz:g} Hz must be positive and below the "
            f"Nyquist frequency {nyquist:g} Hz of the data ({data_were}); {remedy}"
        )
    padlen = edge_extension_samples(order)
    if time.size <= padlen:
        off = f"set {setting} to false" if setting else "switch the filter off"
        raise TrialInputError(
            f"cannot filter the {what}{of}: {time.size} samples, the order-{order} filter "
            f"needs more than {padlen}; use more data, a lower order, or {off}"
        )
    return zero_phase_lowpass(data, order, cutoff_hz / nyquist)


def resample(
    time_s: np.ndarray, values: np.ndarray, new_time_s: np.ndarray, *, what: str = "signal"
) -> np.ndarray:
    """Cubic-spline resampling of ``values`` (time along axis 0) onto ``new_time_s``.

    The new times must lie inside the old ones (1 us tolerance; no extrapolation beyond it).
    """
    time = np.asarray(time_s, dtype=float)
    new = np.asarray(new_time_s, dtype=float)
    if time.shape == new.shape and np.allclose(time, new, rtol=0, atol=1e-9):
        return np.asarray(values, dtype=float).copy()
    tol = 1e-6
    if new.size and (new[0] < time[0] - tol or new[-1] > time[-1] + tol):
        raise TrialInputError(
            f"cannot resample the {what} onto {new[0]:g} to {new[-1]:g} s: its data cover only "
            f"{time[0]:g} to {time[-1]:g} s"
        )
    return CubicSpline(time, np.asarray(values, dtype=float))(
        np.clip(new, time[0], time[-1])
    )


def resample_geometry(geometry: MuscleGeometry, new_time_s: np.ndarray) -> MuscleGeometry:
    """The geometry on other time samples (cubic splines)."""
    return MuscleGeometry(
        time_s=np.asarray(new_time_s, dtype=float).copy(),
        muscle_names=geometry.muscle_names,
        coordinate_names=geometry.coordinate_names,
        lengths_m=resample(
            geometry.time_s, geometry.lengths_m, new_time_s, what="muscle-tendon lengths"
        ),
        moment_arms_m=resample(
            geometry.time_s, geometry.moment_arms_m, new_time_s, what="moment arms"
        ),
    )


def filter_geometry(
    geometry: MuscleGeometry,
    lengths_cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    moment_arms_cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    order: int = 4,
    *,
    source: str | None = None,
    settings: Mapping[str, str] | None = None,
) -> MuscleGeometry:
    """The geometry with lMT and moment arms low-pass filtered (each cutoff None: unfiltered).

    ``source`` (where the geometry comes from) and ``settings`` (``"lengths"`` and
    ``"moment_arms"`` -> the configuration key(s) of that cutoff) go into the errors of
    :func:`lowpass`."""
    settings = settings or {}
    return MuscleGeometry(
        time_s=geometry.time_s,
        muscle_names=geometry.muscle_names,
        coordinate_names=geometry.coordinate_names,
        lengths_m=lowpass(
            geometry.time_s,
            geometry.lengths_m,
            lengths_cutoff_hz,
            order,
            what="muscle-tendon lengths",
            source=source,
            setting=settings.get("lengths"),
        ),
        moment_arms_m=lowpass(
            geometry.time_s,
            geometry.moment_arms_m,
            moment_arms_cutoff_hz,
            order,
            what="moment arms",
            source=source,
            setting=settings.get("moment_arms"),
        ),
    )


def spanned_coordinates(
    geometry: MuscleGeometry, threshold_m: float = DEFAULT_MOMENT_ARM_THRESHOLD_M
) -> dict[str, tuple[str, ...]]:
    """Muscle name -> the chosen coordinates it spans (|moment arm| > threshold at any frame)."""
    peak = np.abs(geometry.moment_arms_m).max(axis=0)  # (n_muscles, n_coordinates)
    return {
        m: tuple(c for j, c in enumerate(geometry.coordinate_names) if peak[i, j] > threshold_m)
        for i, m in enumerate(geometry.muscle_names)
    }


def select_spanning_muscles(
    geometry: MuscleGeometry, threshold_m: float = DEFAULT_MOMENT_ARM_THRESHOLD_M
) -> tuple[str, ...]:
    """The muscles (in geometry order) whose |moment arm| about any chosen coordinate exceeds
    ``threshold_m`` at any frame."""
    spans = spanned_coordinates(geometry, threshold_m)
    return tuple(m for m in geometry.muscle_names if spans[m])


#: Muscle parameters an override may set (Muscle fields, plus short aliases).
OVERRIDABLE_PARAMETERS = tuple(f.name for f in fields(Muscle) if f.name != "name")
_ALIASES = {
    "kT": "tendon_stiffness",
    "max_isometric_force": "max_isometric_force_N",
    "optimal_fiber_length": "optimal_fiber_length_m",
    "tendon_slack_length": "tendon_slack_length_m",
    "pennation_angle_at_optimal": "pennation_angle_at_optimal_rad",
}


def accepted_override_names() -> str:
    """The parameter names an override takes, each with its alias(es): the list the README
    gives and an unknown name's error shows."""
    aliases: dict[str, list[str]] = {}
    for alias, name in _ALIASES.items():
        aliases.setdefault(name, []).append(alias)
    return ", ".join(
        name + (f" (or {' or '.join(aliases[name])})" if name in aliases else "")
        for name in OVERRIDABLE_PARAMETERS
    )


def _match(pattern: str, names: Sequence[str]) -> list[str]:
    hits = []
    for alternative in (p.strip() for p in pattern.split("|")):
        if not alternative:
            continue
        if alternative in names:
            found = [alternative]
        else:
            found = [n for n in names if fnmatch.fnmatchcase(n, alternative)]
        if not found:
            close = difflib.get_close_matches(alternative, names, n=3)
            raise TrialInputError(
                f"muscle override {pattern!r}: {alternative!r} matches no muscle"
                + (f" (close: {close})" if close else "")
                + f". Muscles: {', '.join(names)}. Use exact names or fnmatch patterns "
                "('gas*'), separated by '|'."
            )
        hits += [n for n in found if n not in hits]
    return hits


def apply_overrides(
    muscles: Sequence[Muscle],
    overrides: Mapping[str, Mapping[str, float]] | None,
    known_names: Sequence[str] | None = None,
) -> tuple[Muscle, ...]:
    """Muscles with parameters changed per ``overrides``: ``{pattern: {parameter: value}}``.

    A pattern is an exact muscle name or an ``fnmatch`` pattern, several joined by ``|``
    (``"soleus_r|gas*"``). Patterns are checked against ``known_names`` (default: the muscles
    given), so one may name a model muscle that was not selected; a part that matches nothing
    is an error listing the muscles. Later entries win where patterns overlap. Parameters are
    :data:`OVERRIDABLE_PARAMETERS` (or the OpenSim names, or ``kT``).
    """
    result = {m.name: m for m in muscles}
    original = dict(result)
    merged: dict[str, dict] = {}  # each muscle's changes so far, applied to its original at once
    names = list(known_names) if known_names is not None else list(result)
    for pattern, changes in (overrides or {}).items():
        targets = _match(str(pattern), names)
        clean = {}
        for key, value in dict(changes).items():
            field = _ALIASES.get(key, key)
            if field not in OVERRIDABLE_PARAMETERS:
                raise TrialInputError(
                    f"muscle override {pattern!r}: unknown parameter {key!r}; choose from "
                    f"{accepted_override_names()}; an alias takes its full name's unit (N, m, "
                    "rad, m/s; kT is dimensionless)"
                )
            clean[field] = None if value is None else float(value)
        for name in targets:
            if name in result:
                merged[name] = {**merged.get(name, {}), **clean}
                try:
                    result[name] = original[name].with_changes(**merged[name])
                except ValueError as error:
                    raise TrialInputError(f"muscle override {pattern!r}: {error}") from None
    return tuple(result[m.name] for m in muscles)


def _some(names: list[str], most: int) -> str:
    """Names joined by commas, the first ``most`` of them and how many in all if more."""
    more = f", ... ({len(names)} muscles)" if len(names) > most else ""
    return ", ".join(names[:most]) + more


def unused_override_notes(
    overrides: Mapping[str, Mapping[str, float]] | None,
    solved: Sequence[str],
    known_names: Sequence[str],
) -> list[str]:
    """Notes on the overrides (as :func:`apply_overrides` takes them) that change no solved
    muscle: one per pattern, naming the muscles of ``known_names`` that a part of it (an exact
    name, or a fnmatch pattern matching no solved muscle) names but that are not among
    ``solved``. A ``_l`` for ``_r`` slip would otherwise go unnoticed. A part matching no
    muscle at all is :func:`apply_overrides`'s error."""
    solved_set = set(solved)
    names = list(known_names)
    notes = []
    for pattern in overrides or {}:
        unused: list[str] = []
        for alternative in (p.strip() for p in str(pattern).split("|")):
            if not alternative:
                continue
            hits = _match(alternative, names)
            if not solved_set.intersection(hits):
                unused += [n for n in hits if n not in unused]
        if not unused:
            continue
        one = len(unused) == 1
        close = [c for n in unused for c in difflib.get_close_matches(n, list(solved), n=1)]
        near = f"; close: {_some(list(dict.fromkeys(close)), 5)}" if close else ""
        notes.append(
            f"muscle override {str(pattern)!r} is not used for {_some(unused, 5)}: "
            f"{'it is' if one else 'they are'} not among the solved muscles "
            f"({_some(list(solved), 8)}{near}). Check "
            "the name's side (_r / _l), or solve the muscle too ('muscles', or a coordinate it "
            "spans in 'coordinates')"
        )
    return notes
