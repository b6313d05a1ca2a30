"""The not-a-knot cubic spline (problem.cubic_spline): agreement with scipy.interpolate's
CubicSpline, which it replaces to save the import, its derivatives against finite differences,
exactness on cubics, and its refusals."""


import numpy as np
import pytest
from scipy.interpolate import CubicSpline as ScipyCubicSpline

from muscle_redundancy.problem.cubic_spline import CubicSpline


def _knots(n, rng, uneven):
    steps = rng.uniform(0.2, 1.0, n) ** (3 if uneven else 1)
    return np.cumsum(steps)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 60, 1151])
@pytest.mark.parametrize("uneven", [False, True])
def test_agrees_with_scipy_inside_and_outside_the_knots(n, uneven):
    rng = np.random.default_rng(n)
    x = _knots(n, rng, uneven)
    values = rng.normal(size=(n, 3, 2))
    t = np.linspace(x[0] - 0.5, x[-1] + 0.5, 501)  # extrapolated with the end pieces too
    ours, theirs = CubicSpline(x, values), ScipyCubicSpline(x, values, axis=0)
    for derivative in (0, 1, 2):
        expected = theirs(t, derivative)
        got = ours(t, derivative)
        assert got.shape == (501, 3, 2)
        scale = max(1.0, np.abs(expected).max())
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11 * scale)


def test_reproduces_a_cubic_and_its_derivatives_exactly():
    x = np.array([0.0, 0.13, 0.2, 0.45, 0.5, 0.9, 1.0])
    cubic = np.polynomial.Polynomial([0.3, -1.0, 2.5, 4.0])
    spline = CubicSpline(x, cubic(x))
    t = np.linspace(-0.2, 1.2, 97)
    np.testing.assert_allclose(spline(t), cubic(t), atol=1e-12)
    np.testing.assert_allclose(spline(t, 1), cubic.deriv(1)(t), atol=1e-11)
    np.testing.assert_allclose(spline(t, 2), cubic.deriv(2)(t), atol=1e-10)


def test_interpolates_and_its_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    x = np.sort(rng.uniform(0, 2, 40))
    values = np.sin(3 * x)[:, None] * np.array([1.0, -2.0])
    spline = CubicSpline(x, values)
    np.testing.assert_allclose(spline(x), values, atol=1e-13)
    t = np.linspace(x[0], x[-1], 300)[1:-1]
    step = 1e-6
    np.testing.assert_allclose(
        spline(t, 1), (spline(t + step) - spline(t - step)) / (2 * step), rtol=1e-6, atol=1e-6
    )
    np.testing.assert_allclose(
        spline(t, 2),
        (spline(t + step, 1) - spline(t - step, 1)) / (2 * step),
        rtol=1e-5,
        atol=1e-5,
    )


def test_keeps_the_shape_of_scalar_and_two_dimensional_times():
    spline = CubicSpline([0.0, 1.0, 2.0, 3.0], np.arange(8.0).reshape(4, 2))
    assert spline(1.5).shape == (2,)
    assert spline(np.zeros((3, 5))).shape == (3, 5, 2)
    assert CubicSpline([0.0, 1.0], [1.0, 3.0])(0.25) == pytest.approx(1.5)


@pytest.mark.parametrize(
    "x, values, message",
    [
        ([0.0], [1.0], "at least 2 knots"),
        ([0.0, 1.0, 1.0], [1.0, 2.0, 3.0], "strictly increasing"),
        ([0.0, 2.0, 1.0], [1.0, 2.0, 3.0], "strictly increasing"),
        ([0.0, 1.0, 2.0], [1.0, 2.0], "3 rows, one per knot"),
        ([0.0, np.nan, 2.0], [1.0, 2.0, 3.0], "finite"),
        ([0.0, 1.0, 2.0], [1.0, np.inf, 3.0], "finite"),
    ],
)
def test_refuses_bad_knots_and_values(x, values, message):
    with pytest.raises(ValueError, match=message):
        CubicSpline(x, values)


def test_does_not_follow_later_changes_of_the_callers_array():
    values = np.array([0.0, 1.0, 0.0, 1.0])
    spline = CubicSpline([0.0, 1.0, 2.0, 3.0], values)
    before = spline(np.linspace(0, 3, 7))
    values[:] = 100.0
    np.testing.assert_array_equal(spline(np.linspace(0, 3, 7)), before)


def test_refuses_a_third_derivative():
    with pytest.raises(ValueError, match="derivative must be 0, 1 or 2"):
        CubicSpline([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0])(0.5, 3)


def test_loading_and_resampling_do_not_import_scipy_interpolate(modules_after):
    code = (
        "import numpy as np\n"
        "from muscle_redundancy.io.preprocessing import resample\n"
        "from muscle_redundancy.problem.trial import TrialSplines\n"
        "t = np.sort(np.random.default_rng(0).uniform(0, 1, 50))\n"
        "resample(t, np.sin(t), np.linspace(t[0], t[-1], 20))\n"
    )
    assert modules_after(code, "scipy.interpolate") == {"scipy.interpolate": False}
