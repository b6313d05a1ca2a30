"""Static optimization with a rigid tendon, all time samples in one convex QP.

At every time t (independently):  minimize  sum_m a_m^2 + w sum_k eT_k^2
subject to  sum_m d_mk FM0_m (A_m a_m + P_m) + Tmax eT_k = T_ID,k,  0 <= a <= 1, -1 <= eT <= 1,
and F~T = A a + P >= tendon_force_bounds.lower (0: the tendon only pulls), the bound every
dynamic formulation has too (a departure from the paper's lsqlin problem, where the slightly
negative passive curve can push: without it the static-optimization limit is not reached),
where A = fact(l~M) fv(v~M) cos(alpha) and P = fpas(l~M) cos(alpha) follow from rigid-tendon
kinematics (lT = lTs). This is the paper's static-optimization comparison and our hot start.
All samples are stacked into one sparse QP and solved by IPOPT in a single call.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy import sparse

from ..physics import musculotendon as mt
from ..problem.settings import Settings
from ..problem.trial import Trial, TrialInputs
from ..transcription.nlp import curves_for, muscle_parameters_for
from .solution import Solution


@dataclass
class StaticOptimizationResult:
    """Activations (n, M), reserve controls (n, K), normalized tendon forces, per sample time."""

    time_s: np.ndarray
    activations: np.ndarray
    reserve_controls: np.ndarray
    tendon_forces_normalized: np.ndarray
    fiber_lengths_normalized: np.ndarray
    fiber_velocities_normalized: np.ndarray
    objective: float
    converged: bool
    status: str
    iterations: int
    wall_time_s: float
    muscle_names: tuple[str, ...]
    coordinate_names: tuple[str, ...]

    @property
    def reserve_torques_Nm(self) -> np.ndarray:
        return self.reserve_controls * self._reserve_scale_Nm

    _reserve_scale_Nm: float = 150.0


def solve_static_optimization(
    trial: Trial, settings: Settings | None = None, time_s=None, inputs: TrialInputs | None = None
) -> StaticOptimizationResult:
    """Rigid-tendon static optimization at ``time_s`` (default: the trial's samples).

    Activations are bounded by [0, 1] (as in the paper's static optimization) and raised
    where needed so the tendon force is not below ``settings.tendon_force_bounds.lower``; the
    reserve scale and weight and the curves come from ``settings``.
    """
    settings = settings or Settings()
    curves = curves_for(settings)
    params = muscle_parameters_for(trial, settings, curves)
    if inputs is None:
        t = trial.time_s if time_s is None else np.asarray(time_s, dtype=float)
        inputs = trial.splines().evaluate(t)
    t = inputs.time_s
    n, M, K = len(t), len(trial.muscles), len(trial.coordinate_names)
    active, passive, l_m, v_m = mt.rigid_tendon_force_coefficients(
        curves, params, inputs.lengths_m, inputs.velocities_m_per_s
    )
    fm0 = params.max_isometric_force_N
    Tmax = settings.reserve_scale_Nm
    # equality: for sample i, coordinate k:
    #   sum_m d[i,m,k] FM0_m A[i,m] a[i,m] + Tmax eT[i,k] = T_ID[i,k] - sum_m d FM0 P
    coeff = inputs.moment_arms_m * (fm0 * active)[:, :, None]  # (n, M, K)
    rhs = inputs.moments_Nm - np.einsum("nmk,nm->nk", inputs.moment_arms_m, fm0 * passive)
    rows = (np.arange(n)[:, None, None] * K + np.arange(K)[None, None, :]) * np.ones((1, M, 1))
    cols = (np.arange(n)[:, None, None] * M + np.arange(M)[None, :, None]) * np.ones((1, 1, K))
    A_muscle = sparse.csr_matrix(
        (coeff.ravel(), (rows.ravel().astype(int), cols.ravel().astype(int))), shape=(n * K, n * M)
    )
    A_reserve = sparse.identity(n * K, format="csr") * Tmax
    A = sparse.hstack([A_muscle, A_reserve], format="csc")
    n_var = n * (M + K)
    H = sparse.diags(
        np.r_[np.full(n * M, 2.0), np.full(n * K, 2.0 * settings.reserve_weight)], format="csc"
    )
    # the tendon only pulls: A a + P >= tendon_force_bounds.lower, i.e. a bound on a
    # (the paper's passive curve is slightly negative below optimal length)
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = (settings.tendon_force_bounds.lower - passive) / active
    a_lower = np.where(active > 1e-9, np.clip(needed, 0.0, 1.0), 0.0)
    lbx = np.r_[a_lower.ravel(), -np.ones(n * K)]
    ubx = np.r_[np.ones(n * M), np.ones(n * K)]

    started = _time.perf_counter()
    x = ca.MX.sym("x", n_var)
    Hdm = _to_dm(H)
    Adm = _to_dm(A)
    nlp = {"x": x, "f": 0.5 * ca.bilin(Hdm, x, x), "g": ca.mtimes(Adm, x)}
    options = {
        "print_time": False,
        "ipopt": {
            "print_level": 0,
            "sb": "yes",
            "tol": 1e-8,
            "hessian_constant": "yes",
            "jac_c_constant": "yes",
            "jac_d_constant": "yes",
            "mu_strategy": "adaptive",
            "linear_solver": settings.solver.linear_solver,
            "max_iter": 500,
        },
    }
    solver = ca.nlpsol("static_optimization", "ipopt", nlp, options)
    b = rhs.ravel()
    x0 = np.r_[np.full(n * M, 0.1), np.zeros(n * K)]
    solution = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=b, ubg=b)
    stats = solver.stats()
    wall = _time.perf_counter() - started
    values = np.array(solution["x"]).ravel()
    a = values[: n * M].reshape(n, M)
    eT = values[n * M :].reshape(n, K)
    result = StaticOptimizationResult(
        time_s=t,
        activations=a,
        reserve_controls=eT,
        tendon_forces_normalized=active * a + passive,
        fiber_lengths_normalized=l_m,
        fiber_velocities_normalized=v_m,
        objective=float(solution["f"]),
        converged=bool(stats["success"]),
        status=str(stats["return_status"]),
        iterations=int(stats["iter_count"]),
        wall_time_s=wall,
        muscle_names=trial.muscle_names,
        coordinate_names=trial.coordinate_names,
    )
    result._reserve_scale_Nm = Tmax
    return result


def _to_dm(matrix) -> ca.DM:
    coo = sparse.csc_matrix(matrix)
    sp = ca.Sparsity(coo.shape[0], coo.shape[1], coo.indptr.tolist(), coo.indices.tolist())
    return ca.DM(sp, coo.data.tolist())


def static_optimization_solution(trial: Trial, settings: Settings | None = None) -> Solution:
    """Static optimization of the trial's cycle as a ``Solution`` (writable, reportable).

    Solved at the trial's data samples inside the window; excitations equal activations (no
    activation dynamics), fiber lengths and velocities are the rigid-tendon ones, and the
    formulation is reported as 'static-optimization'.
    """
    import pandas as pd

    settings = settings or Settings()
    start, end = trial.cycle_s
    time = trial.time_s[(trial.time_s >= start - 1e-9) & (trial.time_s <= end + 1e-9)]
    started = _time.perf_counter()
    cpu_started = _time.process_time()
    inputs = trial.splines().evaluate(time)
    so = solve_static_optimization(trial, settings, inputs=inputs)
    index = pd.Index(time, name="time")
    muscles, coordinates = list(trial.muscle_names), list(trial.coordinate_names)

    def table(values, columns):
        return pd.DataFrame(np.asarray(values), index=index, columns=columns)

    fm0 = np.array([m.max_isometric_force_N for m in trial.muscles])
    forces_N = so.tendon_forces_normalized * fm0[None, :]
    muscle_moments = np.einsum("nmk,nm->nk", inputs.moment_arms_m, forces_N)
    data = settings.model_dump(mode="json")
    return Solution(
        trial_name=trial.name,
        formulation="static-optimization",
        transcription="none (every sample)",
        converged=so.converged,
        status=so.status,
        iterations=so.iterations,
        objective=so.objective,
        wall_time_s=_time.perf_counter() - started,
        cpu_time_s=_time.process_time() - cpu_started,
        build_time_s=0.0,
        excitations=table(so.activations, muscles),
        activations=table(so.activations, muscles),
        tendon_forces_normalized=table(so.tendon_forces_normalized, muscles),
        tendon_forces_N=table(forces_N, muscles),
        fiber_lengths_normalized=table(so.fiber_lengths_normalized, muscles),
        fiber_velocities_normalized=table(so.fiber_velocities_normalized, muscles),
        reserve_torques_Nm=table(so.reserve_controls * settings.reserve_scale_Nm, coordinates),
        moments_id_Nm=table(inputs.moments_Nm, coordinates),
        muscle_moments_Nm=table(muscle_moments, coordinates),
        settings=data,
        info={"window_s": [start, end], "frames": len(time)},
    )
