"""The DeGroote-Fregly 2016 curves: landmarks of method.md section 4, inverses, derivatives,
CasADi evaluation and agreement with SymPy's ``sympy.physics.biomechanics`` curves."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import sympy
from scipy.optimize import minimize_scalar
from sympy.physics import biomechanics

from muscle_redundancy.physics.curves import (
    ActiveForceLength,
    CurveSet,
    ForceVelocity,
    NoPassiveForce,
    TendonForceLength,
    adjusted_curves,
)

PAPER = CurveSet.paper()
OPENSIM = CurveSet.opensim()
BOTH = pytest.mark.parametrize("curves", [PAPER, OPENSIM], ids=["paper", "opensim"])


# --------------------------------------------------------------------------- landmarks (4.1-4.4)


def test_paper_tendon_landmarks():
    ft = PAPER.tendon
    # ft(1) = 0.2 exp(35 * 0.005) - 0.25 (method.md 4.1)
    assert ft(1.0) == pytest.approx(-0.01175, abs=1e-5)
    assert ft(1.0) == pytest.approx(0.2 * math.exp(0.175) - 0.25, rel=1e-12)
    assert ft.inverse(1.0) == pytest.approx(1.04736, abs=5e-6)
    assert ft(1.04736) == pytest.approx(1.0, abs=1e-3)
    # zero crossing at 1.00138, slope 8.34 at slack length and 43.75 at one normalized force
    assert ft.inverse(0.0) == pytest.approx(1.00138, abs=1e-5)
    assert ft.derivative(1.0) == pytest.approx(8.34, abs=5e-3)
    assert ft.derivative(ft.inverse(1.0)) == pytest.approx(43.75, rel=1e-9)
    # lower asymptote -c3
    assert ft(0.5) == pytest.approx(-0.25, abs=1e-6)


def test_opensim_tendon_landmarks():
    ft = OPENSIM.tendon
    assert ft(1.0) == pytest.approx(0.0, abs=1e-14)
    assert ft(1.049) == pytest.approx(1.0, abs=1e-12)
    assert ft.inverse(1.0) == pytest.approx(1.049, abs=1e-12)
    assert ft.tendon_stiffness == pytest.approx(math.log(6.0) / 0.049, rel=1e-12)
    assert ft(0.5) == pytest.approx(-0.2, abs=1e-6)


def test_stiffness_for_strain():
    assert OPENSIM.tendon.stiffness_for_strain(0.049) == pytest.approx(36.5665, abs=5e-5)
    # the paper's kT = 35 corresponds to 4.736 % strain at one normalized force
    assert PAPER.tendon.stiffness_for_strain(0.0473595) == pytest.approx(35.0, abs=1e-4)
    # another strain gives a stiffer or softer curve that still hits 1 there
    curve = CurveSet.opensim(tendon_strain_at_one_normalized_force=0.033).tendon
    assert curve(1.033) == pytest.approx(1.0, abs=1e-12)
    # the paper's curve is shifted for kT != 35: the kT found still gives ft(1 + strain) = 1,
    # without overflow warnings on the way (they were shown as notes, one per muscle)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert PAPER.tendon.stiffness_for_strain(0.033) == pytest.approx(48.5758, abs=1e-3)
    for strain in (0.033, 0.1):
        kT = PAPER.tendon.stiffness_for_strain(strain)
        assert PAPER.tendon(1.0 + strain, kT) == pytest.approx(1.0, abs=1e-9)
    assert PAPER.tendon.stiffness_for_strain(0.033) > 35 > PAPER.tendon.stiffness_for_strain(0.1)
    with pytest.raises(ValueError, match="strain"):
        PAPER.tendon.stiffness_for_strain(-0.01)
    # the shifted curve's ft(1) is below 1 for every kT: no kT for a strain of 0 or less
    for strain in (0.0, -0.004):
        with pytest.raises(ValueError, match="must be positive"):
            PAPER.tendon.stiffness_for_strain(strain)
    with pytest.raises(ValueError, match="no kT"):
        PAPER.tendon.stiffness_for_strain(1e-300)  # 1 + strain == 1 in floating point
    assert curve.tendon_stiffness > OPENSIM.tendon.tendon_stiffness


@pytest.mark.parametrize(
    "curves, at_one, peak_height",
    [(PAPER, 0.99943, 1.0005), (OPENSIM, 1.0, 1.0011)],
    ids=["paper", "opensim"],
)
def test_active_force_length_landmarks(curves, at_one, peak_height):
    fact = curves.active_force_length
    assert fact(1.0) == pytest.approx(at_one, abs=1e-5)
    peak = minimize_scalar(
        lambda x: -fact(x), bounds=(0.9, 1.1), method="bounded", options={"xatol": 1e-9}
    )
    assert peak.x == pytest.approx(1.0133, abs=2e-4)
    assert -peak.fun == pytest.approx(peak_height, abs=1e-4)
    # method.md 4.2: values with the full-precision constants; never zero
    for length, value in ((0.4, 0.0255), (0.5, 0.054), (1.5, 0.226), (1.6, 0.124), (0.2, 0.0077)):
        assert fact(length) == pytest.approx(value, abs=6e-4)
    lengths = np.linspace(0.2, 1.8, 801)
    assert np.all(fact(lengths) > 0)


def test_active_force_length_denominator_is_squared():
    """Unsquared (the supplement's typo) would give fact(1) = 1.25; check the squared form."""
    b = ActiveForceLength()
    x = 1.0
    squared = sum(
        b1 * math.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
        for b1, b2, b3, b4 in zip(b.b1, b.b2, b.b3, b.b4, strict=True)
    )
    assert b(x) == pytest.approx(squared, rel=1e-14)
    assert b(x) < 1.01


@pytest.mark.parametrize(
    "curves, at_zero, at_minus_one, at_one",
    [(PAPER, 1.0021, 0.0108, 1.7895), (OPENSIM, 1.0, 0.0, 1.7943)],
    ids=["paper", "opensim"],
)
def test_force_velocity_landmarks(curves, at_zero, at_minus_one, at_one):
    fv = curves.force_velocity
    assert fv(0.0) == pytest.approx(at_zero, abs=1e-4)
    assert fv(-1.0) == pytest.approx(at_minus_one, abs=1e-4)
    assert fv(1.0) == pytest.approx(at_one, abs=1e-4)
    v = np.linspace(-1.0, 1.0, 201)
    assert np.all(np.diff(fv(v)) > 0)  # increasing: lengthening is positive


def test_force_velocity_opensim_exact_points():
    fv = OPENSIM.force_velocity
    assert fv(0.0) == pytest.approx(1.0, abs=1e-12)
    assert fv(-1.0) == pytest.approx(0.0, abs=1e-12)


def test_force_velocity_inverse_subtracts_d3():
    """At F = 1 the paper's inverse gives v~M = -0.00087 (the supplement's typo gives 0.045)."""
    assert PAPER.force_velocity.inverse(1.0) == pytest.approx(-0.00087, abs=1e-5)
    assert OPENSIM.force_velocity.inverse(1.0) == pytest.approx(0.0, abs=1e-12)


def test_paper_passive_landmarks():
    fpas = PAPER.passive_force_length
    assert fpas(1.0) == pytest.approx(0.0, abs=1e-14)
    assert fpas(1.6) == pytest.approx(1.0, abs=1e-12)
    assert fpas(0.2) == pytest.approx(-0.0186, abs=1e-4)
    # minimum -1/(e^4 - 1) as l~M -> -infinity
    assert fpas(-10.0) == pytest.approx(-1.0 / (math.e**4 - 1.0), abs=1e-9)


def test_opensim_passive_landmarks():
    fpas = OPENSIM.passive_force_length
    assert fpas(0.2) == pytest.approx(0.0, abs=1e-14)
    assert fpas(1.0) == pytest.approx(0.01823, abs=1e-5)
    assert fpas(1.6) == pytest.approx(1.0, abs=1e-12)


# --------------------------------------------------------------------------- inverses


@BOTH
def test_tendon_inverse_round_trip(curves):
    ft = curves.tendon
    forces = np.linspace(-0.1, 3.0, 63)
    np.testing.assert_allclose(ft(ft.inverse(forces)), forces, atol=1e-12)
    lengths = np.linspace(0.98, 1.08, 51)
    np.testing.assert_allclose(ft.inverse(ft(lengths)), lengths, atol=1e-12)
    # per-muscle kT
    np.testing.assert_allclose(ft(ft.inverse(forces, kT=20.0), kT=20.0), forces, atol=1e-12)
    assert ft.inverse(1.0, kT=20.0) > ft.inverse(1.0)


@BOTH
def test_force_velocity_inverse_round_trip(curves):
    fv = curves.force_velocity
    v = np.linspace(-1.0, 1.0, 81)
    np.testing.assert_allclose(fv.inverse(fv(v)), v, atol=1e-12)
    forces = np.linspace(fv(-1.0), fv(1.0), 81)
    np.testing.assert_allclose(fv(fv.inverse(forces)), forces, atol=1e-12)


@BOTH
def test_passive_inverse_round_trip(curves):
    fpas = curves.passive_force_length
    lengths = np.linspace(0.5, 1.7, 61)
    np.testing.assert_allclose(fpas.inverse(fpas(lengths)), lengths, atol=1e-12)
    forces = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(fpas(fpas.inverse(forces)), forces, atol=1e-12)


@BOTH
def test_inverse_extended_equals_inverse_inside(curves):
    fv = curves.force_velocity
    v = np.linspace(-1.5, 1.5, 301)
    forces = fv(v)
    np.testing.assert_allclose(fv.inverse_extended(forces), fv.inverse(forces), rtol=0, atol=1e-13)
    np.testing.assert_allclose(fv.inverse_extended(forces), v, atol=1e-12)


@BOTH
def test_inverse_extended_finite_monotone_and_c1_far_outside(curves):
    fv = curves.force_velocity
    forces = np.linspace(-60.0, 60.0, 24001)
    with np.errstate(over="ignore"):
        plain = fv.inverse(forces)
    assert not np.all(np.isfinite(plain)) or np.max(np.abs(plain)) > 1e20  # what it replaces
    v = fv.inverse_extended(forces)
    assert np.all(np.isfinite(v))
    assert np.all(np.diff(v) > 0)  # fv is increasing, so is its inverse
    # linear far out: constant slope on each side
    slopes = np.diff(v) / np.diff(forces)
    np.testing.assert_allclose(slopes[:100], slopes[0], rtol=1e-6)
    np.testing.assert_allclose(slopes[-100:], slopes[-1], rtol=1e-6)
    # C1 at the switch points z = (F - d4)/d1 = +-3.5
    for z0 in (3.5, -3.5):
        f0 = fv.d4 + fv.d1 * z0
        h = 1e-6
        left = (fv.inverse_extended(f0) - fv.inverse_extended(f0 - h)) / h
        right = (fv.inverse_extended(f0 + h) - fv.inverse_extended(f0)) / h
        assert left == pytest.approx(right, rel=1e-4)
        assert fv.inverse_extended(f0 + 1e-9) == pytest.approx(
            fv.inverse_extended(f0 - 1e-9), abs=1e-7
        )


# --------------------------------------------------------------------------- derivatives


def _central_difference(function, x, step=1e-6):
    return (function(x + step) - function(x - step)) / (2 * step)


def _curve_cases():
    cases = []
    for curves in (PAPER, OPENSIM):
        wide = replace(curves.active_force_length, width_scale=1.5)
        cases += [
            (f"{curves.name}-tendon", curves.tendon, np.linspace(0.97, 1.07, 41)),
            (f"{curves.name}-active", curves.active_force_length, np.linspace(0.3, 1.8, 61)),
            (f"{curves.name}-active-wide", wide, np.linspace(0.3, 1.8, 61)),
            (f"{curves.name}-passive", curves.passive_force_length, np.linspace(0.3, 1.8, 61)),
            (f"{curves.name}-fv", curves.force_velocity, np.linspace(-1.2, 1.2, 61)),
        ]
    return cases


@pytest.mark.parametrize("name, curve, x", _curve_cases(), ids=[c[0] for c in _curve_cases()])
def test_derivative_matches_central_difference(name, curve, x):
    numeric = _central_difference(curve, x)
    np.testing.assert_allclose(curve.derivative(x), numeric, rtol=1e-6, atol=1e-7)


def test_tendon_derivative_per_muscle_stiffness():
    ft = PAPER.tendon
    x = np.linspace(0.98, 1.06, 9)
    numeric = (ft(x + 1e-6, kT=20.0) - ft(x - 1e-6, kT=20.0)) / 2e-6
    np.testing.assert_allclose(ft.derivative(x, kT=20.0), numeric, rtol=1e-6)


def test_active_width_scale_widens_about_one():
    wide = replace(PAPER.active_force_length, width_scale=1.5)
    narrow = PAPER.active_force_length
    assert wide(1.0) == pytest.approx(narrow(1.0), rel=1e-14)
    for delta in (0.15, 0.3, -0.3):
        assert wide(1.0 + 1.5 * delta) == pytest.approx(narrow(1.0 + delta), rel=1e-12)
    scaled = adjusted_curves(PAPER, active_width_scale=1.5)
    assert scaled.active_force_length(1.45) == pytest.approx(wide(1.45))


def test_no_passive_force():
    curves = adjusted_curves(OPENSIM, ignore_passive=True)
    assert isinstance(curves.passive_force_length, NoPassiveForce)
    x = np.linspace(0.5, 1.8, 5)
    np.testing.assert_array_equal(curves.passive_force_length(x), 0.0)
    np.testing.assert_array_equal(curves.passive_force_length.derivative(x), 0.0)


def test_named_curve_sets():
    assert CurveSet.named("paper") == PAPER
    assert CurveSet.named("opensim") == OPENSIM
    with pytest.raises(ValueError, match="paper.*opensim"):
        CurveSet.named("thelen")


# --------------------------------------------------------------------------- CasADi


def _casadi_cases(curves):
    fv = curves.force_velocity
    return [
        ("tendon", curves.tendon, 1.03),
        ("tendon.derivative", curves.tendon.derivative, 1.03),
        ("tendon.inverse", curves.tendon.inverse, 0.7),
        ("active", curves.active_force_length, 0.83),
        ("active.derivative", curves.active_force_length.derivative, 0.83),
        ("active-wide", replace(curves.active_force_length, width_scale=1.5), 0.83),
        ("passive", curves.passive_force_length, 1.27),
        ("passive.derivative", curves.passive_force_length.derivative, 1.27),
        ("passive.inverse", curves.passive_force_length.inverse, 0.4),
        ("fv", fv, -0.37),
        ("fv.derivative", fv.derivative, -0.37),
        ("fv.inverse", fv.inverse, 0.6),
        ("fv.inverse_extended", fv.inverse_extended, 0.6),
        ("fv.inverse_extended-far-high", fv.inverse_extended, 5.0),
        ("fv.inverse_extended-far-low", fv.inverse_extended, -3.0),
    ]


@BOTH
def test_casadi_symbols_give_numpy_numbers(curves):
    x = ca.SX.sym("x")
    for name, function, value in _casadi_cases(curves):
        expression = function(x)
        assert isinstance(expression, ca.SX), name
        evaluated = float(ca.Function("f", [x], [expression])(value))
        assert evaluated == pytest.approx(float(function(value)), rel=1e-13, abs=1e-15), name


def test_casadi_per_muscle_tendon_stiffness_symbol():
    x, k = ca.SX.sym("x"), ca.SX.sym("k")
    f = ca.Function("f", [x, k], [PAPER.tendon(x, k), PAPER.tendon.inverse(x, k)])
    value, inverse = f(1.02, 28.0)
    assert float(value) == pytest.approx(PAPER.tendon(1.02, kT=28.0), rel=1e-13)
    assert float(inverse) == pytest.approx(PAPER.tendon.inverse(1.02, kT=28.0), rel=1e-13)


def test_casadi_gradient_equals_derivative():
    x = ca.SX.sym("x")
    for curve, value in (
        (PAPER.tendon, 1.02),
        (PAPER.active_force_length, 0.7),
        (OPENSIM.passive_force_length, 1.3),
        (PAPER.force_velocity, 0.4),
    ):
        gradient = ca.Function("g", [x], [ca.gradient(curve(x), x)])
        assert float(gradient(value)) == pytest.approx(float(curve.derivative(value)), rel=1e-12)


# --------------------------------------------------------------------------- SymPy


def _sympy_function(curve_class, *constants):
    symbol = sympy.Symbol("x")
    expression = curve_class(symbol, *[sympy.Float(c, 17) for c in constants]).doit()
    return sympy.lambdify(symbol, expression, "numpy")


def _tendon_constants(t: TendonForceLength):
    return (t.c1, t.c2, t.c3, t.tendon_stiffness)


def _active_constants(a: ActiveForceLength):
    return tuple(c for i in range(3) for c in (a.b1[i], a.b2[i], a.b3[i], a.b4[i]))


def _fv_constants(f: ForceVelocity):
    return (f.d1, f.d2, f.d3, f.d4)


@BOTH
def test_sympy_tendon_with_our_constants(curves):
    forward = _sympy_function(
        biomechanics.TendonForceLengthDeGroote2016, *_tendon_constants(curves.tendon)
    )
    inverse = _sympy_function(
        biomechanics.TendonForceLengthInverseDeGroote2016, *_tendon_constants(curves.tendon)
    )
    lengths = np.linspace(0.98, 1.07, 19)
    np.testing.assert_allclose(curves.tendon(lengths), forward(lengths), rtol=1e-13, atol=1e-15)
    forces = np.linspace(0.0, 3.0, 19)
    np.testing.assert_allclose(curves.tendon.inverse(forces), inverse(forces), rtol=1e-13)


@BOTH
def test_sympy_active_force_length_with_our_constants(curves):
    sympy_curve = _sympy_function(
        biomechanics.FiberForceLengthActiveDeGroote2016,
        *_active_constants(curves.active_force_length),
    )
    lengths = np.linspace(0.3, 1.8, 31)
    np.testing.assert_allclose(
        curves.active_force_length(lengths), sympy_curve(lengths), rtol=1e-12
    )


def test_sympy_passive_force_length_with_our_constants():
    """SymPy's passive curve is the paper's form; OpenSim's shifted curve is not."""
    p = PAPER.passive_force_length
    forward = _sympy_function(biomechanics.FiberForceLengthPassiveDeGroote2016, p.e0, p.kpe)
    inverse = _sympy_function(biomechanics.FiberForceLengthPassiveInverseDeGroote2016, p.e0, p.kpe)
    lengths = np.linspace(0.3, 1.8, 31)
    np.testing.assert_allclose(p(lengths), forward(lengths), rtol=1e-12, atol=1e-15)
    forces = np.linspace(0.0, 2.0, 21)
    np.testing.assert_allclose(p.inverse(forces), inverse(forces), rtol=1e-12)
    # documented difference: OpenSim's curve carries 0.018 FM0 at optimal length
    assert OPENSIM.passive_force_length(1.0) - forward(1.0) == pytest.approx(0.01823, abs=1e-5)


@BOTH
def test_sympy_force_velocity_with_our_constants(curves):
    constants = _fv_constants(curves.force_velocity)
    forward = _sympy_function(biomechanics.FiberForceVelocityDeGroote2016, *constants)
    inverse = _sympy_function(biomechanics.FiberForceVelocityInverseDeGroote2016, *constants)
    v = np.linspace(-1.0, 1.0, 41)
    np.testing.assert_allclose(curves.force_velocity(v), forward(v), rtol=1e-12)
    forces = np.linspace(0.05, 1.75, 41)
    np.testing.assert_allclose(
        curves.force_velocity.inverse(forces), inverse(forces), rtol=1e-11, atol=1e-13
    )


def test_sympy_defaults_differ_from_the_paper():
    """Documentation: SymPy's ``with_defaults`` constants are not the paper's (method.md 4.5)."""
    x = sympy.Symbol("x")
    tendon = biomechanics.TendonForceLengthDeGroote2016.with_defaults(x)
    kT = float(tendon.args[4])
    assert kT == pytest.approx(33.93669377311689)
    assert kT != PAPER.tendon.tendon_stiffness
    sympy_ft_at_one = float(tendon.doit().subs(x, 1.0))
    assert sympy_ft_at_one == pytest.approx(-0.0130, abs=1e-4)
    assert abs(sympy_ft_at_one - PAPER.tendon(1.0)) > 1e-3
    active = biomechanics.FiberForceLengthActiveDeGroote2016.with_defaults(x)
    assert float(active.args[2]) == pytest.approx(1.06)  # b21, ours 1.0550
    assert float(active.doit().subs(x, 1.0)) == pytest.approx(0.99414, abs=1e-5)
