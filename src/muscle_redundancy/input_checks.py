"""Checks and notes on a trial's inputs, beside ``workflow.load_trial``.

Errors (``TrialInputError``): a coordinate that no selected muscle crosses, a motion whose units
contradict its angles, a model tendon strain that defines no stiffness, a gap in a file's time
stamps inside the window. Notes (a ``UserWarning``
said at once and kept in the trial's metadata, summary.json's ``input_notes``): a
``motion_in_degrees`` that overrides the file's line, radians read as degrees, a free
coordinate missing from the motion, and what the model says of its muscles that the solve does
not use (tendon strains, activation time constants: ``model_parameter_notes``, made by
``workflow.solve_config``, which knows what the solve uses).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .io.config import TrialConfig
from .io.opensim_worker import (
    ONE_TURN_RAD,
    degrees_said_radians,
    degrees_without_declaration,
    largest_magnitude,
)
from .io.preprocessing import TrialInputError
from .io.storage import ColumnNotFoundError, DuplicateColumnError
from .problem.model_notes import (  # noqa: F401  (model_parameter_notes: its home before)
    TENDON_STIFFNESS_NOTE_FRACTION,
    _grouped,
    _some,
    _usable_strain,
    model_parameter_notes,
)
from .problem.muscle_geometry import MuscleGeometry
from .problem.trial import Trial


def keep_note(notes: list[str], message: str, stacklevel: int = 3) -> None:
    """Say a note on the inputs now (a ``UserWarning``, shown by the CLI as ``note:``) and
    keep it with the trial (``trial.metadata['notes']``, summary.json's ``input_notes``)."""
    if message not in notes:
        notes.append(message)
    warnings.warn(message, UserWarning, stacklevel=stacklevel)


def check_motion_units(config: TrialConfig, model, motion, notes: list[str]) -> None:
    """A ``motion_in_degrees`` that contradicts the file's inDegrees line wins, with a note
    (a file whose line is wrong), unless it says radians of angles that go far beyond a turn
    in a file that says degrees. Without that setting, a file that says radians (or has no
    inDegrees line, read as radians) whose angles go far beyond a turn is an error (degrees
    read as radians give wrong lengths and moment arms silently). Checked where the motion
    poses the model (no MuscleAnalysis folder), before OpenSim starts."""
    header = "inDegrees=yes" if motion.in_degrees else "inDegrees=no"
    said = config.motion_in_degrees
    contradicts = (
        said is not None and motion.in_degrees_declared and bool(said) != motion.in_degrees
    )
    where = repr(str(config.motion))
    overriding = (
        f"motion file {where} says {header}, but the configuration's motion_in_degrees = "
        f"{str(said).lower()} overrides it: its angles are read as "
        f"{'degrees' if said else 'radians'}"
    )
    poses = config.muscle_analysis is None
    reads_degrees = said if said is not None else motion.in_degrees
    if poses and reads_degrees:
        peak, name = _largest_angle(model, motion)
        if name is not None and peak < ONE_TURN_RAD:
            # radians read as degrees: a walk of a few degrees at most (no error: a quiet
            # stance may truly stay within a few degrees)
            keep_note(
                notes,
                f"motion file {where} is read as degrees ("
                + (header if said is None else "motion_in_degrees = true")
                + f"), but no rotational coordinate goes beyond {peak:.2f} degrees (the "
                f"largest: {name!r}): that looks like radians. If it is, set "
                "motion_in_degrees = false in the configuration (or correct the file's header)",
            )
    if said or (said is not None and not contradicts) or not poses:
        if contradicts:
            keep_note(notes, overriding)
        return
    if said is None and motion.in_degrees:
        return
    peak, name = _largest_angle(model, motion)
    if peak <= ONE_TURN_RAD:
        if contradicts:
            keep_note(notes, overriding)
        return
    if contradicts:
        raise TrialInputError(
            f"motion file {where} says {header}, and its rotational coordinate {name!r} "
            f"reaches {peak:.1f}, but the configuration's motion_in_degrees = false reads "
            "them as radians: remove motion_in_degrees from the configuration"
        )
    refusal = degrees_said_radians if motion.in_degrees_declared else degrees_without_declaration
    raise TrialInputError(refusal(where, name, peak))


def _largest_angle(model, motion) -> tuple[float, str | None]:
    """(the largest |value|, its coordinate) among the motion's columns of the model's free
    rotational coordinates (those that pose the model)."""
    largest, which = 0.0, None
    for name, info in model.coordinates.items():
        if not info.is_angle or info.locked or info.has_coupler_constraint:
            continue
        try:
            column = motion.column(name)
        except (ColumnNotFoundError, DuplicateColumnError):  # not posed, or said elsewhere
            continue
        peak = largest_magnitude(column)
        if peak > largest:
            largest, which = peak, name
    return largest, which



def tendon_stiffness_from_model(config: TrialConfig, model, muscles: list, notes) -> list:
    """Each muscle with a tendon strain in the model gets the kT of that strain for the
    configuration's curve set (``TendonForceLength.stiffness_for_strain``); a strain that
    defines none (<= 0) is an input error. Noted: a model that gives no strain for these
    muscles, and a settings.tendon_stiffness left to the muscles without one."""
    from .physics.curves import CurveSet

    tendon = CurveSet.named(config.settings.curve_set).tendon
    strains = model.tendon_strain_at_one_norm_force
    bad = [m.name for m in muscles if m.name in strains and not _usable_strain(strains[m.name])]
    if bad:
        raise TrialInputError(
            f"model file {str(config.model)!r}: tendon strain at maximum isometric force "
            + ", ".join(f"{strains[n]!r} for {n!r}" for n in bad)
            + " defines no tendon stiffness (it must be positive); fix the model, give kT in "
            "[overrides], or set tendon_stiffness_from_model = false"
        )
    given = [m for m in muscles if m.name in strains]
    where = f"model file {str(config.model)!r}"
    if not given:
        keep_note(
            notes,
            f"tendon_stiffness_from_model: {where} gives no tendon strain for the selected "
            "muscles; every tendon keeps the curve set's kT"
            + (" or settings.tendon_stiffness" if config.settings.tendon_stiffness else ""),
            4,
        )
        return muscles
    if config.settings.tendon_stiffness is not None:
        keep_note(
            notes,
            f"tendon_stiffness_from_model: {len(given)} selected muscle(s) take the kT of their "
            f"strain in {where}; settings.tendon_stiffness ({config.settings.tendon_stiffness:g})"
            " applies only to the others",
            4,
        )
    return [
        m.with_changes(tendon_stiffness=tendon.stiffness_for_strain(strains[m.name]))
        if m.name in strains
        else m
        for m in muscles
    ]


def note_coordinates_not_in_the_motion(
    config: TrialConfig, model, motion, selected, notes: list[str]
) -> None:
    """A note on the model's free coordinates (unlocked, not following a coupler) that the
    motion has no column for: OpenSim, and the function-based paths here, hold them at their
    default values, so a muscle crossing one gets the lengths and moment arms of that pose
    (an IK file of a trimmed model). With function-based paths, only the coordinates their
    selected muscles' polynomials use, naming the muscles; otherwise every such coordinate."""
    from .io.opensim_worker import coordinate_name_of_label

    columns = {coordinate_name_of_label(label) for label in motion.labels}
    absent = [
        name
        for name, info in model.coordinates.items()
        if not (info.locked or info.has_coupler_constraint)
        and info.motion_type in ("rotational", "translational")
        and name not in columns
    ]
    if not absent:
        return
    crossing: dict[str, list[str]] = {}
    known_paths = False
    if config.function_based_paths is not None:
        from .io.function_based_paths import FunctionBasedPathsError, read_function_based_paths

        try:
            found = read_function_based_paths(config.function_based_paths)
        except (FunctionBasedPathsError, OSError):
            found = None
        if found is not None and all(m in found.paths for m in selected):
            known_paths = True
            for muscle in selected:
                for name in found.paths[muscle].coordinates:
                    if name in absent:
                        crossing.setdefault(name, []).append(muscle)
    if known_paths and not crossing:
        return  # the paths of the selected muscles use none of them (the 3D walk's mtp)

    def default(name):
        info = model.coordinates[name]
        unit = "rad" if info.is_angle else "m"
        return f"{name} (default {info.default_value:g} {unit}"
    if crossing:
        listed = "; ".join(
            f"{default(name)}, used by {_some(muscles)})" for name, muscles in crossing.items()
        )
        what = "the paths of these muscles take them at that pose"
    else:
        listed = "; ".join(default(name) + ")" for name in absent)
        what = "a selected muscle crossing one gets the lengths and moment arms of that pose"
    keep_note(
        notes,
        f"motion file {str(config.motion)!r} has no column for the model's free "
        f"coordinate(s) {listed}: they are held at their default values, and {what}. Add "
        "the coordinate(s) to the motion (or lock them in the model, if that pose is meant)",
        4,
    )


def check_every_coordinate_crossed(
    geometry: MuscleGeometry, coords: list[str], threshold_m: float, where: str, chosen: bool
) -> None:
    """A chosen coordinate that no selected muscle crosses would have its whole moment
    carried by its reserve, and the solve would look like a success: refused."""
    arms = np.abs(geometry.moment_arms_m)  # (time, muscle, coordinate)
    crossed = (arms > threshold_m).any(axis=(0, 1))
    names = geometry.coordinate_names
    uncrossed = [c for c, ok in zip(names, crossed, strict=True) if not ok and c in coords]
    if uncrossed:
        one = len(uncrossed) == 1
        remedy = (
            f", or add muscles that cross {'it' if one else 'them'} to 'muscles'"
            if chosen
            else ""  # every muscle crossing a chosen coordinate was selected already
        )
        raise TrialInputError(
            f"{'no selected muscle' if chosen else 'no muscle of the model'} crosses "
            f"{'coordinate' if one else 'coordinates'} "
            f"{', '.join(map(repr, uncrossed))} in {where} (|moment arm| never above "
            f"{threshold_m:g} m): {'its' if one else 'their'} whole moment would go to the "
            f"reserve torque. Leave {'it' if one else 'them'} out of 'coordinates'{remedy}"
        )


#: a time step this many times the file's median step is a gap in the data (two samples or
#: more missing); one this many times the median and at least GAP_REFUSED_S long is refused
GAP_NOTED_STEPS = 2.5
GAP_REFUSED_STEPS = 5.0
GAP_REFUSED_S = 0.05


#: a file is sampled evenly (its long steps missing frames) when this share of its steps lies
#: within half a median step of the median (rounded time stamps, 0.0017 and 0.0016 s, are
#: even); a variable-step output (a forward simulation's states, 1 to 60 ms) is not judged
EVEN_SAMPLING_SHARE = 0.8


def check_time_gaps(table, what: str, path, window_s, notes: list[str],
                    settings=None) -> None:
    """Missing frames inside the part of an evenly sampled file the solve uses (the window,
    with the padding ``settings`` give at this file's sampling
    (``Settings.padding_samples_for``) and at least 0.1 s or ten samples each side): the
    splines would bridge
    them without a word (a quarter of a stride missing from an inverse-dynamics file moved the
    ankle moment by 25 N m and activations by 0.2). A gap of at least GAP_REFUSED_STEPS median
    steps and GAP_REFUSED_S is an input error; a shorter one (GAP_NOTED_STEPS steps or more) a
    note. A file whose steps vary (fewer than EVEN_SAMPLING_SHARE of them near the median) is
    not judged: its long steps are its own."""
    time = np.asarray(table.time_s, dtype=float)
    if len(time) < 3:
        return
    steps = np.diff(time)
    median = float(np.median(steps))
    if median <= 0:
        return
    if np.mean(np.abs(steps - median) <= 0.5 * median) < EVEN_SAMPLING_SHARE:
        return
    padding_s = settings.padding_samples_for(median) * median if settings is not None else 0.0
    margin = max(0.1, 10 * median, padding_s + 2 * median)
    start, end = (time[0], time[-1]) if window_s is None else window_s
    used = (time[1:] >= start - margin) & (time[:-1] <= end + margin)
    gaps = np.flatnonzero(used & (steps > GAP_NOTED_STEPS * median))
    if not gaps.size:
        return

    def described(k: int) -> str:
        missing = max(1, int(np.floor(steps[k] / median + 0.5)) - 1)
        return (f"{time[k]:g} to {time[k + 1]:g} s ({steps[k] * 1e3:.0f} ms, about {missing} "
                f"sample{'s' if missing > 1 else ''} missing)")

    where = f"{what} file {str(path)!r} (sampled every {median * 1e3:.3g} ms)"
    listed = ", ".join(described(k) for k in gaps[:3])
    more = f" and {gaps.size - 3} more" if gaps.size > 3 else ""
    refused = [k for k in gaps
               if steps[k] >= GAP_REFUSED_STEPS * median and steps[k] >= GAP_REFUSED_S]
    if refused:
        raise TrialInputError(
            f"{where} has a gap in its time stamps: {described(refused[0])}"
            + (f"; all gaps: {listed}{more}" if gaps.size > 1 else "")
            + ". The solve would bridge it with a spline. Compute the missing frames again "
            "(inverse kinematics or dynamics over the whole range), or choose a window_s that "
            "avoids the gap."
        )
    keep_note(notes, f"{where} has missing frames, bridged by the spline: {listed}{more}")


#: a clamped coordinate is noted when the motion passes its range by more than this (a
#: filtered IK may overshoot a limit by a hundredth of a degree)
CLAMP_TOLERANCE_RAD = math.radians(0.05)
CLAMP_TOLERANCE_M = 1e-4
#: the motion is checked within the window, its padding and this much more on each side
CLAMP_MARGIN_S = 0.25


def check_posed_coordinates(config: TrialConfig, model, motion, notes: list[str]) -> None:
    """Where OpenSim poses the model (no MuscleAnalysis folder, no function-based paths),
    before it starts: a chosen coordinate the model locks is an input error (OpenSim cannot
    move it; it failed inside the muscle analysis), and a clamped coordinate whose motion
    leaves its range is noted (OpenSim holds it at the limit, so the lengths and moment arms
    there are the limit's: vasti_r 0.275 m against 0.264 m unclamped, with a knee range ending
    at -29 degrees and a walk reaching -69)."""
    if config.muscle_analysis is not None:
        return
    if config.function_based_paths is not None and config.function_based_paths_evaluation == "auto":
        from .io.function_based_paths import evaluates_natively

        if evaluates_natively(config.function_based_paths):  # polynomials: no OpenSim
            return
    where = repr(str(config.model))
    locked = [c for c in config.coordinates if model.coordinates[c].locked]
    if locked:
        raise TrialInputError(
            f"model file {where} locks coordinate(s) {', '.join(map(repr, locked))} "
            "(<locked>true</locked>), so OpenSim cannot pose them from the motion: unlock them "
            "in the model, or leave them out of 'coordinates'"
        )
    said = config.motion_in_degrees
    in_degrees = said if said is not None else motion.in_degrees
    time = np.asarray(motion.time_s, dtype=float)
    used = np.ones(len(time), dtype=bool)
    if config.window_s is not None and len(time) > 1:
        # the part OpenSim poses: the window, its padding and a margin
        step = float(np.median(np.diff(time)))
        margin = CLAMP_MARGIN_S + config.settings.padding_samples_for(step) * step
        used = (time >= config.window_s[0] - margin) & (time <= config.window_s[1] + margin)
    for name, info in model.coordinates.items():
        if not info.clamped or info.range is None or info.locked or info.has_coupler_constraint:
            continue
        try:
            values = np.asarray(motion.column(name), dtype=float)[used]
        except (ColumnNotFoundError, DuplicateColumnError):
            continue
        if info.is_angle and in_degrees:
            values = np.radians(values)
        low, high = info.range
        tolerance = CLAMP_TOLERANCE_RAD if info.is_angle else CLAMP_TOLERANCE_M
        outside = (values < low - tolerance) | (values > high + tolerance)
        if not outside.any():
            continue
        times = time[used][outside]

        def shown(value: float, angle: bool = info.is_angle) -> str:
            return f"{math.degrees(value):.1f} degrees" if angle else f"{value:.4g} m"

        passed = []
        if values.min() < low - tolerance:
            passed.append(f"reaches {shown(values.min())}, {shown(low - values.min())} below "
                          "the lower limit")
        if values.max() > high + tolerance:
            passed.append(f"reaches {shown(values.max())}, {shown(values.max() - high)} above "
                          "the upper limit")
        keep_note(
            notes,
            f"model file {where} clamps coordinate {name!r} to {shown(low)} to {shown(high)}, "
            f"but the motion {' and '.join(passed)} (from {times[0]:g} to {times[-1]:g} s): "
            "OpenSim holds it at the limit there, so the muscle lengths and moment arms are "
            "those of the limit. If the motion is right, unclamp it in the model "
            "(<clamped>false</clamped>) or widen its range",
        )


def moments_beyond_any_reach(trial: Trial, settings) -> list[str]:
    """Where an inverse-dynamics moment is beyond what the muscles can give at their greatest
    tendon force (``tendon_force_bounds.upper`` x FM0, held by every compliant formulation)
    plus the reserve at its limit, at a data sample the solve uses: such a problem is
    infeasible whatever the solver does (moments in N mm ran 2000 iterations). One message per
    coordinate, its worst sample. Compliant tendons only: a rigid tendon's force has no such
    bound, and its static optimization says where it fails."""
    if settings.formulation == "rigid":
        return []
    dt = trial.sample_interval_s
    (start, end), _, _ = trial.padded_window_s(settings.padding_samples_for(dt))
    time = trial.time_s
    used = (time >= start - 1e-9) & (time <= end + 1e-9)
    arms = trial.geometry.moment_arms_m[used]  # (n, M, K)
    fm0 = np.array([m.max_isometric_force_N for m in trial.muscles])
    most_force = settings.tendon_force_bounds.upper * fm0[None, :, None]
    reserve = settings.reserve_scale_Nm * settings.reserve_control_limit
    most = (np.clip(arms, 0, None) * most_force).sum(axis=1) + reserve
    least = (np.clip(arms, None, 0) * most_force).sum(axis=1) - reserve
    moments = trial.moments_Nm[used]
    messages = []
    for k, name in enumerate(trial.coordinate_names):
        beyond = np.maximum(moments[:, k] - most[:, k], least[:, k] - moments[:, k])
        i = int(np.argmax(beyond))
        if beyond[i] > 0:
            reach = most[i, k] if moments[i, k] > 0 else least[i, k]
            messages.append(
                f"the moment of {name!r} is {moments[i, k]:.4g} N m at {time[used][i]:g} s, "
                f"beyond the {reach:.4g} N m its muscles give at their greatest tendon force "
                f"({settings.tendon_force_bounds.upper:g} x FM0, "
                f"settings.tendon_force_bounds.upper) with the reserve at its limit "
                f"({reserve:g} N m)"
            )
    return messages


def note_time_offset(motion, moments, config: TrialConfig, notes: list[str]) -> None:
    """Motion and moments sampled at the same rate whose time stamps are offset by a fraction
    of a sample (more than a tenth): files of two trials, or one shifted (an ID file shifted by
    30 ms against its IK solved without a word). The moments are interpolated onto the
    motion's times either way; this only says so."""
    t_motion, t_moments = np.asarray(motion.time_s), np.asarray(moments.time_s)
    if len(t_motion) < 2 or len(t_moments) < 2:
        return
    step = float(np.median(np.diff(t_motion)))
    if step <= 0 or abs(float(np.median(np.diff(t_moments))) - step) > 0.01 * step:
        return  # different rates: nothing to tell from the grids
    offset = float(t_moments[0] - t_motion[0])
    fraction = (offset / step) % 1.0
    if min(fraction, 1.0 - fraction) > 0.1:
        keep_note(
            notes,
            f"the time stamps of the moments file {str(config.moments)!r} are offset from the "
            f"motion file's by {offset * 1e3:.3g} ms, not a whole number of their "
            f"{step * 1e3:.3g} ms samples: are they of the same trial? The moments are "
            "interpolated onto the motion's times",
        )


def note_disabled_muscles(config: TrialConfig, model, notes: list[str]) -> None:
    """With the muscles selected automatically, the model's disabled muscles (appliesForce
    false, isDisabled true) are left out without a word: a soleus disabled in the model left
    its ankle to the reserve (19.6 N m). Noted, naming those of the chosen coordinates' side
    (all of them when the coordinates are of both sides or of none)."""
    if config.muscles is not None or not model.disabled_muscles:
        return
    sides = {c[-2:] for c in config.coordinates if c.endswith(("_r", "_l"))}
    other = {"_r": "_l", "_l": "_r"}
    shown = [m for m in model.disabled_muscles
             if len(sides) != 1 or not m.endswith(other[next(iter(sides))])]
    if shown:
        keep_note(
            notes,
            f"model file {str(config.model)!r} disables {_some(shown)} (appliesForce false or "
            "isDisabled true): left out of the muscles selected for the chosen coordinates; "
            "enable them in the model to use them",
        )
