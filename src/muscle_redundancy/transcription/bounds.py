"""Bounds of the decision variables, node by node.

The paper bounds F~T in [0, 3] for the tendon-force formulations (F1, F3) and l~M in
[0.4, 1.6] for the fiber-length formulations (F2, F4) (method.md 1.6). So that all
formulations share one feasible set, each state is also kept inside the *other* state's
bounds. Both relations are monotone at a given muscle-tendon length (a longer tendon, i.e.
more tendon force, means a shorter fiber), so the other state's bounds become time-varying
bounds of the state itself: no extra constraints. The rigid tendon's force A a + P is kept
non-negative by a time-varying lower bound on a.
"""

from __future__ import annotations

import numpy as np

from ..physics import musculotendon as mt
from ..problem.formulation import Formulation
from ..problem.settings import Settings
from ..problem.trial import Trial, TrialInputs


def fiber_length_lower_bounds(settings: Settings, trial: Trial) -> np.ndarray:
    """Per-muscle lower bound of l~M: the setting, raised to sin(alpha0) + margin.

    Raises ValueError naming the muscles whose raised lower bound is not below the upper one.
    """
    sin_alpha0 = np.array([np.sin(m.pennation_angle_at_optimal_rad) for m in trial.muscles])
    lower = np.maximum(
        settings.fiber_length_bounds.lower, sin_alpha0 + settings.fiber_length_margin_above_width
    )
    bad = [
        m.name
        for m, low in zip(trial.muscles, lower, strict=True)
        if not low < settings.fiber_length_bounds.upper
    ]
    if bad:
        raise ValueError(
            f"muscles {bad}: sin(pennation at optimal length) + fiber_length_margin_above_width "
            f"is not below fiber_length_bounds.upper = {settings.fiber_length_bounds.upper}; "
            "raise the upper bound or lower the margin"
        )
    return lower


def _tendon_length_for_fiber_length_m(params, lMT_m, l_m_norm):
    """lT at which the fiber has normalized length l~M (geometry, constant width)."""
    along = np.sqrt(
        np.maximum((l_m_norm * params.optimal_fiber_length_m) ** 2 - params.fiber_width_m**2, 0.0)
    )
    return lMT_m - along


class InfeasibleBoundsError(ValueError):
    """A compliant tendon's fiber-length and tendon-force bounds contradict each other."""


#: normalized fiber length by which the two states' bounds may miss each other (the state's
#: bound is then clipped to the other's) before the bounds are called contradictory
BOUND_CONFLICT_TOLERANCE = 1e-3


def _fiber_length_at_tendon_force(curves, params, lMT_m, force):
    """l~M (n, M) of a fiber whose tendon carries the normalized force ``force`` (0 where the
    tendon alone is longer than the muscle-tendon unit)."""
    l_t = curves.tendon.inverse(np.full_like(lMT_m, force), params.tendon_stiffness)
    l_t = l_t * params.tendon_slack_length_m
    l_m, _ = mt.geometry_from_tendon_length(params, lMT_m, l_t)
    return np.where(lMT_m - l_t > 0, l_m / params.optimal_fiber_length_m, 0.0)


def fiber_bound_conflicts(
    settings: Settings, trial: Trial, params, curves, inputs: TrialInputs
) -> list[str]:
    """Where the fiber-length and tendon-force bounds of a compliant tendon cannot both hold,
    one message per muscle (its worst time): the fiber is shorter than its lower bound even
    with the least tendon force allowed (a slack tendon), or longer than its upper bound even
    with the most. Every formulation keeps both bounds, so such a problem is infeasible."""
    lMT = inputs.lengths_m
    fl_low = fiber_length_lower_bounds(settings, trial)[None, :]
    fl_high = settings.fiber_length_bounds.upper
    ft_low, ft_high = settings.tendon_force_bounds.lower, settings.tendon_force_bounds.upper
    with np.errstate(over="ignore", invalid="ignore"):
        longest = _fiber_length_at_tendon_force(curves, params, lMT, ft_low)
        shortest = _fiber_length_at_tendon_force(curves, params, lMT, ft_high)
    too_short = fl_low - longest  # > 0: below the lower bound (longest = 0: no fiber at all)
    too_long = shortest - fl_high
    messages = []
    for i, name in enumerate(trial.muscle_names):
        k = int(np.argmax(too_short[:, i]))
        j = int(np.argmax(too_long[:, i]))
        if longest[k, i] == 0:
            slack = params.tendon_slack_length_m[i]
            messages.append(
                f"muscle {name!r}: at {inputs.time_s[k]:g} s its tendon, even at its least force "
                f"{ft_low:g}, is longer than the whole muscle-tendon unit ({lMT[k, i]:.4g} m; "
                f"tendon slack length {slack:.4g} m), which leaves no room for the fiber. Check "
                "its tendon slack length (or the muscle-tendon lengths), or leave the muscle out"
            )
        elif too_short[k, i] > BOUND_CONFLICT_TOLERANCE:
            messages.append(
                f"muscle {name!r}: at {inputs.time_s[k]:g} s its fiber is at most "
                f"{longest[k, i]:.3f} optimal lengths long (tendon force at its lower bound "
                f"{ft_low:g}), below its lower bound {fl_low[0, i]:.3f}. Lower "
                "settings.fiber_length_bounds.lower (the authors' v2.1 solver uses 0.2), leave "
                "the muscle out, or check its tendon slack length"
            )
        if too_long[j, i] > BOUND_CONFLICT_TOLERANCE:
            messages.append(
                f"muscle {name!r}: at {inputs.time_s[j]:g} s its fiber is at least "
                f"{shortest[j, i]:.3f} optimal lengths long (tendon force at its upper bound "
                f"{ft_high:g}), above its upper bound {fl_high:g}. Raise "
                "settings.fiber_length_bounds.upper (the authors' v2.1 solver uses 1.8), leave "
                "the muscle out, or check its optimal fiber and tendon slack lengths"
            )
    return messages


def state_bounds(
    formulation: Formulation, settings: Settings, trial: Trial, params, curves, inputs: TrialInputs
) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper), each (n_states, n_nodes), at the times of ``inputs``.

    Raises ValueError (``fiber_bound_conflicts``) where a compliant tendon's two bounds cannot
    both hold."""
    if formulation.has_contraction_state:
        conflicts = fiber_bound_conflicts(settings, trial, params, curves, inputs)
        if conflicts:
            raise InfeasibleBoundsError(
                "the fiber-length and tendon-force bounds cannot both hold (the problem is "
                "infeasible): " + "; ".join(conflicts)
            )
    n, M = inputs.lengths_m.shape
    lMT = inputs.lengths_m  # (n, M)
    lower = [np.full((n, M), settings.activation_lower_bound)]
    upper = [np.ones((n, M))]
    fl_low = fiber_length_lower_bounds(settings, trial)[None, :]
    fl_high = np.full((1, M), settings.fiber_length_bounds.upper)
    ft_low, ft_high = settings.tendon_force_bounds.lower, settings.tendon_force_bounds.upper
    kT = params.tendon_stiffness
    lts = params.tendon_slack_length_m
    if formulation.state_is_tendon_force:
        # l~M >= low  <=>  lT <= lT(low)  <=>  F~T <= ft(lT(low)/lTs), and alike for the upper
        with np.errstate(over="ignore"):  # a stiff tendon's ft overflows; clipped below
            force_at_short_fiber = curves.tendon(
                _tendon_length_for_fiber_length_m(params, lMT, fl_low) / lts, kT
            )
            force_at_long_fiber = curves.tendon(
                _tendon_length_for_fiber_length_m(params, lMT, fl_high) / lts, kT
            )
        lower.append(np.clip(force_at_long_fiber, ft_low, ft_high))
        upper.append(np.clip(force_at_short_fiber, ft_low, ft_high))
    elif formulation.state_is_fiber_length:
        # F~T <= high  <=>  lT <= lTs ft^-1(high)  <=>  lM >= the fiber length there
        def fiber_length_for_tendon_force(force):
            return _fiber_length_at_tendon_force(curves, params, lMT, force)

        lower.append(
            np.clip(np.maximum(fl_low, fiber_length_for_tendon_force(ft_high)), fl_low, fl_high)
        )
        longest_fiber = fiber_length_for_tendon_force(ft_low)
        upper.append(
            np.clip(
                np.where(longest_fiber > 0, np.minimum(fl_high, longest_fiber), fl_high),
                fl_low,
                fl_high,
            )
        )
    else:
        active, passive, _, _ = mt.rigid_tendon_force_coefficients(
            curves, params, lMT, inputs.velocities_m_per_s
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            needed = (ft_low - passive) / active
        lower[0] = np.maximum(lower[0], np.where(active > 1e-9, np.clip(needed, 0.0, 1.0), 0.0))
    low = np.vstack([b.T for b in lower])
    high = np.vstack([b.T for b in upper])
    return low, np.maximum(high, low)


def control_bounds(formulation: Formulation, settings: Settings, M: int, K: int):
    """(lower, upper) of the controls at one node: e, then uF or uv, then eT."""
    lower, upper = [np.zeros(M)], [np.ones(M)]
    if formulation is Formulation.TENDON_FORCE_IMPLICIT:
        lower.append(np.full(M, settings.tendon_force_control_bounds.lower))
        upper.append(np.full(M, settings.tendon_force_control_bounds.upper))
    elif formulation is Formulation.FIBER_LENGTH_IMPLICIT:
        lower.append(np.full(M, settings.fiber_velocity_bounds.lower))
        upper.append(np.full(M, settings.fiber_velocity_bounds.upper))
    lower.append(np.full(K, -settings.reserve_control_limit))
    upper.append(np.full(K, settings.reserve_control_limit))
    return np.concatenate(lower), np.concatenate(upper)
