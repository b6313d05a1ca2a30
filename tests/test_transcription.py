"""Collocation grids (Radau IIA, trapezoidal): nodes, quadrature, defects, and convergence on a
linear-quadratic optimal control problem with a closed-form solution."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from muscle_redundancy.transcription import make_grid, radau_grid, trapezoidal_grid
from muscle_redundancy.transcription.radau import radau_coefficients, radau_points

DEGREES = pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])


def uneven_mesh(n=5, start=0.3, end=1.7, seed=0):
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.5, 1.5, n)
    return start + (end - start) * np.r_[0.0, np.cumsum(steps)] / steps.sum()


# --------------------------------------------------------------------------- nodes


@DEGREES
def test_radau_points_are_casadis(degree):
    expected = np.array(ca.collocation_points(degree, "radau")).ravel()
    np.testing.assert_allclose(radau_points(degree), expected, atol=1e-14)
    assert radau_points(degree)[-1] == 1.0


@pytest.mark.parametrize("degree", [2, 3, 5, 9])
def test_radau_points_and_coefficients_are_real_without_a_casting_warning(degree):
    """NumPy >= 2.5 returns the (real) Legendre roots as complex numbers."""
    import warnings

    import muscle_redundancy.transcription.radau as radau

    real_roots = radau.legendre.legroots
    expected = radau_points(degree)
    try:
        for roots in (real_roots, lambda c: real_roots(c).astype(complex)):  # NumPy < / >= 2.5
            radau.legendre.legroots = roots
            radau_points.cache_clear()
            radau_coefficients.cache_clear()
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                points = radau_points(degree)
                C, B = radau_coefficients(degree)
            assert points.dtype == C.dtype == B.dtype == np.float64
            np.testing.assert_array_equal(points, expected)
            np.testing.assert_allclose(B.sum(), 1.0, rtol=1e-10)  # they integrate 1 on [0, 1]
    finally:
        radau.legendre.legroots = real_roots
        radau_points.cache_clear()
        radau_coefficients.cache_clear()


@DEGREES
def test_radau_differentiation_matrix_is_casadis(degree):
    tau = ca.collocation_points(degree, "radau")
    C_casadi, _, B_casadi = ca.collocation_coeff(tau)
    C, B = radau_coefficients(degree)
    np.testing.assert_allclose(C, np.array(C_casadi), atol=1e-12)
    if degree >= 2:  # casadi's B for one point integrates over {0, 1}; Radau's weight is 1
        np.testing.assert_allclose(B, np.array(B_casadi).ravel(), atol=1e-13)
    assert B.sum() == pytest.approx(1.0, abs=1e-14)


@DEGREES
def test_radau_grid_nodes(degree):
    mesh = uneven_mesh()
    grid = radau_grid(mesh, degree)
    n = len(mesh) - 1
    assert grid.n_nodes == 1 + degree * n
    np.testing.assert_array_equal(grid.collocated, np.arange(1, grid.n_nodes))
    assert grid.n_collocated == degree * n
    np.testing.assert_array_equal(grid.node_times_s[::degree], mesh)  # mesh points exactly
    expected = np.r_[
        mesh[0], (mesh[:-1, None] + np.diff(mesh)[:, None] * radau_points(degree)).ravel()
    ]
    np.testing.assert_allclose(grid.node_times_s, expected, atol=1e-14)
    assert np.all(np.diff(grid.node_times_s) > 0)
    np.testing.assert_array_equal(grid.collocated_times_s, grid.node_times_s[1:])
    assert grid.state_matrix.shape == (degree * n, grid.n_nodes)
    assert grid.derivative_matrix.shape == (degree * n, grid.n_collocated)
    assert grid.order == 2 * degree - 1
    assert grid.name == f"radau{degree}"


def test_trapezoidal_grid_nodes():
    mesh = uneven_mesh()
    grid = trapezoidal_grid(mesh)
    np.testing.assert_array_equal(grid.node_times_s, mesh)
    np.testing.assert_array_equal(grid.collocated, np.arange(len(mesh)))
    assert grid.state_matrix.shape == (len(mesh) - 1, len(mesh))
    assert grid.order == 2


def test_make_grid():
    mesh = np.linspace(0.0, 1.0, 5)
    assert make_grid("radau", mesh, 2).name == "radau2"
    assert make_grid("radau", mesh).name == "radau3"
    assert make_grid("trapezoidal", mesh).name == "trapezoidal"
    with pytest.raises(ValueError, match="radau.*trapezoidal"):
        make_grid("euler", mesh)


# --------------------------------------------------------------------------- quadrature


def _integral(power, start, end):
    return (end ** (power + 1) - start ** (power + 1)) / (power + 1)


@DEGREES
def test_radau_quadrature_exact_to_degree_2d_minus_2(degree):
    mesh = uneven_mesh()
    grid = radau_grid(mesh, degree)
    t = grid.collocated_times_s
    for power in range(2 * degree - 1):
        assert grid.quadrature_weights_s @ t**power == pytest.approx(
            _integral(power, mesh[0], mesh[-1]), rel=1e-12, abs=1e-14
        ), power
    # and no more: on a coarse mesh, t^(2d-1) is not integrated exactly
    coarse = radau_grid(np.array([0.0, 1.0, 2.0]), degree)
    power = 2 * degree - 1
    error = coarse.quadrature_weights_s @ coarse.collocated_times_s**power - _integral(power, 0, 2)
    assert abs(error) > 1e-8  # and no more


def test_trapezoidal_quadrature_exact_to_degree_1():
    mesh = uneven_mesh()
    grid = trapezoidal_grid(mesh)
    t = grid.collocated_times_s
    for power in (0, 1):
        assert grid.quadrature_weights_s @ t**power == pytest.approx(
            _integral(power, mesh[0], mesh[-1]), rel=1e-13
        )
    assert abs(grid.quadrature_weights_s @ t**2 - _integral(2, mesh[0], mesh[-1])) > 1e-5


# --------------------------------------------------------------------------- defects


def _polynomial_states(power, times):
    """Two states, t^power and 2 - 3 t^power, and their derivatives."""
    x = np.vstack([times**power, 2.0 - 3.0 * times**power])
    derivative = power * times ** max(power - 1, 0) if power else 0.0 * times
    return x, np.vstack([derivative, -3.0 * derivative])


@DEGREES
def test_radau_defects_vanish_for_polynomials_up_to_degree_d(degree):
    grid = radau_grid(uneven_mesh(), degree)
    for power in range(degree + 1):
        x, _ = _polynomial_states(power, grid.node_times_s)
        _, f = _polynomial_states(power, grid.collocated_times_s)
        defects = grid.defects(x, f)
        assert defects.shape == (2, grid.n_collocated)
        np.testing.assert_allclose(defects, 0.0, atol=1e-10)
    x, _ = _polynomial_states(degree + 1, grid.node_times_s)
    _, f = _polynomial_states(degree + 1, grid.collocated_times_s)
    assert np.max(np.abs(grid.defects(x, f))) > 1e-8


def test_trapezoidal_defects_vanish_up_to_quadratic():
    """x' linear is integrated exactly by the trapezoidal rule, so states of degree <= 2 give
    zero defects; a cubic does not."""
    grid = trapezoidal_grid(uneven_mesh())
    for power in (0, 1, 2):
        x, f = _polynomial_states(power, grid.node_times_s)
        np.testing.assert_allclose(grid.defects(x, f), 0.0, atol=1e-13)
    x, f = _polynomial_states(3, grid.node_times_s)
    assert np.max(np.abs(grid.defects(x, f))) > 1e-6


def test_defects_detect_a_wrong_derivative():
    grid = radau_grid(np.linspace(0.0, 1.0, 4), 3)
    x, f = _polynomial_states(2, grid.node_times_s)
    _, f = _polynomial_states(2, grid.collocated_times_s)
    f[0, 4] += 1.0
    defects = grid.defects(x, f)
    assert np.count_nonzero(np.abs(defects) > 1e-12) == 1


# --------------------------------------------------------------------------- optimal control

HORIZON_S = 2.0


def solve_lq(grid):
    """min int_0^T x^2 + u^2 dt, x' = u, x(0) = 1, x(T) free; closed form
    x = cosh(T - t)/cosh(T), optimal cost tanh(T). Returns (cost, x at the nodes)."""
    X = ca.MX.sym("X", 1, grid.n_nodes)
    U = ca.MX.sym("U", 1, grid.n_collocated)
    defects = ca.mtimes(X, ca.DM(grid.state_matrix.T)) - ca.mtimes(
        U, ca.DM(grid.derivative_matrix.T)
    )
    integrand = X[:, grid.collocated] ** 2 + U**2
    cost = ca.mtimes(integrand, ca.DM(grid.quadrature_weights_s))
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    lbw = np.full(w.numel(), -np.inf)
    ubw = np.full(w.numel(), np.inf)
    lbw[0] = ubw[0] = 1.0  # x(0) = 1
    solver = ca.nlpsol(
        "lq",
        "ipopt",
        {"x": w, "f": cost, "g": ca.vec(defects)},
        {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-13},
    )
    result = solver(x0=0.0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    assert solver.stats()["success"], solver.stats()["return_status"]
    return float(result["f"]), np.array(result["x"]).ravel()[: grid.n_nodes]


def convergence(scheme, degree, intervals):
    cost_errors, state_errors = [], []
    for n in intervals:
        grid = make_grid(scheme, np.linspace(0.0, HORIZON_S, n + 1), degree)
        cost, x = solve_lq(grid)
        mesh_nodes = np.searchsorted(grid.node_times_s, grid.mesh_times_s)
        exact = np.cosh(HORIZON_S - grid.mesh_times_s) / np.cosh(HORIZON_S)
        cost_errors.append(abs(cost - np.tanh(HORIZON_S)))
        state_errors.append(np.max(np.abs(x[mesh_nodes] - exact)))
    h = HORIZON_S / np.asarray(intervals, dtype=float)
    slope = lambda errors: np.polyfit(np.log(h), np.log(errors), 1)[0]  # noqa: E731
    return slope(cost_errors), slope(state_errors), cost_errors, state_errors


@pytest.mark.parametrize(
    "scheme, degree, intervals, low, high",
    [
        ("trapezoidal", 1, (8, 16, 32, 64), 1.7, 2.3),
        ("radau", 1, (8, 16, 32, 64), 0.8, 1.3),  # backward Euler: first order
        ("radau", 2, (4, 8, 16, 32), 2.7, 3.4),  # 2d - 1 = 3
        ("radau", 3, (4, 8, 16, 32), 4.5, 5.5),  # 2d - 1 = 5 (the paper's setting)
    ],
    ids=["trapezoidal", "radau1", "radau2", "radau3"],
)
def test_lq_problem_converges_at_the_expected_order(scheme, degree, intervals, low, high):
    cost_order, state_order, cost_errors, state_errors = convergence(scheme, degree, intervals)
    assert low <= cost_order <= high, (cost_order, cost_errors)
    assert low <= state_order <= high, (state_order, state_errors)
    assert np.all(np.diff(cost_errors) < 0) and np.all(np.diff(state_errors) < 0)
    # the finest mesh is close to the closed form
    assert cost_errors[-1] < 0.05 and state_errors[-1] < 0.05


def test_lq_radau3_on_the_papers_mesh_size_is_accurate():
    """100 intervals of degree 3, as in the paper: cost and states to about 1e-12."""
    grid = make_grid("radau", np.linspace(0.0, HORIZON_S, 101), 3)
    cost, x = solve_lq(grid)
    assert cost == pytest.approx(np.tanh(HORIZON_S), abs=1e-10)
    exact = np.cosh(HORIZON_S - grid.node_times_s) / np.cosh(HORIZON_S)
    np.testing.assert_allclose(x, exact, atol=1e-8)
