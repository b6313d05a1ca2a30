"""Activation dynamics (method.md 1.1, eqs. 1-2)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import sympy
from sympy.physics.biomechanics import FirstOrderActivationDeGroote2016

from muscle_redundancy.physics.activation import ActivationDynamics

PAPER = ActivationDynamics()  # tau_a 0.015, tau_d 0.060, b 0.1
STEEP = ActivationDynamics(smoothing=10.0)


def secant_time_constant_ms(dynamics, excitation, activation):
    """(e - a)/(da/dt): eq. 2 is da/dt = (e - a)/tau(e, a); this is that tau, in ms.

    method.md 1.1's table quotes it for a step to e = 1 ('rising') or e = 0 ('falling').
    """
    return 1000.0 * (excitation - activation) / dynamics.derivative(excitation, activation)


def test_defaults_are_the_papers():
    assert PAPER.activation_time_constant_s == 0.015
    assert PAPER.deactivation_time_constant_s == 0.060
    assert PAPER.smoothing == 0.1


def test_sign_and_zero():
    a = np.linspace(0.0, 1.0, 21)
    for dynamics in (PAPER, STEEP):
        np.testing.assert_array_equal(dynamics.derivative(a, a), 0.0)
        for e in np.linspace(0.0, 1.0, 11):
            rate = dynamics.derivative(e, a)
            assert np.all(rate[a < e] > 0)
            assert np.all(rate[a > e] < 0)


def test_rate_increases_with_excitation():
    e = np.linspace(0.0, 1.0, 101)
    for a in (0.0, 0.3, 0.8):
        assert np.all(np.diff(PAPER.derivative(e, a)) > 0)
        assert np.all(np.diff(STEEP.derivative(e, a)) > 0)


@pytest.mark.parametrize(
    "dynamics, excitation, activation, low, high",
    [
        (PAPER, 1.0, 0.5, 26.0, 27.0),  # rising, b = 0.1
        (PAPER, 0.0, 0.5, 27.0, 28.0),  # falling, b = 0.1
        (STEEP, 1.0, 0.5, 18.7, 18.85),  # rising, b = 10: tau_a (0.5 + 1.5 a) = 18.75
        (STEEP, 0.0, 0.5, 47.9, 48.1),  # falling, b = 10: tau_d / (0.5 + 1.5 a) = 48
        (PAPER, 1.0, 0.0, 12.95, 13.05),  # a = 0, e = 1, b = 0.1
        (STEEP, 1.0, 0.0, 7.45, 7.55),  # a = 0, e = 1, b = 10: tau_a * 0.5
    ],
    ids=["b0.1-rise", "b0.1-fall", "b10-rise", "b10-fall", "b0.1-from-zero", "b10-from-zero"],
)
def test_effective_time_constants_of_method_table(dynamics, excitation, activation, low, high):
    tau = secant_time_constant_ms(dynamics, excitation, activation)
    assert low <= tau <= high


def test_pure_winters_limit():
    """For a large b the switch is a step: tau = tau_a g rising and tau_d / g falling."""
    very_steep = ActivationDynamics(smoothing=1e4)
    for a in (0.1, 0.5, 0.9):
        g = 0.5 + 1.5 * a
        assert secant_time_constant_ms(very_steep, 1.0, a) == pytest.approx(15.0 * g, rel=1e-9)
        assert secant_time_constant_ms(very_steep, 0.0, a) == pytest.approx(60.0 / g, rel=1e-9)


def test_small_smoothing_averages_activation_and_deactivation():
    """b -> 0: f = 0, so rising and falling rates share 1/tau = 0.5/(tau_a g) + 0.5 g/tau_d."""
    flat = ActivationDynamics(smoothing=1e-8)
    for a in (0.2, 0.5):
        g = 0.5 + 1.5 * a
        expected = 1000.0 / (0.5 / (0.015 * g) + 0.5 * g / 0.060)
        assert secant_time_constant_ms(flat, 1.0, a) == pytest.approx(expected, rel=1e-6)
        assert secant_time_constant_ms(flat, 0.0, a) == pytest.approx(expected, rel=1e-6)


def test_excitation_for_inverts_derivative():
    rng = np.random.default_rng(3)
    a = rng.uniform(0.01, 1.0, 200)
    e = rng.uniform(0.0, 1.0, 200)
    for dynamics in (PAPER, STEEP):
        rate = dynamics.derivative(e, a)
        recovered = dynamics.excitation_for(a, rate)
        np.testing.assert_allclose(recovered, e, atol=1e-8)
        np.testing.assert_allclose(dynamics.derivative(recovered, a), rate, rtol=1e-8, atol=1e-6)


def test_excitation_for_zero_rate_is_the_activation():
    a = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(PAPER.excitation_for(a, np.zeros_like(a)), a, atol=1e-12)


def test_casadi_symbols():
    e, a = ca.SX.sym("e"), ca.SX.sym("a")
    f = ca.Function("f", [e, a], [PAPER.derivative(e, a)])
    for ev, av in ((1.0, 0.5), (0.0, 0.5), (0.3, 0.7), (0.9, 0.05)):
        assert float(f(ev, av)) == pytest.approx(float(PAPER.derivative(ev, av)), rel=1e-13)
    # vector symbols
    ev, av = ca.SX.sym("e", 3), ca.SX.sym("a", 3)
    g = ca.Function("g", [ev, av], [STEEP.derivative(ev, av)])
    values = np.array(g([1.0, 0.0, 0.4], [0.5, 0.5, 0.4])).ravel()
    np.testing.assert_allclose(
        values,
        STEEP.derivative(np.array([1.0, 0.0, 0.4]), 0.5 * np.array([1.0, 1.0, 0.8])),
        rtol=1e-13,
    )


def test_agrees_with_sympy_given_our_constants():
    """SymPy's first-order DeGroote activation, built with b = 0.1 (its default is 10)."""
    activation = FirstOrderActivationDeGroote2016(
        "m", sympy.Float(0.015), sympy.Float(0.06), sympy.Float(0.1)
    )
    rhs = activation.rhs()[0]
    f = sympy.lambdify((activation.e, activation.a), rhs, "numpy")
    rng = np.random.default_rng(0)
    e, a = rng.uniform(0, 1, 50), rng.uniform(0, 1, 50)
    np.testing.assert_allclose(PAPER.derivative(e, a), f(e, a), rtol=1e-12)
    defaults = FirstOrderActivationDeGroote2016.with_defaults("m")
    assert float(defaults.smoothing_rate) == 10.0  # not the paper's 0.1 (method.md 1.1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"activation_time_constant_s": 0.0},
        {"deactivation_time_constant_s": -0.06},
        {"smoothing": 0.0},
    ],
)
def test_invalid_constants_refused(kwargs):
    with pytest.raises(ValueError, match="positive"):
        ActivationDynamics(**kwargs)
