"""Real trials end to end: OpenSim files -> :class:`Trial` -> solve -> results folder.

``load_trial(config)`` reads the model's muscles, the inverse-dynamics moments and the muscle
geometry (an OpenSim MuscleAnalysis folder, or OpenSim run in a subprocess), low-pass filters
them, puts them on common times, checks the window, selects the muscles and applies the
per-muscle overrides. ``solve_config(config)`` solves and writes the results with a copy of the
effective configuration (``config.json``).

OpenSim poses at most ``muscle_analysis_max_rate_hz`` frames per second of motion (every k-th
frame of a faster file, and the last), splined back onto every frame, and, when lengths and
moment arms are not filtered, only the window with its padding and a margin (see
``analysis_frames``); it starts before the other inputs are read and runs meanwhile. The
``mrs solve`` command starts the OpenSim worker even earlier, as soon as the configuration is
read (``prestart_muscle_analysis``): it imports OpenSim and loads the model while the package
and the inputs load.

Every problem with the inputs raises :class:`TrialInputError` (a ValueError) naming the file,
column or muscle and saying what to do.

Window at the edge of the data: a window edge that lies outside the data by less than half a
sample step is clipped to the data (with a warning, noted in the trial's metadata and the
results' ``summary.json``); a window further outside is an error stating both ranges. For
example, the gait2392 MuscleAnalysis starts at 0.51667 s (a 60 Hz sample), so the authors'
window 0.516-1.95 s becomes 0.51667-1.95 s. Padding (``Settings.padding_samples_for`` the
data's step: ``padding_samples``, at least ``padding_min_s`` long) is cut short where the data
end.
"""

from __future__ import annotations

import difflib
import os
import warnings
from pathlib import Path

import numpy as np

from .input_checks import (
    check_every_coordinate_crossed,
    check_motion_units,
    check_posed_coordinates,
    check_time_gaps,
    keep_note,
    model_parameter_notes,
    moments_beyond_any_reach,
    note_coordinates_not_in_the_motion,
    note_disabled_muscles,
    note_time_offset,
    tendon_stiffness_from_model,
)
from .io.config import TrialConfig
from .io.preprocessing import (
    TrialInputError,
    apply_overrides,
    filter_geometry,
    lowpass,
    resample,
    resample_geometry,
    spanned_coordinates,
    unused_override_notes,
)
from .io.solution_files import CONFIG_FILE, NOT_CONVERGED_FILE
from .io.storage import DuplicateColumnError
from .problem.muscle_geometry import MuscleGeometry
from .problem.trial import Trial
from .solving.passive_force_cancelling import cancelled_passive_force_muscles  # noqa: F401
from .solving.solution_notes import (  # noqa: F401  (their home before; tests import them here)
    EDGE_EFFECT_S,
    RESERVE_NOTED_NM,
    RESERVE_SHARE_NOTED,
    SHORT_PADDING_S,
    SolutionNote,
    annotate,
    cancelled_passive_force_notes,
    edge_notes,
    large_reserve_notes,
)

__all__ = [
    "TrialInputError",
    "fiber_length_warnings",
    "load_trial",
    "prestart_muscle_analysis",
    "solve_config",
]



def _close(name: str, names) -> str:
    close = difflib.get_close_matches(name, list(names), n=3)
    return f" (close: {', '.join(close)})" if close else ""


def _as_config(config) -> TrialConfig:
    """A TrialConfig from itself, a dict (as a TOML file's tables; relative paths relative to
    the current folder) or a .toml/.json file's path."""
    if isinstance(config, TrialConfig):
        return config
    if isinstance(config, dict):
        return TrialConfig.from_dict(config)
    if not isinstance(config, (str, os.PathLike)):
        raise TypeError(
            "a trial's configuration is a TrialConfig, a dict of its fields or the path of a "
            f".toml/.json file, got {type(config).__name__}"
        )
    return TrialConfig.load(config)


def _missing_file(path: Path, what: str, field: str) -> TrialInputError:
    """The error for an input file that is not there (or is a folder)."""
    problem = "is a folder, not a file" if Path(path).is_dir() else "does not exist"
    return TrialInputError(
        f"{what} file {str(path)!r} {problem}; check '{field}' in the configuration"
    )


def _read_model(path: Path):
    from .io.osim_model import OsimModelError, read_osim_model

    if not Path(path).is_file():
        raise _missing_file(path, "model", "model")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return read_osim_model(path)
    except OsimModelError as error:
        raise TrialInputError(str(error)) from None


def _read_table(
    path: Path,
    what: str,
    field: str,
    nan_checked_columns=None,
    repeated_time_stamps: str = "error",
    notes: list[str] | None = None,
):
    """The storage file of the configuration's ``field``; rows repeating a time stamp are an
    error, or (``repeated_time_stamps`` 'keep-first') dropped with a note kept in ``notes``."""
    from .io.storage import RepeatedTimeStampsError, StorageError, read_storage

    if not Path(path).is_file():
        raise _missing_file(path, what, field)
    keep_first = repeated_time_stamps == "keep-first"
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            table = read_storage(
                path, nan_checked_columns=nan_checked_columns, drop_duplicate_times=keep_first
            )
    except RepeatedTimeStampsError as error:
        raise TrialInputError(
            f"{what}: {error} Or, to keep the first row of each repeated time stamp, set "
            "repeated_time_stamps = 'keep-first' in the configuration (mrs solve: --set "
            "repeated_time_stamps=keep-first)."
        ) from None
    except StorageError as error:
        raise TrialInputError(f"{what}: {error}") from None
    for warning in caught:  # the header's counts are the reader's business; drops are said
        if keep_first and "repeating the previous time stamp" in str(warning.message):
            keep_note(notes if notes is not None else [], str(warning.message).rstrip("."),
                      stacklevel=4)
    return table


def _has_column(table, label: str) -> bool:
    try:
        return table.has_column(label)
    except DuplicateColumnError:
        return True


def _moment_columns(table, coordinates, path) -> np.ndarray:
    available = [label for label in table.labels if label.endswith(("_moment", "_force"))]
    columns = []
    for c in coordinates:
        label = f"{c}_moment"
        if label not in table.labels:
            swapped = (" It has the coordinates' own columns and no moments: it looks like a "
                       "motion file; check 'motion' and 'moments' in the configuration."
                       if not available and all(_has_column(table, k) for k in coordinates)
                       else "")
            raise TrialInputError(
                f"inverse-dynamics file {str(path)!r} has no column {label!r} for coordinate "
                f"{c!r}{_close(label, table.labels)}. Its moment columns are: "
                f"{', '.join(available) or ', '.join(table.labels)}. Check the coordinate name "
                f"or run inverse dynamics for it.{swapped}"
            )
        try:
            columns.append(table.column(label))
        except DuplicateColumnError as error:
            raise TrialInputError(f"inverse-dynamics moments: {error}") from None
    return np.column_stack(columns)


#: frames posed beyond the padded window on each side (room for the splines' ends)
ANALYSIS_MARGIN_FRAMES = 10
#: frames per OpenSim worker: each worker first imports OpenSim and loads the model (about
#: 0.55 s), then poses about 0.8 ms per frame (Rajagopal, function-based paths); a second worker
#: paid off from about 500 frames (1161 frames: 1.45 -> 1.09 s; 451 frames: 0.83 -> 0.90 s)
FRAMES_PER_ANALYSIS_WORKER = 500


def analysis_frames(config: TrialConfig, motion_time_s: np.ndarray, moments_time_s=None):
    """(time window or None, stride) of the OpenSim muscle analysis of a motion.

    Stride: every k-th frame of a motion sampled faster than
    ``config.muscle_analysis_max_rate_hz`` (lengths and moment arms are smooth functions of
    the coordinates; splines fill in the frames between), never fewer than 10 frames posed.
    Window: only frames within the configured window, its padding and
    ``ANALYSIS_MARGIN_FRAMES`` posed frames more on each side, when the geometry is not
    low-pass filtered (filtering the whole record and filtering a part differ near the part's
    ends: by 3e-6 m in lMT at 0.5 s from them, measured on Rajagopal's walk) and the window lies
    inside the motion and the moments (otherwise the window checks report on the whole files).
    Muscles are then selected by their moment arms inside that window.
    """
    time = np.unique(np.asarray(motion_time_s, dtype=float))
    if len(time) < 2:
        return None, 1
    step_s = float(np.median(np.diff(time)))
    window = None
    filtered = any(config.filter.cutoff(s) is not None for s in ("lengths", "moment_arms"))
    if config.window_s is not None and not filtered:
        start, end = (float(w) for w in config.window_s)
        first, last = time[0], time[-1]
        if moments_time_s is not None and len(moments_time_s):
            first = max(first, float(np.min(moments_time_s)))
            last = min(last, float(np.max(moments_time_s)))
        if first <= start and end <= last:
            window = (start, end)
    stride = 1
    if config.muscle_analysis_max_rate_hz is not None:
        stride = max(1, int(np.floor(1.0 / (step_s * config.muscle_analysis_max_rate_hz) + 1e-9)))
    if window is not None:
        padding_s = config.settings.padding_samples_for(step_s) * step_s  # data samples
        margin_s = padding_s + ANALYSIS_MARGIN_FRAMES * step_s * stride  # then posed frames
        window = (max(time[0], window[0] - margin_s), min(time[-1], window[1] + margin_s))
    stride = min(stride, max(1, (_frames_in(time, window) - 1) // 9))  # at least 10 frames
    return window, stride


def _frames_in(time_s: np.ndarray, window) -> int:
    """Frames of ``time_s`` inside ``window`` (all of them for None)."""
    if window is None:
        return len(time_s)
    return int(np.count_nonzero((time_s >= window[0] - 1e-9) & (time_s <= window[1] + 1e-9)))


def _paths_may_be_evaluated_here(config: TrialConfig) -> bool:
    """Whether the trial has function-based paths that this package may evaluate itself."""
    return config.function_based_paths is not None and (
        config.function_based_paths_evaluation == "auto"
    )


def prestart_muscle_analysis(config: TrialConfig | str | Path):
    """An OpenSim worker started now for this trial's muscle analysis (a ``PrestartedWorker``
    for ``load_trial``/``solve_config``'s ``opensim_worker``), or None when the trial reads a
    MuscleAnalysis folder, its function-based paths are all polynomials (evaluated without
    OpenSim), its model file does not exist (then ``load_trial`` reports it) or it is an
    older model that reads objects from other files (OpenSim then gets a copy, inlined).
    The worker imports OpenSim and loads the model while the caller goes on; it is stopped
    unused if the muscle analysis turns out to be cached."""
    config = _as_config(config)
    if config.muscle_analysis is not None or not Path(config.model).is_file():
        return None
    from .io.muscle_analysis import opensim_gets_inlined_copy

    if opensim_gets_inlined_copy(Path(config.model)):
        return None  # the analysis hands OpenSim an inlined copy, not this file
    if _paths_may_be_evaluated_here(config):
        from .io.function_based_paths import evaluates_natively

        if evaluates_natively(config.function_based_paths):
            return None  # evaluated without OpenSim (unless the model needs it: started then)
    from .io.muscle_analysis import PrestartedWorker

    return PrestartedWorker(config.model, config.function_based_paths)


def _start_geometry(
    config: TrialConfig, model, motion, moments_time_s: np.ndarray, prestarted=None
):
    """(pending, where, frame times, posed): the muscle geometry, read at once from a
    MuscleAnalysis folder, evaluated here from a FunctionBasedPathSet of polynomials (see
    ``io.function_based_paths``), or computed by OpenSim worker processes that run while the
    caller reads the other inputs; ``model``: the ``OsimModel``, ``motion``: the motion's
    ``StorageTable``; frame times: the motion frames to spline a strided analysis onto (or
    None); posed: which frames OpenSim poses or the paths are evaluated at, and how (for the
    trial's metadata; None for a folder)."""
    motion_time_s = motion.time_s
    from .io.muscle_analysis import (
        MuscleAnalysisError,
        PendingMuscleAnalysis,
        analysis_processes,
        start_muscle_analysis,
    )

    coords = list(config.coordinates)
    if config.muscle_analysis is not None:
        from .io.muscle_analysis_folder import (
            MuscleAnalysisFolderError,
            read_muscle_analysis_folder,
        )
        from .io.storage import StorageError

        where = f"MuscleAnalysis folder {str(config.muscle_analysis)!r}"
        try:
            geometry = read_muscle_analysis_folder(
                config.muscle_analysis, coords, prefix=config.muscle_analysis_prefix
            )
        except (MuscleAnalysisFolderError, StorageError) as error:
            raise TrialInputError(str(error)) from None
        return PendingMuscleAnalysis(geometry=geometry), where, None, None

    window, stride = analysis_frames(config, motion_time_s, moments_time_s)
    needs_opensim = None
    if _paths_may_be_evaluated_here(config):
        every_frame = config.model_copy(update={"muscle_analysis_max_rate_hz": None})
        native_window, _ = analysis_frames(every_frame, motion_time_s, moments_time_s)
        native, needs_opensim = _native_geometry(config, model, motion, native_window)
        if native is not None:
            return native
    where = f"muscle analysis (OpenSim) of {str(config.motion)!r}"
    frames = -(-_frames_in(np.asarray(motion_time_s, dtype=float), window) // stride)
    processes = min(analysis_processes(), max(1, -(-frames // FRAMES_PER_ANALYSIS_WORKER)))
    try:
        pending = start_muscle_analysis(
            config.model,
            config.motion,
            coords,
            muscles=None,
            function_based_paths=config.function_based_paths,
            time_window_s=window,
            cache_dir=config.cache_dir,
            stride=stride,
            motion_in_degrees=config.motion_in_degrees,
            processes=processes,
            prestarted=prestarted,
        )
    except FileNotFoundError as error:
        raise TrialInputError(str(error)) from None
    except MuscleAnalysisError as error:
        raise _analysis_failed(error) from None
    posed = {"window_s": list(window) if window else None, "every_kth_frame": stride}
    if needs_opensim is not None:
        posed["function_based_paths_need_opensim"] = needs_opensim
    return pending, where, (motion_time_s if stride > 1 else None), posed


def _native_geometry(config: TrialConfig, model, motion, window):
    """(``_start_geometry``'s answer from the function-based paths evaluated here (every frame
    in the window), None) or (None, why they need OpenSim)."""
    from .io.function_based_paths import FunctionBasedPathsError, native_geometry
    from .io.muscle_analysis import PendingMuscleAnalysis

    try:
        geometry, reason = native_geometry(
            config.function_based_paths,
            model,
            motion,
            list(config.coordinates),
            window,
            config.motion_in_degrees,
        )
    except FunctionBasedPathsError as error:
        raise TrialInputError(str(error)) from None
    if geometry is None:
        return None, reason
    paths = str(config.function_based_paths)
    where = f"function-based paths {paths!r} along {str(config.motion)!r}"
    posed = {
        "window_s": list(window) if window else None,
        "every_kth_frame": 1,
        "evaluated": "polynomial function-based paths, without OpenSim",
    }
    return (PendingMuscleAnalysis(geometry=geometry), where, None, posed), None


def _finish_geometry(pending, where: str, frame_times_s=None) -> MuscleGeometry:
    from .io.muscle_analysis import MuscleAnalysisError

    try:
        geometry = pending.result()
    except MuscleAnalysisError as error:
        raise _analysis_failed(error) from None
    _check_finite(geometry, where)  # before the splines, which refuse NaN
    if frame_times_s is not None and len(geometry.time_s) >= 4:
        first, last = geometry.time_s[0], geometry.time_s[-1]
        frames = np.asarray(frame_times_s, dtype=float)
        frames = np.unique(frames[(frames >= first - 1e-9) & (frames <= last + 1e-9)])
        geometry = resample_geometry(geometry, np.clip(frames, first, last))
    return geometry


def _analysis_failed(error: Exception) -> TrialInputError:
    if getattr(error, "input_error", False):  # the inputs to fix, not OpenSim to avoid
        return TrialInputError(f"the OpenSim muscle analysis failed: {error}")
    return TrialInputError(
        f"the OpenSim muscle analysis failed: {error}\nAlternatively give a precomputed "
        "MuscleAnalysis folder as 'muscle_analysis' in the configuration."
    )


def _check_finite(geometry: MuscleGeometry, where: str) -> None:
    for label, values in (
        ("muscle-tendon length", geometry.lengths_m),
        ("moment arm", geometry.moment_arms_m),
    ):
        bad = ~np.isfinite(values)
        if bad.any():
            idx = np.argwhere(bad)[0]
            muscle = geometry.muscle_names[idx[1]]
            extra = f" about {geometry.coordinate_names[idx[2]]!r}" if values.ndim == 3 else ""
            raise TrialInputError(
                f"{where}: the {label} of muscle {muscle!r}{extra} is NaN or infinite at time "
                f"{geometry.time_s[idx[0]]:g} s; fix the model or the motion there, or leave the "
                "muscle out"
            )


def _window(
    config: TrialConfig, t0: float, t1: float, dt: float, ranges: str, notes: list[str]
) -> tuple[float, float]:
    if config.window_s is None:
        return t0, t1
    start, end = (float(w) for w in config.window_s)
    tol = 0.5 * dt + 1e-9
    problems = []
    if start < t0:
        if t0 - start <= tol:
            keep_note(
                notes, f"window start {start:g} s clipped to the first data sample {t0:g} s", 4
            )
            start = t0
        else:
            problems.append(f"starts at {start:g} s, before the data")
    if end > t1:
        if end - t1 <= tol:
            keep_note(
                notes, f"window end {end:g} s clipped to the last data sample {t1:g} s", 4
            )
            end = t1
        else:
            problems.append(f"ends at {end:g} s, after the data")
    if start >= t1 or end <= t0:
        problems.append("does not overlap the data")
    if problems:
        raise TrialInputError(
            f"window_s {config.window_s[0]:g} to {config.window_s[1]:g} s "
            f"{' and '.join(problems)}: "
            f"the inputs cover {t0:g} to {t1:g} s ({ranges}). Choose a window inside "
            f"{t0:g} to {t1:g} s (edges within half a sample, {0.5 * dt:.4g} s, are clipped)."
        )
    return start, end


def load_trial(
    config: TrialConfig | dict | str | Path, meanwhile=None, opensim_worker=None
) -> Trial:
    """Build the :class:`Trial` described by a configuration (a dict of its fields, or a
    .toml/.json file).

    ``meanwhile``: an optional callable run while the OpenSim muscle analysis runs, after the
    other inputs are read (``solve_config`` imports the solver there).
    ``opensim_worker``: a worker from ``prestart_muscle_analysis(config)``, used for the
    muscle analysis (stopped if not needed).
    """
    try:
        return _load_trial(_as_config(config), meanwhile, opensim_worker)
    finally:
        if opensim_worker is not None:
            opensim_worker.discard()  # not taken: a folder, a cached result or an error


def _load_trial(config: TrialConfig, meanwhile, opensim_worker) -> Trial:
    model = _read_model(config.model)
    coords = list(config.coordinates)
    unknown = [c for c in coords if c not in model.coordinates]
    if unknown:
        raise TrialInputError(
            f"model file {str(config.model)!r} has no coordinate(s) "
            + ", ".join(f"{c!r}{_close(c, model.coordinates)}" for c in unknown)
            + (
                f". Its coordinates are: {', '.join(model.coordinates)}."
                if model.coordinates
                else ". No coordinate was found in its joints (JointSet, or the bodies' joints "
                "in an OpenSim 3 model); check that the model file is complete, e.g. re-save "
                "it from OpenSim."
            )
        )
    if config.muscles is not None:
        disabled = [m for m in config.muscles if m in model.disabled_muscles]
        if disabled:
            one = len(disabled) == 1
            raise TrialInputError(
                f"model file {str(config.model)!r}: {'muscle' if one else 'muscles'} "
                f"{', '.join(map(repr, disabled))} {'is' if one else 'are'} disabled there "
                f"(appliesForce false or isDisabled true); enable {'it' if one else 'them'} in "
                f"the model, or leave {'it' if one else 'them'} out of 'muscles'"
            )
        missing = [m for m in config.muscles if m not in model.muscle_names]
        if missing:
            raise TrialInputError(
                f"model file {str(config.model)!r} has no enabled muscle(s) "
                + ", ".join(f"{m!r}{_close(m, model.muscle_names)}" for m in missing)
                + f". Its muscles are: {', '.join(model.muscle_names)}."
            )

    notes: list[str] = []  # said as they come (``_note``), kept in the trial's metadata
    motion = _read_table(config.motion, "motion (inverse kinematics)", "motion",
                         repeated_time_stamps=config.repeated_time_stamps, notes=notes)
    try:
        absent = [c for c in coords if not motion.has_column(c)]
    except DuplicateColumnError as error:
        raise TrialInputError(f"motion (inverse kinematics): {error}") from None
    if absent:
        swapped = (" They are the columns of an inverse-dynamics file: check 'motion' and "
                   "'moments' in the configuration."
                   if all(f"{c}_moment" in motion.labels for c in absent) else "")
        raise TrialInputError(
            f"motion file {str(config.motion)!r} has no column for coordinate(s) "
            + ", ".join(f"{c!r}{_close(c, motion.short_labels)}" for c in absent)
            + f". Its columns are: {', '.join(motion.labels)}.{swapped}"
        )
    check_motion_units(config, model, motion, notes)
    check_posed_coordinates(config, model, motion, notes)
    note_disabled_muscles(config, model, notes)
    check_time_gaps(motion, "motion", config.motion, config.window_s, notes, config.settings)
    # the OpenSim muscle analysis (if any) runs while the other inputs are read and filtered
    # NaN only matters in the moments used (an unused coordinate's column may hold NaN)
    id_table = _read_table(
        config.moments,
        "inverse-dynamics moments",
        "moments",
        nan_checked_columns=[f"{c}_moment" for c in coords],
        repeated_time_stamps=config.repeated_time_stamps,
        notes=notes,
    )
    check_time_gaps(id_table, "inverse-dynamics", config.moments, config.window_s, notes,
                    config.settings)
    note_time_offset(motion, id_table, config, notes)
    pending, where, frame_times, posed = _start_geometry(
        config, model, motion, id_table.time_s, opensim_worker
    )
    try:
        moments = _moment_columns(id_table, coords, config.moments)
        moments = lowpass(
            id_table.time_s,
            moments,
            config.filter.cutoff("moments"),
            config.filter.order,
            what="inverse-dynamics moments",
            source=f"moments file {str(config.moments)!r}",
            setting=config.filter.cutoff_setting("moments"),
        )
        if meanwhile is not None:
            meanwhile()

        geometry = _finish_geometry(pending, where, frame_times)
    except BaseException:
        pending.cancel()
        raise
    _check_finite(geometry, where)
    if len(geometry.time_s) < 4 or np.any(np.diff(geometry.time_s) <= 0):
        raise TrialInputError(f"{where}: the time stamps must be at least 4 and increasing")

    spans = spanned_coordinates(geometry, config.moment_arm_threshold_m)
    in_model = [m for m in geometry.muscle_names if m in model.muscle_names]
    if config.muscles is not None:
        not_there = [m for m in config.muscles if m not in geometry.muscle_names]
        if not_there:
            raise TrialInputError(
                f"{where} has no lengths and moment arms for muscle(s) {not_there}; rerun the "
                "muscle analysis with these muscles, or leave them out"
            )
        idle = [m for m in config.muscles if not spans[m]]
        if idle:
            peak = np.abs(geometry.moment_arms_m).max(axis=0)
            details = ", ".join(
                f"{m!r} (largest |moment arm| {peak[geometry.muscle_names.index(m)].max():.2g} m)"
                for m in idle
            )
            raise TrialInputError(
                f"muscle(s) {details} span none of the chosen coordinates "
                f"{', '.join(coords)} (|moment arm| never above "
                f"{config.moment_arm_threshold_m:g} m); remove them from 'muscles', or add the "
                "coordinates they span"
            )
        selected = list(config.muscles)
    else:
        selected = [m for m in in_model if spans[m]]
        if not selected:
            raise TrialInputError(
                f"no muscle of model {str(config.model)!r} spans the coordinates "
                f"{', '.join(coords)} in {where} (|moment arm| above "
                f"{config.moment_arm_threshold_m:g} m); check the coordinates"
            )
    geometry = geometry.select(muscle_names=selected)
    check_every_coordinate_crossed(
        geometry, coords, config.moment_arm_threshold_m, where, config.muscles is not None
    )
    if config.muscle_analysis is None:
        note_coordinates_not_in_the_motion(config, model, motion, selected, notes)

    order = config.filter.order
    geometry = filter_geometry(
        geometry,
        config.filter.cutoff("lengths"),
        config.filter.cutoff("moment_arms"),
        order,
        source=where,
        settings={s: config.filter.cutoff_setting(s) for s in ("lengths", "moment_arms")},
    )

    # Common times: the geometry's samples inside the moments' time range, give or take a
    # rounding of the time stamps (OpenSim writes 2.4999985 for 2.5 s)
    g_time, m_time = geometry.time_s, id_table.time_s
    step = float(np.median(np.diff(g_time))) if len(g_time) > 1 else 0.0
    tol = max(1e-5, 1e-2 * step)
    inside = (g_time >= m_time[0] - tol) & (g_time <= m_time[-1] + tol)
    ranges = (
        f"muscle geometry from {where}: {g_time[0]:g} to {g_time[-1]:g} s; moments in "
        f"{str(config.moments)!r}: {m_time[0]:g} to {m_time[-1]:g} s"
    )
    if inside.sum() < 4:
        raise TrialInputError(
            f"the muscle geometry and the moments barely overlap in time "
            f"({ranges}); use files of the same trial"
        )
    time = g_time[inside]
    geometry = resample_geometry(geometry, time)
    moments = resample(
        m_time, moments, np.clip(time, m_time[0], m_time[-1]), what="inverse-dynamics moments"
    )

    dt = float(np.median(np.diff(time)))
    window = _window(config, float(time[0]), float(time[-1]), dt, ranges, notes)

    by_name = {m.name: m for m in model.muscles}
    chosen = [by_name[m] for m in selected]
    if config.tendon_stiffness_from_model:
        chosen = tendon_stiffness_from_model(config, model, chosen, notes)
    muscles = apply_overrides(chosen, config.overrides, known_names=model.muscle_names)
    for message in unused_override_notes(config.overrides, selected, model.muscle_names):
        keep_note(notes, message)
    metadata = {
        "model": str(config.model),
        "motion": str(config.motion),
        "moments": str(config.moments),
        "geometry_source": where,
        "selected_muscles": list(selected),
        "filter_hz": {s: config.filter.cutoff(s) for s in ("lengths", "moment_arms", "moments")},
        "filter_order": order,
        "window_requested_s": list(config.window_s) if config.window_s else None,
        "muscle_analysis_posed": posed,
        "notes": notes,
        # what the model says and the solve may not use (noted by ``solve_config``)
        "model_tendon_strains": {
            m: model.tendon_strain_at_one_norm_force[m]
            for m in selected
            if m in model.tendon_strain_at_one_norm_force
        },
        "model_activation_time_constants_s": {
            m: model.activation_time_constants_s[m]
            for m in selected
            if m in model.activation_time_constants_s
        },
        "model_rigid_tendon_muscles": [m for m in selected if m in model.rigid_tendon_muscles],
    }
    try:
        return Trial(tuple(muscles), geometry, moments, window, config.trial_name, metadata)
    except ValueError as error:
        raise TrialInputError(str(error)) from None


def fiber_length_warnings(trial: Trial, settings) -> list[str]:
    """Muscles whose fiber-length and tendon-force bounds cannot both hold within the (padded)
    window, one message each (``transcription.bounds.fiber_bound_conflicts``, at the data
    samples): with a compliant tendon such a problem is infeasible. Empty for rigid tendons,
    which have no fiber-length bounds."""
    from .problem.formulation import Formulation
    from .problem.trial import TrialInputs
    from .transcription.bounds import fiber_bound_conflicts
    from .transcription.nlp import curves_for, muscle_parameters_for

    if not Formulation(settings.formulation).has_contraction_state:
        return []
    padding = settings.padding_samples_for(trial.sample_interval_s)
    (start, end), _, _ = trial.padded_window_s(padding)
    inside = (trial.time_s >= start - 1e-9) & (trial.time_s <= end + 1e-9)
    geometry = trial.geometry
    inputs = TrialInputs(
        time_s=trial.time_s[inside],
        lengths_m=geometry.lengths_m[inside],
        velocities_m_per_s=np.zeros_like(geometry.lengths_m[inside]),
        moment_arms_m=geometry.moment_arms_m[inside],
        moments_Nm=np.asarray(trial.moments_Nm, dtype=float)[inside],
    )
    curves = curves_for(settings)
    params = muscle_parameters_for(trial, settings, curves)
    return fiber_bound_conflicts(settings, trial, params, curves, inputs)


def check_output_folder(folder: Path, overwrite: bool, config: TrialConfig) -> None:
    """Before the solve (and again before writing): an existing output folder is an error,
    unless ``overwrite`` and it may be replaced (``check_replaceable``: a results folder
    holding none of the trial's inputs, nor its configuration file unless that is the folder's
    own config.json); and the OpenSim muscle-analysis cache must not be inside it."""
    from .io.muscle_analysis import default_cache_dir
    from .io.solution_files import check_creatable, check_replaceable, holds

    if config.muscle_analysis is None:  # OpenSim may analyse, and cache, the muscle paths
        cache = Path(config.cache_dir) if config.cache_dir is not None else default_cache_dir()
        if holds(folder, cache):
            raise TrialInputError(
                f"the muscle-analysis cache folder {str(cache)!r} is inside the output folder "
                f"{str(folder)!r}; set 'cache_dir' (or MRS_CACHE_DIR) to a folder apart from "
                "the results, or choose another output folder"
            )
    if not folder.exists():
        try:
            check_creatable(folder, "the output folder")
        except ValueError as error:
            raise TrialInputError(f"{error}; choose another output folder") from None
        return
    keep = list(config.input_paths().values())
    source = config.source_file
    if source is not None and source != Path(os.path.abspath(folder / CONFIG_FILE)):
        keep.append(source)  # (a results folder's own config.json is rewritten with it)
    try:
        check_replaceable(folder, keep)
    except FileExistsError as error:
        if overwrite:
            raise TrialInputError(str(error)) from None
        raise TrialInputError(
            f"output folder {str(folder)!r} already exists, and --overwrite (overwrite=True) "
            f"would not replace it: {error}"
        ) from None
    if not overwrite:
        raise TrialInputError(
            f"output folder {str(folder)!r} already exists; nothing was overwritten. Choose "
            "another output folder (--output, or output=...) or pass --overwrite "
            "(overwrite=True) to replace it."
        )


def _check_moved_results_config(config: TrialConfig, folder: Path) -> None:
    """A results folder's config.json records its output folder; rerun from a copy of that
    folder (an archive), it would replace the results at the recorded place, not its own."""
    from .io.solution_files import SUMMARY, holds

    source = config.source_file
    if source is None or source.name != CONFIG_FILE or not (source.parent / SUMMARY).is_file():
        return
    if folder.exists() and not (holds(folder, source.parent) and holds(source.parent, folder)):
        raise TrialInputError(
            f"{str(source)!r} is the configuration of the results in {str(source.parent)!r}, "
            f"but it names {str(folder)!r} as its output, which --overwrite would replace; "
            "nothing was overwritten. Say which folder to write with --output."
        )


def _import_solver() -> None:
    import muscle_redundancy.solving.solve  # noqa: F401  (CasADi and the transcription, 0.2 s)
    import muscle_redundancy.solving.static_optimization  # noqa: F401


def solve_config(
    config,
    output=None,
    overwrite: bool = False,
    report: bool = False,
    static_optimization: bool = False,
    opensim_worker=None,
):
    """Load, solve (without raising on non-convergence) and write the results folder.

    The folder gets the solution files, ``config.json`` (the effective configuration, absolute
    paths) and, if IPOPT did not converge, ``NOT_CONVERGED.txt``. Returns the Solution; check
    ``solution.converged`` (the caller decides the exit code). An existing output folder is an
    error (checked before solving) unless ``overwrite``. ``static_optimization``: solve the
    rigid-tendon static optimization instead (every data sample of the window), the paper's
    comparison, written in the same format. ``opensim_worker``: see ``load_trial``.
    """
    try:
        config = _as_config(config)
        folder = Path(output) if output is not None else config.output_folder()
        if output is None and overwrite:
            _check_moved_results_config(config, folder)
        check_output_folder(folder, overwrite, config)
        # the solver loads while OpenSim runs
        trial = load_trial(config, meanwhile=_import_solver, opensim_worker=opensim_worker)
    finally:
        if opensim_worker is not None:
            opensim_worker.discard()  # stopped if unused (no-op once the analysis took it)
    from .solving.solve import solve
    from .solving.static_optimization import static_optimization_solution

    kept = trial.metadata.setdefault("notes", [])
    for note in model_parameter_notes(trial, config.settings, static_optimization):
        keep_note(kept, note)
    conflicts = [] if static_optimization else fiber_length_warnings(trial, config.settings)
    if conflicts:
        raise TrialInputError(
            f"{config.trial_name}: the fiber-length and tendon-force bounds cannot both hold, so "
            "the problem is infeasible (every formulation with a compliant tendon keeps both): "
            + "; ".join(conflicts)
        )
    beyond = [] if static_optimization else moments_beyond_any_reach(trial, config.settings)
    if beyond:
        raise TrialInputError(
            f"{config.trial_name}: the problem is infeasible: " + "; ".join(beyond)
            + f". Check the moments file {trial.metadata.get('moments')!r} (its units must be "
            "N m, not N mm; spikes), or raise settings.reserve_control_limit"
        )
    from .transcription.bounds import InfeasibleBoundsError

    # the solution's notes are said as warnings (SolutionNote) and kept on it
    if static_optimization:
        solution = static_optimization_solution(trial, config.settings)
    else:
        try:
            solution = solve(trial, config.settings, raise_on_failure=False)
        except InfeasibleBoundsError as error:  # found at the mesh's nodes only
            raise TrialInputError(f"{config.trial_name}: {error}") from None
    check_output_folder(folder, overwrite, config)
    solution.write(folder, overwrite=overwrite)
    effective = config.with_changes({"output": str(folder.resolve())})
    (folder / CONFIG_FILE).write_text(effective.to_json() + "\n", encoding="utf-8")
    if not solution.converged:
        (folder / NOT_CONVERGED_FILE).write_text(
            f"NOT CONVERGED: IPOPT status {solution.status!r} after {solution.iterations} "
            "iterations.\nThe files in this folder are the solver's last iterate, for diagnosis; "
            "they are not a solution.\n",
            encoding="utf-8",
        )
    if report:
        from .report import report_command

        report_command(folder)  # report.pdf and report_png/ in the results folder
    solution.info["output_folder"] = str(folder)
    return solution
