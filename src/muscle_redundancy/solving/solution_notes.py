"""Notes a solution carries about itself, said after a solve and kept with it
(``info['solution_notes']``, summary.json): the ends of the window padded too little, reserves
that carry a notable share of a moment, muscles active only to cancel a negative passive
force, a solve again without IPOPT's corrector; and, with them, the trial's notes on its inputs
(``info['input_notes']``). ``annotate`` puts them on a solution and ``noted`` also says each
as a warning (``SolutionNote`` for the solution's own), as ``solve``, ``prepare(...).solve()``
and the static optimization return their solutions: a Python user sees what ``mrs solve``
prints (which shows these warnings as its notes).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..problem.model_notes import model_parameter_notes
from .passive_force_cancelling import IDLE_TENDON_FORCE, cancelled_passive_force_muscles


class SolutionNote(UserWarning):
    """A note on a solution (also in ``solution.info['solution_notes']`` and summary.json)."""


def cancelled_passive_force_notes(solution, settings, found=None) -> list[str]:
    """A note on the muscles of ``cancelled_passive_force_muscles`` (given as ``found``, or
    found here); empty if there are none."""
    if found is None:
        found = cancelled_passive_force_muscles(solution, settings)
    if not found:
        return []
    listed = ", ".join(
        f"{muscle} (up to {a:.2f}, fiber {length:.2f} optimal lengths, within {t0:.3g}-{t1:.3g} s)"
        for a, muscle, length, t0, t1 in found
    )
    return [
        f"{len(found)} muscle(s) are active while their tendons carry almost no force "
        f"(F~T < {IDLE_TENDON_FORCE:g}): {listed}. Their fibers are short, where the "
        f"{settings.curve_set!r} passive force-length curve is negative (down to -0.019 FM0), "
        "and at a tendon force near zero the activation only cancels that force: it moves no "
        "joint. "
        "settings.curve_set = 'opensim' (a passive force never negative, as in the authors' "
        "later solver) or settings.ignore_passive_fiber_force = true avoids it"
    ]


#: how far the free initial / final state shapes the results (activation dynamics; the
#: default of Settings.padding_min_s)
EDGE_EFFECT_S = 0.05
#: padding shorter than this is noted: the default padding (5 samples, at least 50 ms) loses
#: up to one sample where a window edge falls between samples (40-50 ms at 100 Hz), so only a
#: padding cut short by the data's end or a lowered padding_min_s comes below it
SHORT_PADDING_S = 0.03


def _near_edges(time: np.ndarray, window, sides) -> np.ndarray:
    """Which times lie within EDGE_EFFECT_S of the window's ``sides`` ('start', 'end')."""
    near = np.zeros(len(time), dtype=bool)
    if "start" in sides:
        near |= time < window[0] + EDGE_EFFECT_S
    if "end" in sides:
        near |= time > window[1] - EDGE_EFFECT_S
    return near


def _edge_reserve(reserves, window, sides) -> str:
    """'; the largest reserve torque, X N m, lies there (away from it, Y N m)' or ''."""
    if reserves is None or getattr(reserves, "empty", True):
        return ""
    values = np.abs(reserves.to_numpy()).max(axis=1)
    near = _near_edges(reserves.index.to_numpy(), window, sides)
    if not near.any() or near.all() or values[near].max() <= values[~near].max():
        return ""
    return (f"; the largest reserve torque, {values[near].max():.3g} N m, lies there "
            f"(away from it, {values[~near].max():.3g} N m)")


def edge_notes(info: dict, padding_samples: int, reserves=None) -> list[str]:
    """Notes for the ends of the window padded by less than :data:`SHORT_PADDING_S`, where the
    free initial / final state shapes the results: the data end there, or the padding's samples
    span little time (high sampling rates; the note says how many samples pad
    :data:`EDGE_EFFECT_S`). ``padding_samples``: the samples asked for at each end
    (``Settings.padding_samples_for``); none asked for, no note. ``reserves`` (the solution's
    reserve torques, N m): where the largest lies within :data:`EDGE_EFFECT_S` of an end that
    could not be padded, the note gives the largest away from it (gait2392's data end at its
    window: 3.0 N m at the last row, 0.78 N m elsewhere)."""
    padded, window = info.get("padded_window_s"), info.get("window_s")
    added = info.get("padding_added_samples")
    if not (padded and window) or padding_samples <= 0:
        return []
    notes, unreachable, short = [], [], []
    for index, side, padding_s in (
        (0, "start", window[0] - padded[0]),
        (1, "end", padded[1] - window[1]),
    ):
        if padding_s >= SHORT_PADDING_S - 1e-9:
            continue
        samples = added[index] if added else None
        if padding_s < 1e-9 or (samples is not None and samples < padding_samples):
            unreachable.append(side)
        else:
            short.append((side, padding_s, samples or padding_samples))
    if unreachable:
        notes.append(
            f"the window could not be padded (fully) at its {' and '.join(unreachable)} (the "
            "data end there: the motion, the moments or the muscle geometry, e.g. a "
            "MuscleAnalysis folder), so results within about "
            f"{EDGE_EFFECT_S * 1000:.0f} ms of it are "
            "affected by the free initial/final state" + _edge_reserve(reserves, window,
                                                                       unreachable)
        )
    if short:
        _, padding_s, samples = min(short, key=lambda item: item[1])
        needed = math.ceil(samples * EDGE_EFFECT_S / padding_s - 1e-9)
        sides = " and ".join(side for side, _, _ in short)
        notes.append(
            f"the window is padded by only {padding_s * 1000:.3g} ms at its {sides} "
            f"(padding_samples = {padding_samples} at these data's sampling), so results within "
            f"about {EDGE_EFFECT_S * 1000:.0f} ms of it are affected by the free initial/final "
            f"state; settings.padding_samples = {needed} (or padding_min_s = {EDGE_EFFECT_S:g}) "
            f"pads {EDGE_EFFECT_S * 1000:.0f} ms"
        )
    return notes


#: a reserve torque is noted when it reaches this share of its coordinate's largest moment ...
RESERVE_SHARE_NOTED = 0.1
#: ... and at least this many N m (near an end padded by less than SHORT_PADDING_S, within
#: EDGE_EFFECT_S of it, the note says so)
RESERVE_NOTED_NM = 1.0


def large_reserve_notes(solution) -> list[str]:
    """A note per coordinate whose reserve torque carries a notable share of its moment within
    the window (at least RESERVE_SHARE_NOTED of the largest inverse-dynamics moment and
    RESERVE_NOTED_NM): the selected muscles cannot give that moment (a hip flexion crossed only
    by a weak muscle carried 55 N m in its reserve, and the solve said only "converged"). Where
    the largest lies within EDGE_EFFECT_S of an end padded by less than SHORT_PADDING_S, the
    note says so and gives the largest away from it (the free initial / final state shapes the
    edge). None for a solve that did not converge (a last iterate's reserves say nothing of the
    muscles)."""
    reserves, moments = solution.reserve_torques_Nm, solution.moments_id_Nm
    if reserves.empty or moments.empty or not getattr(solution, "converged", True):
        return []
    time = reserves.index.to_numpy()
    away = np.ones(len(time), dtype=bool)  # from an end the data left (nearly) unpadded
    info = getattr(solution, "info", None) or {}
    window, padded = info.get("window_s"), info.get("padded_window_s")
    if window and padded:
        sides = [side for side, padding_s in (("start", window[0] - padded[0]),
                                              ("end", padded[1] - window[1]))
                 if padding_s < SHORT_PADDING_S]
        away = ~_near_edges(time, window, sides)
    notes = []
    for name in reserves.columns:
        values = reserves[name].to_numpy()
        i = int(np.argmax(np.abs(values)))
        largest = float(np.abs(moments[name].to_numpy()).max()) if name in moments else 0.0
        if abs(values[i]) < max(RESERVE_NOTED_NM, RESERVE_SHARE_NOTED * largest):
            continue
        share = (f" ({abs(values[i]) / largest:.0%} of its largest moment, {largest:.3g} N m)"
                 if largest > 0 else "")
        said = (f"the reserve torque of {name!r} reaches {values[i]:.3g} N m at "
                f"{time[i]:g} s{share}")
        if not away[i]:
            inner = float(np.abs(values[away]).max()) if away.any() else 0.0
            notes.append(
                f"{said}, within {EDGE_EFFECT_S * 1e3:.0f} ms of an end of the window the data "
                "leave unpadded, where the free initial / final state shapes the results (away "
                f"from it, {inner:.3g} N m). Pad the window (a window_s inside the data), or "
                "check the muscles and the moments there"
            )
        else:
            notes.append(
                f"{said}: the selected muscles cannot give that part of the moment. Add "
                "muscles that cross it ('muscles'), check their parameters, or check the "
                "moments there"
            )
    return notes


def annotate(solution, trial, settings, static_optimization: bool = False) -> list[str]:
    """Put the notes on ``solution.info`` (``solution_notes``, ``input_notes``, the muscles
    that cancel a passive force, the trial's selected muscles, geometry source, posed frames
    and filter) and return the input notes that the trial did not hold yet (the model's
    parameters the solve does not use: ``model_parameter_notes``), which the caller says."""
    cancelling = cancelled_passive_force_muscles(solution, settings)
    info = solution.info
    info["solution_notes"] = [
        *edge_notes(info, info.get("padding_asked_samples", settings.padding_samples),
                    solution.reserve_torques_Nm),
        *large_reserve_notes(solution),
        *cancelled_passive_force_notes(solution, settings, cancelling),
        *([info["corrector_retry"]] if "corrector_retry" in info else []),
    ]
    # muscle -> its largest activation at a slack tendon (the report marks peaks)
    info["passive_force_cancelling_muscles"] = {
        muscle: float(activation) for activation, muscle, *_ in cancelling
    }
    held = list(trial.metadata.get("notes", []))
    new = [note for note in model_parameter_notes(trial, settings, static_optimization)
           if note not in held]
    info["input_notes"] = held + new
    for key in ("selected_muscles", "geometry_source", "muscle_analysis_posed", "filter_hz"):
        info[key] = trial.metadata.get(key)
    return new


def noted(solution, trial, settings, static_optimization: bool = False, stacklevel: int = 4):
    """``solution`` with its notes put on it (``annotate``) and said (``say_notes``), as
    every public solve returns it."""
    say_notes(solution, annotate(solution, trial, settings, static_optimization), stacklevel)
    return solution


def say_notes(solution, new_input_notes=(), stacklevel: int = 3) -> None:
    """Each of ``new_input_notes`` as a ``UserWarning`` (as the trial's own notes were said
    when it was loaded) and each of the solution's notes as a ``SolutionNote``."""
    for note in new_input_notes:
        warnings.warn(note, UserWarning, stacklevel=stacklevel)
    for note in solution.info.get("solution_notes", []):
        warnings.warn(note, SolutionNote, stacklevel=stacklevel)
