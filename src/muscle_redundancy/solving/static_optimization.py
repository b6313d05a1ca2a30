"""Static optimization with a rigid tendon: every time sample's convex QP, all at once.

At every time t (independently):  minimize  sum_m a_m^2 + w sum_k eT_k^2
subject to  sum_m d_mk FM0_m (A_m a_m + P_m) + Tmax eT_k = T_ID,k,  0 <= a <= 1, -1 <= eT <= 1,
and F~T = A a + P >= tendon_force_bounds.lower (0: the tendon only pulls), the bound every
dynamic formulation has too (a departure from the paper's lsqlin problem, where the slightly
negative passive curve can push: without it the static-optimization limit is not reached),
where A = fact(l~M) fv(v~M) cos(alpha) and P = fpas(l~M) cos(alpha) follow from rigid-tendon
kinematics (lT = lTs). This is the paper's static-optimization comparison and our hot start.
All frames are solved at once by a vectorized semismooth Newton method on the dual of each
frame's QP (a few NumPy iterations); IPOPT on the stacked sparse QP is the fallback.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy import sparse

from ..parallelism import set_linear_algebra_threads
from ..physics import musculotendon as mt
from ..problem.settings import Settings
from ..problem.trial import Trial, TrialInputs
from ..transcription.nlp import curves_for, muscle_parameters_for
from .allocator import reuse_freed_memory
from .arguments import checked_arguments
from .solution import Solution
from .solution_notes import noted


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
    reserve_scale_Nm: float
    #: where a failed solve's moments are out of reach (``unreachable_moments``), else ""
    unreachable: str = ""

    @property
    def reserve_torques_Nm(self) -> np.ndarray:
        return self.reserve_controls * self.reserve_scale_Nm


def solve_static_optimization(
    trial: Trial,
    settings: Settings | None = None,
    time_s=None,
    inputs: TrialInputs | None = None,
    activation_lower_bound: float = 0.0,
) -> StaticOptimizationResult:
    """Rigid-tendon static optimization at ``time_s`` (default: the trial's samples).

    Activations are bounded by [``activation_lower_bound``, 1] (default [0, 1], as in the
    paper's static optimization) and raised where needed so the tendon force is not below
    ``settings.tendon_force_bounds.lower``; the reserve scale and weight and the curves come
    from ``settings``.
    """
    trial, settings = checked_arguments("solve_static_optimization", trial, settings)
    curves = curves_for(settings)
    params = muscle_parameters_for(trial, settings, curves)
    if inputs is None:
        t = trial.time_s if time_s is None else np.asarray(time_s, dtype=float)
        inputs = trial.splines().evaluate(t)
    t = inputs.time_s
    active, passive, l_m, v_m = mt.rigid_tendon_force_coefficients(
        curves, params, inputs.lengths_m, inputs.velocities_m_per_s
    )
    fm0 = params.max_isometric_force_N
    Tmax = settings.reserve_scale_Nm
    # equality: for sample i, coordinate k:
    #   sum_m d[i,m,k] FM0_m A[i,m] a[i,m] + Tmax eT[i,k] = T_ID[i,k] - sum_m d FM0 P
    coeff = inputs.moment_arms_m * (fm0 * active)[:, :, None]  # (n, M, K)
    rhs = inputs.moments_Nm - np.einsum("nmk,nm->nk", inputs.moment_arms_m, fm0 * passive)
    # the tendon only pulls: A a + P >= tendon_force_bounds.lower, i.e. a bound on a
    # (the paper's passive curve is slightly negative below optimal length)
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = (settings.tendon_force_bounds.lower - passive) / active
    a_lower = np.where(active > 1e-9, np.clip(needed, 0.0, 1.0), 0.0)
    a_lower = np.maximum(a_lower, activation_lower_bound)

    started = _time.perf_counter()
    a, eT, converged, status, iterations = _solve_frames_newton(
        coeff, rhs, Tmax, settings.reserve_weight, a_lower, settings.reserve_control_limit
    )
    if not converged:  # the general solver, all frames in one sparse QP
        a, eT, converged, status, iterations = _solve_stacked_ipopt(
            coeff, rhs, Tmax, settings, a_lower
        )
    wall = _time.perf_counter() - started
    unreachable = "" if converged else unreachable_moments(
        coeff, rhs, a_lower, Tmax * settings.reserve_control_limit, inputs, trial
    )
    objective = float(np.sum(a**2) + settings.reserve_weight * np.sum(eT**2))
    result = StaticOptimizationResult(
        time_s=t,
        activations=a,
        reserve_controls=eT,
        tendon_forces_normalized=active * a + passive,
        fiber_lengths_normalized=l_m,
        fiber_velocities_normalized=v_m,
        objective=objective,
        converged=converged,
        status=status,
        iterations=iterations,
        wall_time_s=wall,
        muscle_names=trial.muscle_names,
        coordinate_names=trial.coordinate_names,
        reserve_scale_Nm=Tmax,
        unreachable=unreachable,
    )
    return result


def unreachable_moments(coeff, rhs, a_lower, reserve_limit_Nm, inputs, trial) -> str:
    """Where the inverse-dynamics moment is beyond what the muscles (rigid tendons, every
    activation at its bound) and the reserve can give, one coordinate at a time (a muscle
    crossing two coordinates cannot give its most to both, so this finds only some of the
    frames of an infeasible problem): the coordinate, time, moment and reach of the worst
    frame of each such coordinate, or "" if none. ``coeff`` (n, M, K) and ``rhs`` (n, K) as in
    the solve: moment per unit activation and the moment less the passive forces'."""
    most = np.maximum(coeff, coeff * a_lower[:, :, None]).sum(axis=1) + reserve_limit_Nm
    least = np.minimum(coeff, coeff * a_lower[:, :, None]).sum(axis=1) - reserve_limit_Nm
    passive = inputs.moments_Nm - rhs  # the passive forces' moments
    over, under = rhs - most, least - rhs
    found = []
    for k, name in enumerate(trial.coordinate_names):
        worst = np.maximum(over[:, k], under[:, k])
        i = int(np.argmax(worst))
        if worst[i] > 1e-6:
            reach = (most if over[i, k] > under[i, k] else least)[i, k] + passive[i, k]
            found.append(f"{name} {inputs.moments_Nm[i, k]:.4g} N m at {inputs.time_s[i]:g} s "
                         f"(reach {reach:.4g} N m)")
    if not found:
        return ""
    return ("the inverse-dynamics moments are beyond what the muscles (rigid tendons) and the "
            f"reserves (at most {reserve_limit_Nm:g} N m) can give: " + "; ".join(found))


def _solve_frames_newton(
    coeff,
    rhs,
    reserve_scale,
    reserve_weight,
    a_lower,
    reserve_limit=1.0,
    tol=1e-10,
    max_iterations=60,
):
    """Every frame's QP at once by a semismooth Newton method on its dual (NumPy, vectorized).

    Frame i: minimize a.a + w eT.eT  subject to  C_i^T a + Tmax eT = r_i,  a_lower <= a <= 1,
    |eT| <= reserve_limit. With H = diag(2, 2w), x(lam) = clip(H^-1 G lam), G = [C; Tmax I],
    maximizes the concave dual; Newton steps solve (G^T D G) dlam = r - G^T x(lam), D the
    inverse Hessian on the unclipped variables, with a backtracking line search on the dual.
    Returns
    (a (n, M), eT (n, K), converged, status, iterations).
    """
    n, M, K = coeff.shape
    G = np.concatenate([coeff, np.broadcast_to(reserve_scale * np.eye(K), (n, K, K))], axis=1)
    h_inv = np.r_[np.full(M, 0.5), np.full(K, 0.5 / reserve_weight)]
    lower = np.concatenate([a_lower, np.full((n, K), -reserve_limit)], axis=1)
    upper = np.concatenate([np.ones((n, M)), np.full((n, K), reserve_limit)], axis=1)
    scale = 1.0 + np.abs(rhs).max(axis=1, keepdims=True)

    # batched matrix products (BLAS), not einsum: 4-8x faster here (1131 frames, 90 x 10)
    G_transposed = G.transpose(0, 2, 1)

    def primal(lam):
        return np.clip(h_inv * (G @ lam[..., None])[..., 0], lower, upper)

    def dual(lam, x):
        residual = rhs - (x[:, None, :] @ G)[:, 0, :]
        return 0.5 * np.sum(x**2 / h_inv, axis=1) + np.sum(lam * residual, axis=1), residual

    lam = np.zeros((n, K))
    x = primal(lam)
    value, residual = dual(lam, x)
    for iteration in range(1, max_iterations + 1):
        if np.all(np.abs(residual) <= tol * scale):
            return x[:, :M], x[:, M:], True, "Solve_Succeeded", iteration - 1
        free = ((x > lower) & (x < upper)) * h_inv
        system = G_transposed @ (G * free[..., None]) + 1e-12 * np.eye(K)
        step = np.linalg.solve(system, residual[..., None])[..., 0]
        slope = np.sum(residual * step, axis=1)
        t = np.ones((n, 1))
        for _ in range(30):
            trial_lam = lam + t * step
            trial_x = primal(trial_lam)
            trial_value, trial_residual = dual(trial_lam, trial_x)
            # the dual is concave: accept a sufficient increase (the active set may change)
            ok = trial_value >= value + 1e-4 * t[:, 0] * slope - 1e-12 * np.abs(value)
            if np.all(ok):
                break
            t = np.where(ok[:, None], t, 0.5 * t)
        lam, x, value, residual = trial_lam, trial_x, trial_value, trial_residual
    converged = bool(np.all(np.abs(residual) <= 1e-6 * scale))
    status = "Solve_Succeeded" if converged else "Maximum_Iterations_Exceeded"
    return x[:, :M], x[:, M:], converged, status, max_iterations


def _solve_stacked_ipopt(coeff, rhs, reserve_scale, settings, a_lower):
    """All frames stacked into one sparse QP for IPOPT (fallback of the Newton method)."""
    n, M, K = coeff.shape
    rows = (np.arange(n)[:, None, None] * K + np.arange(K)[None, None, :]) * np.ones((1, M, 1))
    cols = (np.arange(n)[:, None, None] * M + np.arange(M)[None, :, None]) * np.ones((1, 1, K))
    A_muscle = sparse.csr_matrix(
        (coeff.ravel(), (rows.ravel().astype(int), cols.ravel().astype(int))), shape=(n * K, n * M)
    )
    A_reserve = sparse.identity(n * K, format="csr") * reserve_scale
    A = sparse.hstack([A_muscle, A_reserve], format="csc")
    H = sparse.diags(
        np.r_[np.full(n * M, 2.0), np.full(n * K, 2.0 * settings.reserve_weight)], format="csc"
    )
    x = ca.MX.sym("x", n * (M + K))
    nlp = {"x": x, "f": 0.5 * ca.bilin(ca.DM(H), x, x), "g": ca.mtimes(ca.DM(A), x)}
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
    set_linear_algebra_threads(settings.solver.linear_algebra_threads)
    if settings.solver.reuse_freed_memory:
        reuse_freed_memory()
    solver = ca.nlpsol("static_optimization", "ipopt", nlp, options)
    b = rhs.ravel()
    solution = solver(
        x0=np.r_[np.full(n * M, 0.1), np.zeros(n * K)],
        lbx=np.r_[a_lower.ravel(), np.full(n * K, -settings.reserve_control_limit)],
        ubx=np.r_[np.ones(n * M), np.full(n * K, settings.reserve_control_limit)],
        lbg=b,
        ubg=b,
    )
    stats = solver.stats()
    values = np.array(solution["x"]).ravel()
    return (
        values[: n * M].reshape(n, M),
        values[n * M :].reshape(n, K),
        bool(stats["success"]),
        str(stats["return_status"]),
        int(stats["iter_count"]),
    )


def static_optimization_solution(trial: Trial, settings: Settings | None = None) -> Solution:
    """Static optimization of the trial's cycle as a ``Solution`` (writable, reportable).

    Solved at the trial's data samples inside the window, activations bounded by
    [``settings.activation_lower_bound``, 1] as in the dynamic problem (0.01 by default, as
    OpenSim's DeGrooteFregly2016Muscle and MocoInverse; 0 gives the paper's [0, 1]);
    excitations equal activations (no activation dynamics), fiber lengths and velocities are
    the rigid-tendon ones, and the formulation is reported as 'static-optimization'.
    """
    import pandas as pd

    trial, settings = checked_arguments("static_optimization_solution", trial, settings)
    start, end = trial.cycle_s
    time = trial.time_s[(trial.time_s >= start - 1e-9) & (trial.time_s <= end + 1e-9)]
    started = _time.perf_counter()
    cpu_started = _time.process_time()
    inputs = trial.splines().evaluate(time)
    so = solve_static_optimization(
        trial, settings, inputs=inputs, activation_lower_bound=settings.activation_lower_bound
    )
    index = pd.Index(time, name="time")
    muscles, coordinates = list(trial.muscle_names), list(trial.coordinate_names)

    def table(values, columns):
        return pd.DataFrame(np.asarray(values), index=index, columns=columns)

    fm0 = np.array([m.max_isometric_force_N for m in trial.muscles])
    forces_N = so.tendon_forces_normalized * fm0[None, :]
    muscle_moments = np.einsum("nmk,nm->nk", inputs.moment_arms_m, forces_N)
    data = settings.model_dump(mode="json")
    # what this solve did instead of the settings' formulation and transcription
    data.update(formulation="static-optimization", transcription="none (every sample)")
    # the dynamic problem's objective is a time integral; so is this one (the trapezoidal rule
    # over the frames' times), on its scale, though the dynamic one also covers the padding,
    # costs excitations and adds uF / uv; the sum over frames is kept in info
    per_frame = (np.sum(so.activations**2, axis=1)
                 + settings.reserve_weight * np.sum(so.reserve_controls**2, axis=1))
    integral = (float(np.sum(0.5 * (per_frame[1:] + per_frame[:-1]) * np.diff(time)))
                if len(time) > 1 else float(per_frame.sum()))
    solution = Solution(
        trial_name=trial.name,
        formulation="static-optimization",
        transcription="none (every sample)",
        converged=so.converged,
        status=so.status,
        iterations=so.iterations,
        objective=integral,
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
        info={"window_s": [start, end], "frames": len(time),
              "objective_sum_over_frames": so.objective},
    )
    return noted(solution, trial, settings, static_optimization=True)
