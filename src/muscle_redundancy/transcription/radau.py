"""Legendre-Gauss-Radau collocation (Radau IIA: the interval end is a collocation point).

On each mesh interval [t_i, t_i + h] the state is the polynomial of degree d through the interval
start and d Radau points tau_1 < ... < tau_d = 1 (normalized). The defect at collocation point
j is  sum_k C[k, j] x_k - h f_j = 0, with C[k, j] the derivative of the k-th Lagrange basis
polynomial at tau_j. Controls, path constraints and the cost integrand live at the collocation
points; the cost uses the Radau quadrature weights. Degree 3 has the degree and order of
GPOPS-II's setting in the paper (3 LGR points per interval; order 2d - 1 = 5 at the mesh
points), with the points mirrored: GPOPS-II's LGR points include each interval's start and
leave its end uncollocated (for d = 3: 0, 0.355, 0.845), ours include the end and leave the
start (0.155, 0.645, 1). So there is no control at t0 and there is one at the last mesh
point; results differ slightly from GPOPS-II's, mostly near the window's ends.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre
from numpy.polynomial import polynomial as P
from scipy import sparse

from .grid import CollocationGrid


@lru_cache(maxsize=16)
def radau_points(degree: int) -> np.ndarray:
    """Radau IIA points in (0, 1], the last being 1: roots of P_d - P_{d-1} mapped to [0, 1]."""
    if degree == 1:
        return np.array([1.0])
    coefficients = np.zeros(degree + 1)
    coefficients[degree] = 1.0
    coefficients[degree - 1] = -1.0
    # the roots of P_d(x) - P_{d-1}(x) on [-1, 1] include x = 1 (Radau IIA)
    roots = legendre.legroots(coefficients)
    # real in exact arithmetic; NumPy >= 2.5 returns them as complex (zero imaginary parts)
    if np.iscomplexobj(roots):
        if np.max(np.abs(roots.imag)) > 1e-10:
            raise ArithmeticError(f"Radau points of degree {degree}: complex roots {roots}")
        roots = roots.real
    tau = np.sort((1.0 + roots) / 2.0)
    tau[-1] = 1.0
    return tau


@lru_cache(maxsize=16)
def radau_coefficients(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(C, B): C (d+1, d) derivatives of the Lagrange basis at the collocation points; B (d,)
    quadrature weights of the collocation points on [0, 1]."""
    tau = np.r_[0.0, radau_points(degree)]
    C = np.zeros((degree + 1, degree))
    for k in range(degree + 1):
        basis = np.array([1.0])
        for m in range(degree + 1):
            if m != k:
                basis = P.polymul(basis, np.array([-tau[m], 1.0]) / (tau[k] - tau[m]))
        C[k] = P.polyval(tau[1:], P.polyder(basis))
    B = np.zeros(degree)
    colloc = tau[1:]
    for j in range(degree):
        basis = np.array([1.0])
        for m in range(degree):
            if m != j:
                basis = P.polymul(basis, np.array([-colloc[m], 1.0]) / (colloc[j] - colloc[m]))
        integral = P.polyint(basis)
        B[j] = P.polyval(1.0, integral) - P.polyval(0.0, integral)
    return C, B


def radau_grid(mesh_times_s: np.ndarray, degree: int = 3) -> CollocationGrid:
    """Radau IIA collocation of the given degree on the given mesh.

    Nodes: t_0, then for every interval its d collocation points (the last is the interval end),
    so n_nodes = 1 + d n_intervals and the collocated nodes are all but the first.
    """
    mesh = np.asarray(mesh_times_s, dtype=float)
    n = len(mesh) - 1
    h = np.diff(mesh)
    tau = radau_points(degree)
    C, B = radau_coefficients(degree)
    nodes = np.r_[mesh[0], (mesh[:-1, None] + h[:, None] * tau[None, :]).ravel()]
    nodes[degree::degree] = mesh[1:]  # exact mesh points at interval ends
    rows, cols, vals = [], [], []
    drows, dcols, dvals = [], [], []
    for i in range(n):
        start = i * degree  # node index of the interval start
        for j in range(degree):
            row = i * degree + j
            for k in range(degree + 1):
                rows.append(row)
                cols.append(start + k)
                vals.append(C[k, j])
            drows.append(row)
            dcols.append(i * degree + j)  # index among collocated nodes
            dvals.append(h[i])
    n_defects = n * degree
    state = sparse.csr_matrix((vals, (rows, cols)), shape=(n_defects, 1 + n * degree))
    derivative = sparse.csr_matrix((dvals, (drows, dcols)), shape=(n_defects, n * degree))
    weights = (h[:, None] * B[None, :]).ravel()
    return CollocationGrid(
        name=f"radau{degree}",
        mesh_times_s=mesh,
        node_times_s=nodes,
        collocated=np.arange(1, 1 + n * degree),
        state_matrix=state,
        derivative_matrix=derivative,
        quadrature_weights_s=weights,
        order=2 * degree - 1,
    )
