"""Initial guesses for the decision variables (De Groote et al. 2016, 'Initial guesses').

``arbitrary``: constant in time, e = a = F~T = 0.2, l~M = 1, every other control 0.
``static-optimization`` (hot start): e = a = rigid-tendon static-optimization activations; the
contraction state from the compliant-tendon equilibrium with those activations (fiber velocity
from rigid-tendon kinematics); uF, uv from the time derivative of that state; reserves from the
static optimization.
"""

from __future__ import annotations

import numpy as np

from ..physics import musculotendon as mt
from ..problem.formulation import Formulation
from ..transcription.nlp import MuscleRedundancyNLP
from .static_optimization import solve_static_optimization


def arbitrary_guess(problem: MuscleRedundancyNLP) -> np.ndarray:
    model, grid = problem.model, problem.grid
    formulation = Formulation(problem.settings.formulation)
    M = model.n_muscles
    X = np.zeros((model.n_states, grid.n_nodes))
    U = np.zeros((model.n_controls, grid.n_collocated))
    X[:M] = 0.2
    if formulation.state_is_tendon_force:
        X[M:] = 0.2
    elif formulation.state_is_fiber_length:
        X[M:] = 1.0
    U[:M] = 0.2
    return _clip(problem, problem.pack(X, U))


def equilibrium_tendon_force(curves, params, activation, lMT_m, vMT_m_per_s, upper=3.0):
    """F~T solving the Hill equilibrium with a compliant tendon, by bisection (NumPy).

    The fiber velocity is taken from rigid-tendon kinematics. Arrays broadcast per muscle.
    """
    _, _, _, v_rigid = mt.rigid_tendon_force_coefficients(curves, params, lMT_m, vMT_m_per_s)
    v_rigid = np.clip(v_rigid, -0.9, 0.9)

    def residual(ft):
        l_t_norm = curves.tendon.inverse(ft, params.tendon_stiffness)
        l_m, cos_alpha = mt.geometry_from_tendon_length(
            params, lMT_m, l_t_norm * params.tendon_slack_length_m
        )
        l_m_norm = l_m / params.optimal_fiber_length_m
        force = mt.fiber_force_along_tendon(
            curves, params, activation, l_m_norm, v_rigid, cos_alpha
        )
        return np.where(cos_alpha > 0, force - ft, -ft - 1.0)

    low = np.zeros(np.broadcast(activation, lMT_m).shape)
    high = np.full_like(low, upper)
    for _ in range(60):
        mid = 0.5 * (low + high)
        positive = residual(mid) > 0
        low = np.where(positive, mid, low)
        high = np.where(positive, high, mid)
    return 0.5 * (low + high)


def static_optimization_guess(problem: MuscleRedundancyNLP):
    """The hot start; returns (decision vector, StaticOptimizationResult)."""
    settings, grid, model = problem.settings, problem.grid, problem.model
    formulation = Formulation(settings.formulation)
    M = model.n_muscles
    so = solve_static_optimization(problem.trial, settings, inputs=problem.node_inputs)
    a = np.clip(so.activations.T, settings.activation_lower_bound, 1.0)  # (M, n_nodes)
    X = np.zeros((model.n_states, grid.n_nodes))
    U = np.zeros((model.n_controls, grid.n_collocated))
    X[:M] = a
    U[:M] = a[:, grid.collocated]
    U[M + model.n_extra :] = so.reserve_controls.T[:, grid.collocated]
    if formulation.has_contraction_state:
        inputs = problem.node_inputs
        ft = equilibrium_tendon_force(
            problem.curves,
            problem.params,
            a.T,
            inputs.lengths_m,
            inputs.velocities_m_per_s,
            upper=settings.tendon_force_bounds.upper,
        )  # (n_nodes, M)
        times = grid.node_times_s
        if formulation.state_is_tendon_force:
            state = ft.T
            rate = np.gradient(state, times, axis=1)
            extra = rate / mt.TENDON_FORCE_RATE_SCALE_PER_S
        else:
            l_t_norm = problem.curves.tendon.inverse(ft, problem.params.tendon_stiffness)
            l_m, _ = mt.geometry_from_tendon_length(
                problem.params, inputs.lengths_m, l_t_norm * problem.params.tendon_slack_length_m
            )
            state = (l_m / problem.params.optimal_fiber_length_m).T
            rate = np.gradient(state, times, axis=1)
            extra = (
                rate
                * (
                    problem.params.optimal_fiber_length_m
                    / problem.params.max_contraction_velocity_m_per_s
                )[:, None]
            )
        X[M:] = state
        if model.n_extra:
            U[M : M + M] = extra[:, grid.collocated]
    return _clip(problem, problem.pack(X, U)), so


def _clip(problem: MuscleRedundancyNLP, w: np.ndarray) -> np.ndarray:
    return np.clip(w, problem.lbw, problem.ubw)
