"""The muscle redundancy problem transcribed into a nonlinear program (NLP).

Optimal control problem (De Groote et al. 2016, eqs. 1-17), for M muscles and K coordinates:

    minimize   integral of  sum_m e_m^2 + w sum_k eT_k^2 (+ w_u sum_m u_m^2)  dt
    subject to da/dt = activation dynamics (eq. 2)
               contraction dynamics of the chosen formulation (F1-F4; none for a rigid tendon)
               sum_m d_mk FT_m + Tmax eT_k = T_ID,k               (eq. 11, every collocated node)
               Hill equilibrium residual = 0                      (F3, F4 only)
               bounds of method.md 1.6, plus the other state's bounds turned into
               time-varying bounds of the state (see ``bounds``), so that all formulations
               share one feasible set; initial and final states free.

Decision vector, in this order (column-major blocks, so each block runs node by node):

    X  (n_states, n_nodes)        rows: a_1..a_M, then s_1..s_M  (s = F~T for F1/F3,
                                  l~M for F2/F4; absent for a rigid tendon)
    U  (n_controls, n_collocated) rows: e_1..e_M, then u_1..u_M (uF for F3, uv for F4;
                                  absent otherwise), then eT_1..eT_K

Constraints g, in this order:

    defects     (n_states, n_defects)   X S^T - F(X, U) D^T = 0 (D includes the interval
                                        lengths; see ``CollocationGrid``)
    equilibrium (M, n_collocated)       Hill equilibrium = 0 (F3: force residual / FM0;
                                        F4: tendon-length residual, see musculotendon)
    moments     (K, n_collocated)       (sum_m d_mk FM0_m F~T_m + Tmax eT_k - T_ID,k) / Tmax = 0
    initial     (M,)                    a(t0) - e(first collocated node) = 0, only when
                                        ``Settings.initial_activation`` asks for it

The point-wise model is one CasADi function of (x, u, data) built once from SX symbols and
mapped over the collocated nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..physics import musculotendon as mt
from ..physics.activation import ActivationDynamics
from ..physics.curves import CurveSet, adjusted_curves
from ..problem.formulation import Formulation
from ..problem.settings import Settings
from ..problem.trial import Trial, TrialInputs
from . import make_grid
from .bounds import control_bounds, state_bounds
from .grid import CollocationGrid


def curves_for(settings: Settings) -> CurveSet:
    return adjusted_curves(
        CurveSet.named(settings.curve_set),
        ignore_passive=settings.ignore_passive_fiber_force,
        active_width_scale=settings.active_force_width_scale,
    )


def activation_for(settings: Settings) -> ActivationDynamics:
    return ActivationDynamics(
        settings.activation_time_constant_s,
        settings.deactivation_time_constant_s,
        settings.activation_smoothing,
    )


def muscle_parameters_for(
    trial: Trial, settings: Settings, curves: CurveSet
) -> mt.MuscleParameters:
    muscles = trial.muscles
    if settings.tendon_stiffness is not None:
        muscles = [
            m
            if m.tendon_stiffness is not None
            else m.with_changes(tendon_stiffness=settings.tendon_stiffness)
            for m in muscles
        ]
    return mt.MuscleParameters.from_muscles(muscles, curves)


@dataclass
class PointModel:
    """The model at one time point as CasADi functions of (x, u, data).

    data = [lMT (M), vMT (M), moment arms (M*K, muscle-major), T_ID (K)]. Moment arms outside
    ``moment_arm_pattern`` are structural zeros: the model is only valid for data that are zero
    there (``build_nlp`` builds the pattern from its own node data). ``muscle_kernel`` is the
    same equations for one muscle with its parameters as inputs (``build_muscle_kernel``), from
    which ``derivatives`` assembles the NLP's Jacobian and Hessian.
    """

    constraints: ca.Function  # (x, u, data) -> (xdot, equilibrium, moments)
    integrand: ca.Function  # (x, u, data) -> cost integrand
    outputs: ca.Function  # (x, u, data) -> (F~T, l~M, v~M)
    n_muscles: int
    n_coordinates: int
    n_states: int
    n_controls: int
    n_extra: int
    muscle_kernel: ca.Function
    moment_arm_pattern: np.ndarray  # (M, K) bool


def muscle_equations(formulation, curves, activation, params, a, s, e, extra, lMT, vMT):
    """(xdot = (da/dt, ds/dt), equilibrium residual, MusculotendonState) of the formulation, for
    SX vectors of muscles (one entry per muscle; s and extra empty where the formulation has
    none)."""
    adot = activation.derivative(e, a)
    equilibrium = ca.SX(0, 1)
    if formulation is Formulation.TENDON_FORCE_EXPLICIT:
        sdot, state = mt.tendon_force_explicit(curves, params, a, s, lMT, vMT)
    elif formulation is Formulation.FIBER_LENGTH_EXPLICIT:
        sdot, state = mt.fiber_length_explicit(curves, params, a, s, lMT, vMT)
    elif formulation is Formulation.TENDON_FORCE_IMPLICIT:
        equilibrium, state = mt.tendon_force_implicit(curves, params, a, s, extra, lMT, vMT)
        sdot = mt.TENDON_FORCE_RATE_SCALE_PER_S * extra
    elif formulation is Formulation.FIBER_LENGTH_IMPLICIT:
        equilibrium, state = mt.fiber_length_implicit(curves, params, a, s, extra, lMT)
        sdot = params.max_contraction_velocity_m_per_s / params.optimal_fiber_length_m * extra
    else:
        state = mt.rigid_tendon(curves, params, a, lMT, vMT)
        sdot = ca.SX(0, 1)
    return ca.vertcat(adot, sdot), equilibrium, state


#: order of the per-muscle parameters of ``build_muscle_kernel`` (``MuscleParameters`` fields)
KERNEL_PARAMETERS = (
    "max_isometric_force_N",
    "optimal_fiber_length_m",
    "tendon_slack_length_m",
    "fiber_width_m",
    "max_contraction_velocity_m_per_s",
    "tendon_stiffness",
)


def build_muscle_kernel(
    formulation: Formulation, curves: CurveSet, activation: ActivationDynamics, settings: Settings
) -> ca.Function:
    """One muscle at one node, its parameters an input: the same equations as the point model,
    for code that does not depend on the model (compiled once, mapped over muscles and nodes).

    muscle_kernel(z, geometry, parameters) -> (xdot, equilibrium, tendon_force, integrand) with
    z = (a, s, e, extra) (s and extra only where the formulation has them), geometry =
    (lMT (m), vMT (m/s)), parameters in ``KERNEL_PARAMETERS`` order; tendon_force is F~T
    (normalized) and integrand e^2 (+ w_u extra^2), without the reserves.
    """
    n_state = 1 + int(formulation.has_contraction_state)
    n_extra = int(formulation.is_implicit)
    z = ca.SX.sym("z", n_state + 1 + n_extra)
    geometry = ca.SX.sym("geometry", 2)
    q = ca.SX.sym("parameters", len(KERNEL_PARAMETERS))
    params = mt.MuscleParameters(**{name: q[i] for i, name in enumerate(KERNEL_PARAMETERS)})
    a, s = z[0], z[1:n_state]
    e, extra = z[n_state], z[n_state + 1 :]
    xdot, equilibrium, state = muscle_equations(
        formulation, curves, activation, params, a, s, e, extra, geometry[0], geometry[1]
    )
    integrand = e**2
    if n_extra and settings.extra_control_weight > 0:
        integrand += settings.extra_control_weight * ca.sumsqr(extra)
    return ca.Function(
        "muscle_kernel",
        [z, geometry, q],
        [xdot, equilibrium, state.normalized_tendon_force, integrand],
        ["z", "geometry", "parameters"],
        ["xdot", "equilibrium", "tendon_force", "integrand"],
    )


def build_point_model(
    formulation: Formulation,
    curves: CurveSet,
    activation: ActivationDynamics,
    params: mt.MuscleParameters,
    settings: Settings,
    n_coordinates: int,
    moment_arm_pattern: np.ndarray | None = None,
) -> PointModel:
    """The point model; ``moment_arm_pattern`` (M, K) bool: the (muscle, coordinate) pairs whose
    moment arm can be nonzero; the others are structural zeros of the moment rows (None: all
    pairs)."""
    M, K = len(params.max_isometric_force_N), n_coordinates
    has_state = formulation.has_contraction_state
    n_extra = M if formulation.is_implicit else 0
    n_states = M * (2 if has_state else 1)
    n_controls = M + n_extra + K
    x = ca.SX.sym("x", n_states)
    u = ca.SX.sym("u", n_controls)
    data = ca.SX.sym("data", 2 * M + M * K + K)
    a, s = x[:M], x[M:]
    e, extra, reserve = u[:M], u[M : M + n_extra], u[M + n_extra :]
    lMT, vMT = data[:M], data[M : 2 * M]
    arms = ca.reshape(data[2 * M : 2 * M + M * K], K, M).T  # (M, K)
    if moment_arm_pattern is not None:
        rows, cols = np.nonzero(np.asarray(moment_arm_pattern, dtype=bool).reshape(M, K))
        arms = arms * ca.DM(ca.Sparsity.triplet(M, K, rows.tolist(), cols.tolist()), 1.0)
    moments_id = data[2 * M + M * K :]

    xdot, equilibrium, state = muscle_equations(
        formulation, curves, activation, params, a, s, e, extra, lMT, vMT
    )
    tendon_force_N = params.max_isometric_force_N * state.normalized_tendon_force
    moments = (
        ca.mtimes(arms.T, tendon_force_N) + settings.reserve_scale_Nm * reserve - moments_id
    ) / (settings.reserve_scale_Nm)
    integrand = ca.sumsqr(e) + settings.reserve_weight * ca.sumsqr(reserve)
    if n_extra and settings.extra_control_weight > 0:
        integrand += settings.extra_control_weight * ca.sumsqr(extra)
    constraints = ca.Function(
        "point_constraints",
        [x, u, data],
        [xdot, equilibrium, moments],
        ["x", "u", "data"],
        ["xdot", "equilibrium", "moments"],
    )
    integrand_function = ca.Function(
        "point_integrand", [x, u, data], [integrand], ["x", "u", "data"], ["integrand"]
    )
    outputs = ca.Function(
        "point_outputs",
        [x, u, data],
        [
            state.normalized_tendon_force,
            state.normalized_fiber_length,
            state.normalized_fiber_velocity,
        ],
        ["x", "u", "data"],
        ["tendon_force", "fiber_length", "fiber_velocity"],
    )
    pattern = (
        np.ones((M, K), dtype=bool)
        if moment_arm_pattern is None
        else np.asarray(moment_arm_pattern, dtype=bool).reshape(M, K)
    )
    return PointModel(
        constraints,
        integrand_function,
        outputs,
        M,
        K,
        n_states,
        n_controls,
        n_extra,
        build_muscle_kernel(formulation, curves, activation, settings),
        pattern,
    )


def sparse_dm(matrix) -> ca.DM:
    """A SciPy sparse matrix as a CasADi DM, through its CSC arrays (7x faster than
    ``ca.DM(matrix)`` on the Jacobian's gather matrix of a 3D leg)."""
    csc = matrix.tocsc()
    csc.sort_indices()
    pattern = ca.Sparsity(
        csc.shape[0], csc.shape[1], csc.indptr.tolist(), csc.indices.tolist()
    )
    return ca.DM(pattern, np.asarray(csc.data, dtype=float))


def pack_data(inputs: TrialInputs) -> np.ndarray:
    """Point data as columns: (2M + M K + K, n_times)."""
    n = len(inputs.time_s)
    arms = inputs.moment_arms_m.reshape(n, -1)  # muscle-major: m*K + k
    return np.hstack([inputs.lengths_m, inputs.velocities_m_per_s, arms, inputs.moments_Nm]).T


@dataclass
class MuscleRedundancyNLP:
    """The NLP of one trial: symbols, bounds and the layout needed to unpack a solution.

    ``nlp`` is the CasADi problem dictionary {x, f, g}; ``lbw``/``ubw`` the variable bounds,
    ``lbg``/``ubg`` the constraint bounds (all zero); ``grid`` the collocation grid.
    """

    trial: Trial
    settings: Settings
    grid: CollocationGrid
    model: PointModel
    params: mt.MuscleParameters
    curves: CurveSet
    activation: ActivationDynamics
    node_inputs: TrialInputs
    node_data: np.ndarray
    nlp: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    padded_window_s: tuple[float, float]
    initial_activation_fixed: bool = False
    #: data samples added before and after the window (fewer than asked where the data end)
    padding_added_samples: tuple[int, int] = (0, 0)
    #: data samples of padding asked for at each end (``Settings.padding_samples_for``)
    padding_asked_samples: int = 0

    def is_as_built(self) -> bool:
        """False once the CasADi problem's cost or constraints were replaced (the escape
        hatch): the node-wise derivatives then no longer apply."""
        return self.nlp["f"] is self._built[0] and self.nlp["g"] is self._built[1]

    def __post_init__(self) -> None:
        self._built = (self.nlp["f"], self.nlp["g"])

    @property
    def n_state_values(self) -> int:
        return self.model.n_states * self.grid.n_nodes

    def unpack(self, w) -> tuple[np.ndarray, np.ndarray]:
        """(X (n_states, n_nodes), U (n_controls, n_collocated)) from a decision vector."""
        w = np.asarray(w, dtype=float).ravel()
        nx = self.n_state_values
        X = w[:nx].reshape(self.grid.n_nodes, self.model.n_states).T
        U = w[nx:].reshape(self.grid.n_collocated, self.model.n_controls).T
        return X, U

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.r_[np.asarray(X).T.ravel(), np.asarray(U).T.ravel()]

    def evaluate_outputs(self, X: np.ndarray, U: np.ndarray) -> dict[str, np.ndarray]:
        """F~T, l~M, v~M at the collocated nodes, each (M, n_collocated)."""
        mapped = self.model.outputs.map(self.grid.n_collocated)
        data = self.node_data[:, self.grid.collocated]
        ft, lm, vm = mapped(X[:, self.grid.collocated], U, data)
        return {
            "tendon_force": np.array(ft),
            "fiber_length": np.array(lm),
            "fiber_velocity": np.array(vm),
        }


def build_nlp(trial: Trial, settings: Settings) -> MuscleRedundancyNLP:
    """Transcribe the trial's optimal control problem with the settings' scheme and mesh."""
    formulation = Formulation(settings.formulation)
    curves = curves_for(settings)
    activation = activation_for(settings)
    params = muscle_parameters_for(trial, settings, curves)
    padding = settings.padding_samples_for(trial.sample_interval_s)
    (start, end), padded_before, padded_after = trial.padded_window_s(padding)
    fix_initial = settings.initial_activation == "equals-excitation" or (
        settings.initial_activation == "auto" and padded_before < max(padding, 1)
    )
    n_intervals = settings.number_of_intervals(end - start)
    grid = make_grid(
        settings.transcription, np.linspace(start, end, n_intervals + 1), settings.radau_degree
    )
    inputs = trial.splines().evaluate(grid.node_times_s)
    data = pack_data(inputs)
    # a muscle whose moment arm about a coordinate is zero at every node (it does not cross
    # that joint) is left out of that moment row: about half the pairs of a leg, and without
    # them the KKT system couples fewer muscles (less fill in the factorization)
    model = build_point_model(
        formulation,
        curves,
        activation,
        params,
        settings,
        len(trial.coordinate_names),
        moment_arm_pattern=np.any(inputs.moment_arms_m != 0, axis=0),
    )

    M, K = model.n_muscles, model.n_coordinates
    X = ca.MX.sym("X", model.n_states, grid.n_nodes)
    U = ca.MX.sym("U", model.n_controls, grid.n_collocated)
    # cost and constraints mapped separately: IPOPT evaluates them separately
    collocated_data = ca.DM(data[:, grid.collocated])
    xdot, equilibrium, moments = model.constraints.map(grid.n_collocated)(
        X[:, grid.collocated], U, collocated_data
    )
    integrand = model.integrand.map(grid.n_collocated)(X[:, grid.collocated], U, collocated_data)
    defects = ca.mtimes(X, sparse_dm(grid.state_matrix.T)) - ca.mtimes(
        xdot, sparse_dm(grid.derivative_matrix.T)
    )
    cost = ca.mtimes(integrand, ca.DM(grid.quadrature_weights_s))
    g = ca.vertcat(ca.vec(defects), ca.vec(equilibrium), ca.vec(moments))
    w = ca.vertcat(ca.vec(X), ca.vec(U))

    # bounds, node by node
    lbx, ubx = state_bounds(formulation, settings, trial, params, curves, inputs)
    lbu, ubu = control_bounds(formulation, settings, M, K)
    lbw = np.r_[lbx.T.ravel(), np.tile(lbu, grid.n_collocated)]
    ubw = np.r_[ubx.T.ravel(), np.tile(ubu, grid.n_collocated)]
    lbg, ubg = np.zeros(g.shape[0]), np.zeros(g.shape[0])
    if fix_initial:
        # a(t0) = e at the first collocated node (MocoInverse's endpoint constraint): without
        # padding, a free initial activation produces force at no cost in the cost function
        g = ca.vertcat(g, X[:M, 0] - U[:M, 0])
        lbg, ubg = np.r_[lbg, np.zeros(M)], np.r_[ubg, np.zeros(M)]
    return MuscleRedundancyNLP(
        trial=trial,
        settings=settings,
        grid=grid,
        model=model,
        params=params,
        curves=curves,
        activation=activation,
        node_inputs=inputs,
        node_data=data,
        nlp={"x": w, "f": cost, "g": g},
        lbw=lbw,
        ubw=ubw,
        lbg=lbg,
        ubg=ubg,
        padded_window_s=(start, end),
        initial_activation_fixed=fix_initial,
        padding_added_samples=(padded_before, padded_after),
        padding_asked_samples=padding,
    )
