"""Hill-type musculotendon equations (De Groote et al. 2016, eqs. 3-7; supplement S6-S31).

The functions work on numbers, NumPy arrays (one entry per muscle) and CasADi symbols. Muscle
parameters enter as a ``MuscleParameters`` bundle of arrays (or scalars), so every formulation
is written once and used by every transcription.

Geometry (constant-width pennation): lMT = lT + lM cos(alpha), lM sin(alpha) = w = lM0 sin(alpha0),
so lM = sqrt(w^2 + (lMT - lT)^2), cos(alpha) = (lMT - lT)/lM; velocities: vT = vMT - vM/cos(alpha).

Each formulation function returns the same ``MusculotendonState`` (normalized tendon force,
fiber length and velocity, cos alpha) plus what the formulation needs: the explicit derivative
of its contraction state (F1, F2) or the residual of the Hill equilibrium (F3, F4), normalized
by FM0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .backend import math_for
from .curves import CurveSet

#: dF~T/dt = TENDON_FORCE_RATE_SCALE_PER_S * uF in formulation 3 (1/s), as in the paper.
TENDON_FORCE_RATE_SCALE_PER_S = 10.0


@dataclass(frozen=True)
class MuscleParameters:
    """Per-muscle parameters as arrays of equal length (or scalars), SI units.

    max_isometric_force_N (FM0), optimal_fiber_length_m (lM0), tendon_slack_length_m (lTs),
    fiber_width_m (w = lM0 sin alpha0), max_contraction_velocity_m_per_s (vMmax),
    tendon_stiffness (kT, dimensionless).
    """

    max_isometric_force_N: Any
    optimal_fiber_length_m: Any
    tendon_slack_length_m: Any
    fiber_width_m: Any
    max_contraction_velocity_m_per_s: Any
    tendon_stiffness: Any

    @classmethod
    def from_muscles(cls, muscles, curves: CurveSet) -> MuscleParameters:
        """Arrays from a sequence of ``problem.muscles.Muscle`` (kT None -> the curve default)."""
        return cls(
            max_isometric_force_N=np.array([m.max_isometric_force_N for m in muscles]),
            optimal_fiber_length_m=np.array([m.optimal_fiber_length_m for m in muscles]),
            tendon_slack_length_m=np.array([m.tendon_slack_length_m for m in muscles]),
            fiber_width_m=np.array([m.fiber_width_m for m in muscles]),
            max_contraction_velocity_m_per_s=np.array(
                [m.max_contraction_velocity_m_per_s for m in muscles]
            ),
            tendon_stiffness=np.array(
                [
                    curves.tendon.tendon_stiffness
                    if m.tendon_stiffness is None
                    else m.tendon_stiffness
                    for m in muscles
                ]
            ),
        )

    def subset(self, index) -> MuscleParameters:
        return MuscleParameters(
            *(np.asarray(getattr(self, f))[index] for f in self.__dataclass_fields__)
        )


@dataclass
class MusculotendonState:
    """Normalized quantities of the musculotendon unit at one instant (per muscle).

    normalized_tendon_force (F~T = FT/FM0), normalized_fiber_length (l~M = lM/lM0),
    normalized_fiber_velocity (v~M = vM/vMmax, positive lengthening), cos_pennation (cos alpha),
    normalized_tendon_length (l~T = lT/lTs).
    """

    normalized_tendon_force: Any
    normalized_fiber_length: Any
    normalized_fiber_velocity: Any
    cos_pennation: Any
    normalized_tendon_length: Any


def fiber_force_along_tendon(curves, params, activation, l_m_norm, v_m_norm, cos_alpha):
    """(a fact(l~M) fv(v~M) + fpas(l~M)) cos(alpha): fiber force along the tendon / FM0.

    Eqs. 4 and 7 of the paper.
    """
    active = activation * curves.active_force_length(l_m_norm) * curves.force_velocity(v_m_norm)
    return (active + curves.passive_force_length(l_m_norm)) * cos_alpha


def geometry_from_tendon_length(params, lMT_m, lT_m):
    """Fiber length and cos(alpha) from lMT and lT (eqs. 5, 6; supplement S17-S18)."""
    m = math_for(lMT_m, lT_m)
    along = lMT_m - lT_m
    l_m = m.sqrt(params.fiber_width_m**2 + along**2)
    return l_m, along / l_m


def geometry_from_fiber_length(params, lMT_m, l_m_norm):
    """Tendon length and cos(alpha) from lMT and l~M (supplement S22-S23, then S18).

    Needs lM > w = lM0 sin(alpha0); bound l~M above sin(alpha0) per muscle.
    """
    m = math_for(lMT_m, l_m_norm)
    l_m = l_m_norm * params.optimal_fiber_length_m
    along = m.sqrt(l_m**2 - params.fiber_width_m**2)
    return lMT_m - along, along / l_m


def _fiber_velocity_from_force(curves, activation, l_m_norm, fiber_force_norm):
    """v~M = fv^-1((F~M - fpas)/(a fact)): divides by a fact (formulations 1 and 2).

    Uses the inverse continued linearly far outside the curve's domain (|v~M| > ~2), see
    ``ForceVelocity.inverse_extended``.
    """
    fv_value = (fiber_force_norm - curves.passive_force_length(l_m_norm)) / (
        activation * curves.active_force_length(l_m_norm)
    )
    return curves.force_velocity.inverse_extended(fv_value)


def tendon_force_explicit(curves, params, activation, tendon_force_norm, lMT_m, vMT_m_per_s):
    """Formulation 1: dF~T/dt (1/s) from a and F~T (supplement S6-S19).

    Returns (dF~T/dt, MusculotendonState).
    """
    kT = params.tendon_stiffness
    l_t_norm = curves.tendon.inverse(tendon_force_norm, kT)
    l_m, cos_alpha = geometry_from_tendon_length(
        params, lMT_m, l_t_norm * params.tendon_slack_length_m
    )
    l_m_norm = l_m / params.optimal_fiber_length_m
    v_m_norm = _fiber_velocity_from_force(
        curves, activation, l_m_norm, tendon_force_norm / cos_alpha
    )
    v_t = vMT_m_per_s - v_m_norm * params.max_contraction_velocity_m_per_s / cos_alpha
    rate = curves.tendon.derivative(l_t_norm, kT) * v_t / params.tendon_slack_length_m
    return rate, MusculotendonState(tendon_force_norm, l_m_norm, v_m_norm, cos_alpha, l_t_norm)


def fiber_length_explicit(curves, params, activation, l_m_norm, lMT_m, vMT_m_per_s):
    """Formulation 2: dl~M/dt (1/s) from a and l~M (supplement S20-S23).

    Returns (dl~M/dt, MusculotendonState).
    """
    l_t, cos_alpha = geometry_from_fiber_length(params, lMT_m, l_m_norm)
    l_t_norm = l_t / params.tendon_slack_length_m
    tendon_force_norm = curves.tendon(l_t_norm, params.tendon_stiffness)
    v_m_norm = _fiber_velocity_from_force(
        curves, activation, l_m_norm, tendon_force_norm / cos_alpha
    )
    rate = params.max_contraction_velocity_m_per_s / params.optimal_fiber_length_m * v_m_norm
    return rate, MusculotendonState(tendon_force_norm, l_m_norm, v_m_norm, cos_alpha, l_t_norm)


def tendon_force_implicit(
    curves, params, activation, tendon_force_norm, tendon_force_control, lMT_m, vMT_m_per_s
):
    """Formulation 3: residual of the Hill equilibrium with dF~T/dt = 10 uF (supplement S24-S28).

    residual = (a fact fv(v~M) + fpas) cos(alpha) - F~T (normalized by FM0; the supplement's
    '- fpas' is a typo). No division by a. Returns (residual, MusculotendonState).
    """
    kT = params.tendon_stiffness
    l_t_norm = curves.tendon.inverse(tendon_force_norm, kT)
    l_m, cos_alpha = geometry_from_tendon_length(
        params, lMT_m, l_t_norm * params.tendon_slack_length_m
    )
    l_m_norm = l_m / params.optimal_fiber_length_m
    tendon_force_rate = TENDON_FORCE_RATE_SCALE_PER_S * tendon_force_control
    v_t = tendon_force_rate / curves.tendon.derivative(l_t_norm, kT) * params.tendon_slack_length_m
    v_m_norm = (vMT_m_per_s - v_t) * cos_alpha / params.max_contraction_velocity_m_per_s
    residual = (
        fiber_force_along_tendon(curves, params, activation, l_m_norm, v_m_norm, cos_alpha)
        - tendon_force_norm
    )
    return residual, MusculotendonState(tendon_force_norm, l_m_norm, v_m_norm, cos_alpha, l_t_norm)


def fiber_length_implicit(curves, params, activation, l_m_norm, fiber_velocity_control, lMT_m):
    """Formulation 4: residual with v~M = uv, dl~M/dt = (vMmax/lM0) uv (supplement S29-S31).

    The paper's residual is (a fact fv(uv) + fpas) cos(alpha) - ft(l~T). We impose the same
    equilibrium in tendon-length form,

        residual = ft^-1((a fact fv(uv) + fpas) cos(alpha)) - l~T(l~M),

    which has the same roots (ft is strictly increasing) but no exponential of the state:
    far from the solution (e.g. the arbitrary guess l~M = 1 on a short tendon) ft(l~T) reaches
    thousands and the force form is badly conditioned. The fiber force is at least
    min(fpas) cos(alpha) > shift(kT) - c3 for a >= 0 (shift <= 0.04), so the logarithm stays
    defined. The returned
    state's tendon force is the fiber force along the tendon, bounded too; it equals
    ft(l~T) wherever the residual vanishes. Returns (residual, state).
    """
    l_t, cos_alpha = geometry_from_fiber_length(params, lMT_m, l_m_norm)
    l_t_norm = l_t / params.tendon_slack_length_m
    fiber_force = fiber_force_along_tendon(
        curves, params, activation, l_m_norm, fiber_velocity_control, cos_alpha
    )
    residual = curves.tendon.inverse(fiber_force, params.tendon_stiffness) - l_t_norm
    return residual, MusculotendonState(
        fiber_force, l_m_norm, fiber_velocity_control, cos_alpha, l_t_norm
    )


def rigid_tendon(curves, params, activation, lMT_m, vMT_m_per_s):
    """Rigid tendon (lT = lTs): F~T is algebraic and linear in a.

    lM cos(alpha) = lMT - lTs, vM = vMT cos(alpha). Returns MusculotendonState.
    """
    l_m, cos_alpha = geometry_from_tendon_length(params, lMT_m, params.tendon_slack_length_m)
    l_m_norm = l_m / params.optimal_fiber_length_m
    v_m_norm = vMT_m_per_s * cos_alpha / params.max_contraction_velocity_m_per_s
    force = fiber_force_along_tendon(curves, params, activation, l_m_norm, v_m_norm, cos_alpha)
    return MusculotendonState(force, l_m_norm, v_m_norm, cos_alpha, 1.0 + 0.0 * force)


def rigid_tendon_force_coefficients(curves, params, lMT_m, vMT_m_per_s):
    """F~T = active * a + passive for a rigid tendon: (active, passive, l~M, v~M).

    Used by static optimization, where the torque constraint is linear in a.
    """
    l_m, cos_alpha = geometry_from_tendon_length(params, lMT_m, params.tendon_slack_length_m)
    l_m_norm = l_m / params.optimal_fiber_length_m
    v_m_norm = vMT_m_per_s * cos_alpha / params.max_contraction_velocity_m_per_s
    active = curves.active_force_length(l_m_norm) * curves.force_velocity(v_m_norm) * cos_alpha
    passive = curves.passive_force_length(l_m_norm) * cos_alpha
    return active, passive, l_m_norm, v_m_norm
