"""Trapezoidal collocation: x[k+1] - x[k] = h/2 (f[k] + f[k+1]), second order.

Nodes are the mesh points; all of them are collocated (controls and path constraints at every
mesh point); the cost integral is the trapezoidal rule.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from .grid import CollocationGrid


def trapezoidal_grid(mesh_times_s: np.ndarray) -> CollocationGrid:
    """The trapezoidal scheme on the given mesh (strictly increasing times)."""
    mesh = np.asarray(mesh_times_s, dtype=float)
    n = len(mesh) - 1
    h = np.diff(mesh)
    rows = np.arange(n)
    state = sparse.csr_matrix(
        (np.r_[-np.ones(n), np.ones(n)], (np.r_[rows, rows], np.r_[rows, rows + 1])),
        shape=(n, n + 1),
    )
    derivative = sparse.csr_matrix(
        (np.r_[h / 2, h / 2], (np.r_[rows, rows], np.r_[rows, rows + 1])), shape=(n, n + 1)
    )
    weights = np.zeros(n + 1)
    weights[:-1] += h / 2
    weights[1:] += h / 2
    return CollocationGrid(
        name="trapezoidal",
        mesh_times_s=mesh,
        node_times_s=mesh.copy(),
        collocated=np.arange(n + 1),
        state_matrix=state,
        derivative_matrix=derivative,
        quadrature_weights_s=weights,
        order=2,
    )
