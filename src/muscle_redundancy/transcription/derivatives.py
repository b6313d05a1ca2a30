"""Exact first and second derivatives of the NLP, assembled from one muscle at one node.

Only the point model is nonlinear, and each collocated node j owns its variables
z_j = (states at that node, controls u_j) alone: the defects are linear in the states and in
the point derivatives xdot_j, and the first Radau node of an interval carries no nonlinear
term. Within a node the muscles are separate too: muscle m's equations involve only its own
z_jm = (a, s, e, extra) and its geometry, and the moment rows are linear in each muscle's F~T.
So every derivative IPOPT asks for is a fixed linear image of the derivatives of one muscle's
kernel (``nlp.build_muscle_kernel``, its parameters an input), evaluated at every (node,
muscle) pair by one mapped CasADi function, compiled to C once per machine
(``compiled``):

* constraint Jacobian: d g / d w = C + A vec(J_11 .. J_nM), with J_jm = d(xdot, eq, F~T)_jm /
  dz_jm, C the constant part (the state matrix of the defects, the reserves' columns of the
  moment rows, the tied initial activation) and A a sparse matrix holding
  -derivative_matrix[d, j] for the defect rows, 1 for the pair's own equilibrium row and
  arm_jmk FM0_m / Tmax for the moment rows;
* cost gradient: d f / d w = sum_j w_j d integrand_j / dz_j, scattered into z_j's indices
  (from one node's function: it is cheap);
* Hessian of the Lagrangian: block diagonal in the z_jm (plus the reserves' constant
  diagonal), each block the Hessian of

      L_jm = sigma w_j integrand_jm - mu_jm . xdot_jm + lam_eq_jm eq_jm + psi_jm F~T_jm
             (mu = Lambda_defects @ derivative_matrix, psi_jm = sum_k lam_mom_jk arm_jmk FM0_m
             / Tmax).

Assembling these from the mapped kernels avoids expanding the whole NLP into scalar expressions
(seconds for a few muscles, minutes for many), keeps each evaluation a tight loop, and makes the
compiled code independent of the model; CasADi's own derivatives of the mapped NLP are the same
numbers (tested), several times slower to evaluate. Signatures are IPOPT's callbacks in CasADi
(``grad_f``, ``jac_g``, ``hess_lag`` options of ``nlpsol``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy import sparse

from .compiled import compiled
from .nlp import KERNEL_PARAMETERS, MuscleRedundancyNLP, sparse_dm


def _check_as_built(problem: MuscleRedundancyNLP) -> None:
    if not problem.is_as_built():
        raise ValueError(
            "the NLP's cost or constraints were changed after build_nlp; "
            "the assembled derivatives do not apply (let CasADi derive them)"
        )


def node_variable_indices(problem: MuscleRedundancyNLP) -> np.ndarray:
    """(n_collocated, n_states + n_controls): the index in w of each entry of z_j."""
    model, grid = problem.model, problem.grid
    nx, nu = model.n_states, model.n_controls
    n_state_values = nx * grid.n_nodes
    return np.hstack(
        [
            grid.collocated[:, None] * nx + np.arange(nx)[None, :],
            n_state_values + np.arange(grid.n_collocated)[:, None] * nu + np.arange(nu)[None, :],
        ]
    )


def _node_values(problem: MuscleRedundancyNLP, w: ca.MX) -> ca.MX:
    """Z = (n_states + n_controls, n_collocated): the z_j side by side."""
    model, grid = problem.model, problem.grid
    n_state_values = model.n_states * grid.n_nodes
    X = ca.reshape(w[:n_state_values], model.n_states, grid.n_nodes)
    U = ca.reshape(w[n_state_values:], model.n_controls, grid.n_collocated)
    return ca.vertcat(X[:, grid.collocated], U)


def _csc_pattern(n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray):
    """Unique (row, col) pairs in CSC order, their Sparsity, and each pair's position."""
    keys = cols.astype(np.int64) * n_rows + rows
    unique, position = np.unique(keys, return_inverse=True)
    pattern = ca.Sparsity.triplet(
        n_rows, n_cols, (unique % n_rows).tolist(), (unique // n_rows).tolist()
    )
    return pattern, position, len(unique)


#: pairs per call of the compiled kernel: one call per pair costs about as much as a rigid
#: tendon's kernel itself, so the compiled code loops over a chunk of pairs
PAIRS_PER_CALL = 64


class _MuscleLayout:
    """Where each (collocated node j, muscle m) pair of the per-muscle kernel sits in the NLP.

    Pairs are numbered p = j M + m. ``index`` (n_z, n_pairs): the position in w of each kernel
    input z = (a, s, e, extra); ``geometry`` (2, n_pairs): lMT, vMT; ``parameters`` (6,
    n_pairs); ``moments``: the sparse (K n_collocated, n_pairs) map from the pairs' F~T to the
    moment rows, arm FM0 / Tmax (structural nonzeros: every pair in the moment-arm pattern).
    """

    def __init__(self, problem: MuscleRedundancyNLP):
        model, grid = problem.model, problem.grid
        nx, nu, nc, M, K = (model.n_states, model.n_controls, grid.n_collocated,
                            model.n_muscles, model.n_coordinates)
        n_state_values = nx * grid.n_nodes
        nodes = grid.collocated[:, None]
        controls = n_state_values + np.arange(nc)[:, None] * nu
        m = np.arange(M)[None, :]
        entries = [nodes * nx + m]
        if model.n_states > M:
            entries.append(nodes * nx + M + m)
        entries.append(controls + m)
        if model.n_extra:
            entries.append(controls + M + m)
        self.index = np.stack([e.ravel() for e in entries])
        self.n_pairs = nc * M
        self.n_padded = -(-self.n_pairs // PAIRS_PER_CALL) * PAIRS_PER_CALL
        inputs = problem.node_inputs
        self.geometry = np.vstack([inputs.lengths_m[grid.collocated].ravel(),
                                   inputs.velocities_m_per_s[grid.collocated].ravel()])
        self.parameters = np.tile(
            np.vstack([np.broadcast_to(getattr(problem.params, f), (M,))
                       for f in KERNEL_PARAMETERS]), (1, nc))
        arms = inputs.moment_arms_m[grid.collocated]  # (nc, M, K)
        # the point model's pattern (the g it built): structural nonzeros at every node
        j, mm, k = np.nonzero(np.broadcast_to(model.moment_arm_pattern, arms.shape))
        scale = problem.params.max_isometric_force_N / problem.settings.reserve_scale_Nm
        self.moment_rows, self.moment_pairs = j * K + k, j * M + mm
        self.moment_coefficients = arms[j, mm, k] * np.broadcast_to(scale, (M,))[mm]
        self.moments = sparse.csc_matrix(
            (self.moment_coefficients, (self.moment_rows, self.moment_pairs)),
            shape=(K * nc, self.n_pairs))
        self.reserves = (controls + M + model.n_extra + np.arange(K)[None, :]).ravel()  # j K + k


def _mapped_over_pairs(problem: MuscleRedundancyNLP, kernel: ca.Function, layout: _MuscleLayout):
    """The kernel over every pair: compiled in chunks of PAIRS_PER_CALL pairs (the last chunk
    padded with copies of the last pair, whose outputs are ignored)."""
    chunk = kernel.map(PAIRS_PER_CALL)
    if problem.settings.solver.compiled_derivatives:
        chunk = compiled(chunk)
    return chunk.map(layout.n_padded // PAIRS_PER_CALL)


def _padded(values, n_padded: int):
    """Columns padded to n_padded with copies of the last one (NumPy arrays or MX)."""
    pad = n_padded - values.shape[1]
    if isinstance(values, np.ndarray):
        return ca.DM(np.hstack([values, np.repeat(values[:, -1:], pad, axis=1)]))
    return ca.horzcat(values, ca.repmat(values[:, -1], 1, pad)) if pad else values


def _kernel_inputs(layout: _MuscleLayout, w: ca.MX) -> list:
    n_z = layout.index.shape[0]
    Z = ca.reshape(w[layout.index.T.ravel().tolist()], n_z, layout.n_pairs)
    return [_padded(v, layout.n_padded) for v in (Z, layout.geometry, layout.parameters)]


def jacobian_of_constraints(problem: MuscleRedundancyNLP) -> ca.Function:
    """IPOPT's ``jac_g``: (x, p) -> (g, d g / d x), from the per-muscle kernel mapped over all
    (node, muscle) pairs (compiled, see ``compiled``)."""
    _check_as_built(problem)
    model, grid = problem.model, problem.grid
    nx, nc, M, K = model.n_states, grid.n_collocated, model.n_muscles, model.n_coordinates
    n_eq = model.n_extra
    n_w = problem.nlp["x"].shape[0]
    n_g = problem.nlp["g"].shape[0]
    n_state_values = nx * grid.n_nodes
    n_defects = grid.state_matrix.shape[0]
    layout = _MuscleLayout(problem)
    kernel = model.muscle_kernel
    z = ca.SX.sym("z", kernel.size1_in(0))
    geometry, q = ca.SX.sym("geometry", 2), ca.SX.sym("parameters", kernel.size1_in(2))
    xdot, eq, ft, _ = kernel(z, geometry, q)
    values = ca.vertcat(xdot, eq, ft)
    jac = ca.jacobian(values, z)
    node = _mapped_over_pairs(problem, ca.Function("muscle_constraint_jacobian",
                                                   [z, geometry, q], [values, jac]), layout)
    rows_local, cols_local = (np.array(v, dtype=np.int64) for v in jac.sparsity().get_triplet())
    nnz_local = len(rows_local)
    n_xdot = xdot.shape[0]
    pairs = np.arange(layout.n_pairs)
    muscle, node_of = pairs % M, pairs // M

    rows, cols, sources, coefficients = [], [], [], []
    # defect rows d nx + (c M + m): -derivative_matrix[d, j] d xdot_c / d z of pair (j, m)
    derivative = sparse.coo_matrix(grid.derivative_matrix)  # entries (d, j)
    for t in np.flatnonzero(rows_local < n_xdot):
        p = derivative.col[:, None] * M + np.arange(M)[None, :]  # (n_entries, M)
        rows.append((derivative.row[:, None] * nx + rows_local[t] * M + np.arange(M)).ravel())
        cols.append(layout.index[cols_local[t], p].ravel())
        sources.append((p * nnz_local + t).ravel())
        coefficients.append(np.repeat(-derivative.data, M))
    # equilibrium rows of pair (j, m): its own derivatives
    for t in np.flatnonzero((rows_local >= n_xdot) & (rows_local < n_xdot + (n_eq > 0))):
        rows.append(nx * n_defects + node_of * n_eq + muscle)
        cols.append(layout.index[cols_local[t], pairs])
        sources.append(pairs * nnz_local + t)
        coefficients.append(np.ones(layout.n_pairs))
    # moment rows: arm FM0 / Tmax times d F~T / d z of every pair in the moment-arm pattern
    for t in np.flatnonzero(rows_local == values.shape[0] - 1):
        rows.append(nx * n_defects + n_eq * nc + layout.moment_rows)
        cols.append(layout.index[cols_local[t], layout.moment_pairs])
        sources.append(layout.moment_pairs * nnz_local + t)
        coefficients.append(layout.moment_coefficients)
    # constant part: the state matrix of the defects, the reserves, the tied initial activation
    state_matrix = sparse.coo_matrix(grid.state_matrix)
    const_rows = [(state_matrix.row[:, None] * nx + np.arange(nx)[None, :]).ravel(),
                  nx * n_defects + n_eq * nc + np.arange(K * nc)]
    const_cols = [(state_matrix.col[:, None] * nx + np.arange(nx)[None, :]).ravel(),
                  layout.reserves]
    const_values = [np.repeat(state_matrix.data, nx), np.ones(K * nc)]
    if problem.initial_activation_fixed:
        first = n_g - M
        const_rows += [first + np.arange(M)] * 2
        const_cols += [np.arange(M), n_state_values + np.arange(M)]
        const_values += [np.ones(M), -np.ones(M)]

    rows_v, cols_v = np.concatenate(rows), np.concatenate(cols)
    rows_c, cols_c = np.concatenate(const_rows), np.concatenate(const_cols)
    pattern, position, n_nz = _csc_pattern(n_g, n_w, np.r_[rows_v, rows_c], np.r_[cols_v, cols_c])
    n_v = len(rows_v)
    gather = sparse.csc_matrix(
        (np.concatenate(coefficients), (position[:n_v], np.concatenate(sources))),
        shape=(n_nz, layout.n_padded * nnz_local),
    )
    constant = np.bincount(position[n_v:], weights=np.concatenate(const_values), minlength=n_nz)

    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 0)
    pair_values, pair_jacobians = node(*_kernel_inputs(layout, w))
    pair_values = pair_values[:, : layout.n_pairs]
    nonzeros = ca.mtimes(sparse_dm(gather), pair_jacobians.nz[:]) + ca.DM(constant)
    g = _assemble_constraints(problem, w, _node_values_from_pairs(problem, layout, w,
                                                                  pair_values))
    return ca.Function(
        "nlp_jac_g", [w, p], [g, ca.MX(pattern, nonzeros)], ["x", "p"], ["g", "jac_g_x"]
    )


def _node_values_from_pairs(problem, layout: _MuscleLayout, w: ca.MX, pair_values: ca.MX):
    """(xdot, equilibrium, moments) node by node, (n_states + n_eq + K, n_collocated), from the
    pairs' kernel values (xdot components, equilibrium, F~T)."""
    model, grid = problem.model, problem.grid
    M, K, nc, nu = model.n_muscles, model.n_coordinates, grid.n_collocated, model.n_controls
    n_rows = pair_values.shape[0]
    per_node = [ca.reshape(pair_values[r, :], M, nc) for r in range(n_rows - 1)]
    n_state_values = model.n_states * grid.n_nodes
    U = ca.reshape(w[n_state_values:], nu, nc)
    reserves = U[M + model.n_extra :, :]
    torque = ca.DM(problem.node_inputs.moments_Nm[grid.collocated].T
                   / problem.settings.reserve_scale_Nm)
    moments = ca.reshape(ca.mtimes(sparse_dm(layout.moments), pair_values[n_rows - 1, :].T),
                         K, nc) + reserves - torque
    return ca.vertcat(*per_node, moments)


def _assemble_constraints(problem: MuscleRedundancyNLP, w: ca.MX, node_values: ca.MX) -> ca.MX:
    """g (as ``build_nlp`` orders it) from the mapped node constraint values."""
    model, grid = problem.model, problem.grid
    nx, M, n_eq = model.n_states, model.n_muscles, model.n_extra
    n_state_values = nx * grid.n_nodes
    X = ca.reshape(w[:n_state_values], nx, grid.n_nodes)
    xdot = node_values[:nx, :]
    defects = ca.mtimes(X, sparse_dm(grid.state_matrix.T)) - ca.mtimes(
        xdot, sparse_dm(grid.derivative_matrix.T)
    )
    parts = [
        ca.vec(defects),
        ca.vec(node_values[nx : nx + n_eq, :]),
        ca.vec(node_values[nx + n_eq :, :]),
    ]
    if problem.initial_activation_fixed:
        U = ca.reshape(w[n_state_values:], model.n_controls, grid.n_collocated)
        parts.append(X[:M, 0] - U[:M, 0])
    return ca.vertcat(*parts)


def gradient_of_cost(problem: MuscleRedundancyNLP) -> ca.Function:
    """IPOPT's ``grad_f``: (x, p) -> (f, d f / d x), from the mapped node gradient."""
    _check_as_built(problem)
    model, grid = problem.model, problem.grid
    nx, nu, nc = model.n_states, model.n_controls, grid.n_collocated
    n_w = problem.nlp["x"].shape[0]
    z = ca.SX.sym("z", nx + nu)
    data = ca.SX.sym("data", problem.node_data.shape[0])
    integrand = model.integrand(z[:nx], z[nx:], data)
    gradient = ca.gradient(integrand, z)
    node = ca.Function("node_cost_gradient", [z, data], [integrand, gradient])
    local = np.array(gradient.sparsity().get_triplet()[0], dtype=np.int64)
    index = node_variable_indices(problem)
    weights = grid.quadrature_weights_s
    rows = index[:, local].ravel()  # each w entry belongs to one z_j: no sums needed
    pattern = ca.Sparsity.triplet(n_w, 1, rows.tolist(), [0] * len(rows))
    order = np.argsort(rows, kind="stable")
    scale = np.repeat(weights, len(local))

    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 0)
    values, gradients = node.map(nc)(
        _node_values(problem, w), ca.DM(problem.node_data[:, grid.collocated])
    )
    f = ca.mtimes(values, ca.DM(weights))
    nonzeros = gradients.nz[:] * ca.DM(scale)
    gradient_w = ca.densify(ca.MX(pattern, nonzeros[order.tolist()]))
    return ca.Function("nlp_grad_f", [w, p], [f, gradient_w], ["x", "p"], ["f", "grad_f_x"])


def hessian_of_lagrangian(problem: MuscleRedundancyNLP) -> ca.Function:
    """IPOPT's ``hess_lag``: (x, p, lam_f, lam_g) -> upper triangle of the Hessian of the
    Lagrangian. It is block diagonal in the (node, muscle) pairs (the moment rows are linear in
    each muscle's F~T, the cost separable), plus the reserves' constant diagonal; each block is
    the Hessian of the kernel's

        L = sigma w_j integrand - mu . xdot + lam_eq eq + psi F~T,
        mu = Lambda_defects @ derivative_matrix, psi = sum_k lam_mom_k arm_k FM0 / Tmax.
    """
    _check_as_built(problem)
    model, grid = problem.model, problem.grid
    nx, nc, M, K = model.n_states, grid.n_collocated, model.n_muscles, model.n_coordinates
    n_eq = model.n_extra
    layout = _MuscleLayout(problem)
    kernel = model.muscle_kernel
    z = ca.SX.sym("z", kernel.size1_in(0))
    geometry, q = ca.SX.sym("geometry", 2), ca.SX.sym("parameters", kernel.size1_in(2))
    xdot, eq, ft, integrand = kernel(z, geometry, q)
    n_xdot = xdot.shape[0]
    weights = ca.SX.sym("weights", 1 + n_xdot + eq.shape[0] + 1)  # sigma w, mu, lam_eq, psi
    lagrangian = (weights[0] * integrand - ca.dot(weights[1 : 1 + n_xdot], xdot)
                  + weights[-1] * ft)
    if eq.shape[0]:
        lagrangian += weights[1 + n_xdot] * eq
    block = ca.triu(ca.hessian(lagrangian, z)[0])
    node_hessian = _mapped_over_pairs(problem, ca.Function("muscle_hessian",
                                                           [z, geometry, q, weights], [block]),
                                      layout)
    rows_local, cols_local = (np.array(v) for v in block.sparsity().get_triplet())
    n_w = problem.nlp["x"].shape[0]
    rows = np.r_[layout.index[rows_local].T.ravel(), layout.reserves]  # pair after pair
    cols = np.r_[layout.index[cols_local].T.ravel(), layout.reserves]
    order = np.lexsort((rows, cols))  # CSC order: by column, then row
    global_pattern = ca.Sparsity.triplet(n_w, n_w, rows[order].tolist(), cols[order].tolist())

    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", problem.nlp["g"].shape[0])
    n_defects = grid.state_matrix.shape[0]
    offset = nx * n_defects
    mu_all = ca.mtimes(ca.reshape(lam_g[:offset], nx, n_defects),
                       sparse_dm(grid.derivative_matrix))  # (nx, nc), rows c M + m
    n_pairs = layout.n_pairs
    rows_of = [ca.reshape(lam_f * ca.DM(np.repeat(grid.quadrature_weights_s, M)), 1, n_pairs)]
    rows_of += [ca.reshape(mu_all[c * M : (c + 1) * M, :], 1, n_pairs) for c in range(n_xdot)]
    if n_eq:
        rows_of.append(ca.reshape(lam_g[offset : offset + n_eq * nc], 1, n_pairs))
    lam_moments = lam_g[offset + n_eq * nc : offset + n_eq * nc + K * nc]
    rows_of.append(ca.mtimes(sparse_dm(layout.moments.T), lam_moments).T)
    blocks = node_hessian(*_kernel_inputs(layout, w),
                          _padded(ca.vertcat(*rows_of), layout.n_padded))
    reserve_diagonal = (2 * problem.settings.reserve_weight * lam_f
                        * ca.DM(np.repeat(grid.quadrature_weights_s, K)))
    real = layout.n_pairs * len(rows_local)  # the padded pairs' blocks come after these
    nonzeros = ca.vertcat(blocks.nz[:real], reserve_diagonal)
    hessian = ca.MX(global_pattern, nonzeros[order.tolist()])
    return ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [hessian],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x"],
    )


def derivative_options(problem: MuscleRedundancyNLP, exact_hessian: bool = True) -> dict:
    """``nlpsol`` options giving IPOPT the assembled derivatives (empty when the problem was
    changed through the escape hatch: CasADi then derives them from the changed problem)."""
    if not problem.is_as_built():
        return {}
    options = {
        "grad_f": gradient_of_cost(problem),
        "jac_g": jacobian_of_constraints(problem),
    }
    if exact_hessian:
        options["hess_lag"] = hessian_of_lagrangian(problem)
    return options
