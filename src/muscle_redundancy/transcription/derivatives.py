"""Exact first and second derivatives of the NLP, assembled from one collocated node.

Only the point model is nonlinear, and each collocated node j owns its variables
z_j = (states at that node, controls u_j) alone: the defects are linear in the states and in
the point derivatives xdot_j, and the first Radau node of an interval carries no nonlinear
term. So every derivative IPOPT asks for is a fixed linear image of the derivatives of one
node's functions, evaluated at all nodes by one mapped CasADi function:

* constraint Jacobian: d g / d w = C + A vec(J_1 .. J_n), with J_j = d(xdot, eq, mom)_j / dz_j,
  C the constant part (the state matrix of the defects, the tied initial activation) and A a
  sparse matrix holding -derivative_matrix[d, j] for the defect rows and 1 for the node's own
  equilibrium and moment rows;
* cost gradient: d f / d w = sum_j w_j d integrand_j / dz_j, scattered into z_j's indices;
* Hessian of the Lagrangian: block diagonal in the z_j, each block the Hessian of

      L_j = sigma w_j integrand_j - mu_j . xdot_j + lam_eq_j . eq_j + lam_mom_j . mom_j
            (with mu = Lambda_defects @ derivative_matrix).

Assembling these from the mapped node functions avoids expanding the whole NLP into scalar
expressions (seconds for a few muscles, minutes for many) and keeps each evaluation a tight
loop over the nodes; CasADi's own derivatives of the mapped NLP are the same numbers (tested),
several times slower to evaluate. Signatures are IPOPT's callbacks in CasADi (``grad_f``,
``jac_g``, ``hess_lag`` options of ``nlpsol``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy import sparse

from .nlp import MuscleRedundancyNLP, sparse_dm


def _check_as_built(problem: MuscleRedundancyNLP) -> None:
    if not problem.is_as_built():
        raise ValueError(
            "the NLP's cost or constraints were changed after build_nlp; "
            "the node-wise derivatives do not apply (let CasADi derive them)"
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


def jacobian_of_constraints(problem: MuscleRedundancyNLP) -> ca.Function:
    """IPOPT's ``jac_g``: (x, p) -> (g, d g / d x), from the mapped node Jacobian."""
    _check_as_built(problem)
    model, grid = problem.model, problem.grid
    nx, nu, nc, M = model.n_states, model.n_controls, grid.n_collocated, model.n_muscles
    n_eq, K = model.n_extra, model.n_coordinates
    n_data = problem.node_data.shape[0]
    n_w = problem.nlp["x"].shape[0]
    n_g = problem.nlp["g"].shape[0]
    n_state_values = nx * grid.n_nodes
    n_defects = grid.state_matrix.shape[0]

    z = ca.SX.sym("z", nx + nu)
    data = ca.SX.sym("data", n_data)
    xdot, eq, mom = model.constraints(z[:nx], z[nx:], data)
    values = ca.vertcat(xdot, eq, mom)
    jac = ca.jacobian(values, z)
    node = ca.Function("node_constraint_jacobian", [z, data], [values, jac])
    rows_local, cols_local = (np.array(v, dtype=np.int64) for v in jac.sparsity().get_triplet())
    nnz_local = len(rows_local)
    index = node_variable_indices(problem)

    rows, cols, sources, coefficients = [], [], [], []
    # defect rows d * nx + i: -derivative_matrix[d, j] * d xdot_i / d z_j
    derivative = sparse.coo_matrix(grid.derivative_matrix)  # entries (d, j)
    is_xdot = rows_local < nx
    k_xdot = np.flatnonzero(is_xdot)
    d, j = derivative.row[:, None], derivative.col[:, None]
    rows.append((d * nx + rows_local[k_xdot]).ravel())
    cols.append(index[j, cols_local[k_xdot]].ravel())
    sources.append((j * nnz_local + k_xdot).ravel())
    coefficients.append(np.repeat(-derivative.data, len(k_xdot)))
    # equilibrium and moment rows of node j: its own derivatives
    k_own = np.flatnonzero(~is_xdot)
    own_rows = np.where(
        rows_local[k_own] < nx + n_eq,
        nx * n_defects + rows_local[k_own] - nx,  # + j * n_eq below
        nx * n_defects + n_eq * nc + rows_local[k_own] - nx - n_eq,  # + j * K below
    )
    per_node = np.where(rows_local[k_own] < nx + n_eq, n_eq, K)
    for j in range(nc):
        rows.append(own_rows + j * per_node)
        cols.append(index[j, cols_local[k_own]])
        sources.append(j * nnz_local + k_own)
        coefficients.append(np.ones(len(k_own)))
    # constant part: the state matrix of the defects, the tied initial activation
    state_matrix = sparse.coo_matrix(grid.state_matrix)
    const_rows = [(state_matrix.row[:, None] * nx + np.arange(nx)[None, :]).ravel()]
    const_cols = [(state_matrix.col[:, None] * nx + np.arange(nx)[None, :]).ravel()]
    const_values = [np.repeat(state_matrix.data, nx)]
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
        shape=(n_nz, nc * nnz_local),
    )
    constant = np.bincount(position[n_v:], weights=np.concatenate(const_values), minlength=n_nz)

    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 0)
    Z = _node_values(problem, w)
    node_values, node_jacobians = node.map(nc)(Z, ca.DM(problem.node_data[:, grid.collocated]))
    nonzeros = ca.mtimes(sparse_dm(gather), node_jacobians.nz[:]) + ca.DM(constant)
    g = _assemble_constraints(problem, w, node_values)
    return ca.Function(
        "nlp_jac_g", [w, p], [g, ca.MX(pattern, nonzeros)], ["x", "p"], ["g", "jac_g_x"]
    )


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
    Lagrangian, the node blocks' nonzeros reordered into the NLP's pattern."""
    _check_as_built(problem)
    model, grid = problem.model, problem.grid
    nx, nu, nc = model.n_states, model.n_controls, grid.n_collocated
    n_eq = model.n_extra
    K = model.n_coordinates
    n_data = problem.node_data.shape[0]

    z = ca.SX.sym("z", nx + nu)
    data = ca.SX.sym("data", n_data)
    sigma_w = ca.SX.sym("sigma_w")
    mu = ca.SX.sym("mu", nx)
    lam_eq = ca.SX.sym("lam_eq", n_eq)
    lam_mom = ca.SX.sym("lam_mom", K)
    xdot, eq, mom, integrand = model.dynamics(z[:nx], z[nx:], data)
    lagrangian = sigma_w * integrand - ca.dot(mu, xdot) + ca.dot(lam_mom, mom)
    if n_eq:
        lagrangian += ca.dot(lam_eq, eq)
    block = ca.triu(ca.hessian(lagrangian, z)[0])
    node_hessian = ca.Function("node_hessian", [z, data, sigma_w, mu, lam_eq, lam_mom], [block])
    rows_local, cols_local = (np.array(v) for v in block.sparsity().get_triplet())

    n_state_values = nx * grid.n_nodes
    n_w = n_state_values + nu * nc
    index = node_variable_indices(problem)
    rows = index[:, rows_local].ravel()
    cols = index[:, cols_local].ravel()
    order = np.lexsort((rows, cols))  # CSC order: by column, then row
    global_pattern = ca.Sparsity.triplet(n_w, n_w, rows[order].tolist(), cols[order].tolist())

    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", problem.nlp["g"].shape[0])
    n_defects = grid.state_matrix.shape[0]
    offset = nx * n_defects
    lam_defects = ca.reshape(lam_g[:offset], nx, n_defects)
    mu_all = ca.mtimes(lam_defects, sparse_dm(grid.derivative_matrix))
    lam_eq_all = ca.reshape(lam_g[offset : offset + n_eq * nc], n_eq, nc)
    offset += n_eq * nc
    lam_mom_all = ca.reshape(lam_g[offset : offset + K * nc], K, nc)
    sigma_w_all = lam_f * ca.DM(grid.quadrature_weights_s).T
    blocks = node_hessian.map(nc)(
        _node_values(problem, w),
        ca.DM(problem.node_data[:, grid.collocated]),
        sigma_w_all,
        mu_all,
        lam_eq_all,
        lam_mom_all,
    )
    nonzeros = blocks.nz[:]  # block after block, each in its own CSC order
    hessian = ca.MX(global_pattern, nonzeros[order.tolist()])
    return ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [hessian],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x"],
    )


def derivative_options(problem: MuscleRedundancyNLP, exact_hessian: bool = True) -> dict:
    """``nlpsol`` options giving IPOPT the node-wise derivatives (empty when the problem was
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
