"""A collocation grid: the linear algebra every direct-collocation scheme reduces to.

A scheme places *nodes* in time. States live at every node; controls, path constraints and the
cost integrand live at the *collocated* nodes (a subset). Dynamics x' = f(x, u) become the
linear defect equations

    X @ state_matrix.T - F @ derivative_matrix.T = 0

with X the (n_states, n_nodes) state values and F the (n_states, n_collocated) derivative
values f at the collocated nodes; the integral of the cost is ``L @ quadrature_weights_s``.
So a scheme is fully described by its node times and these three arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse


@dataclass(frozen=True)
class CollocationGrid:
    """Node times and the defect/quadrature matrices of one scheme on one mesh.

    Attributes
    ----------
    name: the scheme ('trapezoidal', 'radau3', ...).
    mesh_times_s: (n_intervals + 1,) mesh points.
    node_times_s: (n_nodes,) where states live.
    collocated: (n_collocated,) indices into the nodes where controls, path constraints and the
        cost integrand live.
    state_matrix: sparse (n_defects, n_nodes).
    derivative_matrix: sparse (n_defects, n_collocated), includes the interval lengths (s).
    quadrature_weights_s: (n_collocated,) so that integral L dt ~= sum w_j L_j.
    order: the scheme's order of accuracy for the states.
    """

    name: str
    mesh_times_s: np.ndarray
    node_times_s: np.ndarray
    collocated: np.ndarray
    state_matrix: sparse.csr_matrix
    derivative_matrix: sparse.csr_matrix
    quadrature_weights_s: np.ndarray
    order: int

    @property
    def n_nodes(self) -> int:
        return len(self.node_times_s)

    @property
    def n_collocated(self) -> int:
        return len(self.collocated)

    @property
    def collocated_times_s(self) -> np.ndarray:
        return self.node_times_s[self.collocated]

    def defects(self, states: np.ndarray, derivatives: np.ndarray) -> np.ndarray:
        """Numerical defects (n_states, n_defects), for checks and tests."""
        return states @ self.state_matrix.T - derivatives @ self.derivative_matrix.T
