"""Consistency of the four contraction-dynamics formulations and the rigid tendon
(method.md 1.2-1.3): the same physical state must give the same velocities and forces."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_muscles
from muscle_redundancy.physics import musculotendon as mt
from muscle_redundancy.physics.curves import CurveSet, adjusted_curves
from muscle_redundancy.problem.formulation import Formulation

CURVE_SETS = pytest.mark.parametrize(
    "curves",
    [
        CurveSet.paper(),
        CurveSet.opensim(),
        adjusted_curves(CurveSet.paper(), active_width_scale=1.5),
    ],
    ids=["paper", "opensim", "paper-wide"],
)


def random_state(curves, params, seed):
    """A valid physical state, built from a, l~M, v~M, with lMT and F~T consistent with it.

    F~T = (a fact fv + fpas) cos(alpha) (equilibrium, eqs. 4 and 7), l~T = ft^-1(F~T),
    lMT = lT + lM cos(alpha) (eq. 5) with lM sin(alpha) = w (eq. 6).
    """
    rng = np.random.default_rng(seed)
    n = len(params.max_isometric_force_N)
    a = rng.uniform(0.1, 1.0, n)
    l_m_norm = rng.uniform(0.75, 1.3, n)
    v_m_norm = rng.uniform(-0.8, 0.8, n)
    vMT = rng.uniform(-0.4, 0.4, n)
    l_m = l_m_norm * params.optimal_fiber_length_m
    cos_alpha = np.sqrt(l_m**2 - params.fiber_width_m**2) / l_m
    force = (
        a * curves.active_force_length(l_m_norm) * curves.force_velocity(v_m_norm)
        + curves.passive_force_length(l_m_norm)
    ) * cos_alpha
    l_t_norm = curves.tendon.inverse(force, params.tendon_stiffness)
    lMT = l_t_norm * params.tendon_slack_length_m + l_m * cos_alpha
    return {
        "a": a,
        "l_m_norm": l_m_norm,
        "v_m_norm": v_m_norm,
        "vMT": vMT,
        "lMT": lMT,
        "force": force,
        "cos_alpha": cos_alpha,
        "l_t_norm": l_t_norm,
    }


def parameters(curves):
    return mt.MuscleParameters.from_muscles(make_muscles(), curves)


SEEDS = pytest.mark.parametrize("seed", [0, 1, 2])


@CURVE_SETS
@SEEDS
def test_f1_recovers_the_constructed_state(curves, seed):
    params = parameters(curves)
    s = random_state(curves, params, seed)
    rate, state = mt.tendon_force_explicit(curves, params, s["a"], s["force"], s["lMT"], s["vMT"])
    np.testing.assert_allclose(state.normalized_fiber_length, s["l_m_norm"], rtol=1e-10)
    np.testing.assert_allclose(state.normalized_fiber_velocity, s["v_m_norm"], atol=1e-9)
    np.testing.assert_allclose(state.cos_pennation, s["cos_alpha"], rtol=1e-10)
    np.testing.assert_allclose(state.normalized_tendon_length, s["l_t_norm"], rtol=1e-12)
    # dF~T/dt = ft'(l~T) (vMT - vM / cos alpha) / lTs   (S8-S19)
    v_t = s["vMT"] - s["v_m_norm"] * params.max_contraction_velocity_m_per_s / s["cos_alpha"]
    expected = (
        curves.tendon.derivative(s["l_t_norm"], params.tendon_stiffness)
        * v_t
        / (params.tendon_slack_length_m)
    )
    np.testing.assert_allclose(rate, expected, rtol=1e-7, atol=1e-7)


@CURVE_SETS
@SEEDS
def test_f2_recovers_the_constructed_state(curves, seed):
    params = parameters(curves)
    s = random_state(curves, params, seed)
    rate, state = mt.fiber_length_explicit(
        curves, params, s["a"], s["l_m_norm"], s["lMT"], s["vMT"]
    )
    np.testing.assert_allclose(state.normalized_tendon_force, s["force"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(state.normalized_fiber_velocity, s["v_m_norm"], atol=1e-9)
    np.testing.assert_allclose(
        rate,
        s["v_m_norm"] * params.max_contraction_velocity_m_per_s / params.optimal_fiber_length_m,
        atol=1e-8,
    )


@CURVE_SETS
@SEEDS
def test_f1_rate_as_f3_control_zeroes_the_residual(curves, seed):
    params = parameters(curves)
    s = random_state(curves, params, seed)
    rate, f1 = mt.tendon_force_explicit(curves, params, s["a"], s["force"], s["lMT"], s["vMT"])
    u_f = rate / mt.TENDON_FORCE_RATE_SCALE_PER_S
    residual, f3 = mt.tendon_force_implicit(
        curves, params, s["a"], s["force"], u_f, s["lMT"], s["vMT"]
    )
    np.testing.assert_allclose(residual, 0.0, atol=1e-10)
    np.testing.assert_allclose(
        f3.normalized_fiber_velocity, f1.normalized_fiber_velocity, atol=1e-10
    )
    # a different control breaks the equilibrium
    wrong, _ = mt.tendon_force_implicit(
        curves, params, s["a"], s["force"], u_f + 1.0, s["lMT"], s["vMT"]
    )
    assert np.all(np.abs(wrong) > 1e-4)


@CURVE_SETS
@SEEDS
def test_f2_rate_as_f4_control_zeroes_the_residual(curves, seed):
    params = parameters(curves)
    s = random_state(curves, params, seed)
    rate, f2 = mt.fiber_length_explicit(curves, params, s["a"], s["l_m_norm"], s["lMT"], s["vMT"])
    u_v = rate * params.optimal_fiber_length_m / params.max_contraction_velocity_m_per_s
    residual, f4 = mt.fiber_length_implicit(curves, params, s["a"], s["l_m_norm"], u_v, s["lMT"])
    np.testing.assert_allclose(residual, 0.0, atol=1e-10)
    np.testing.assert_allclose(f4.normalized_tendon_force, f2.normalized_tendon_force, rtol=1e-12)
    wrong, _ = mt.fiber_length_implicit(curves, params, s["a"], s["l_m_norm"], u_v + 0.2, s["lMT"])
    assert np.all(np.abs(wrong) > 1e-5)


@CURVE_SETS
@SEEDS
def test_f1_and_f2_agree_at_the_same_physical_state(curves, seed):
    """F~T from l~M (F2), then F1 at that F~T: same fiber length, velocity and pennation, and
    dF~T/dt (F1) = ft'(l~T) dl~T/dt with dlT/dt = vMT - d(lM cos alpha)/dt from dl~M/dt (F2)."""
    params = parameters(curves)
    s = random_state(curves, params, seed)
    rate2, f2 = mt.fiber_length_explicit(curves, params, s["a"], s["l_m_norm"], s["lMT"], s["vMT"])
    rate1, f1 = mt.tendon_force_explicit(
        curves, params, s["a"], f2.normalized_tendon_force, s["lMT"], s["vMT"]
    )
    np.testing.assert_allclose(f1.normalized_fiber_length, s["l_m_norm"], rtol=1e-10)
    np.testing.assert_allclose(
        f1.normalized_fiber_velocity, f2.normalized_fiber_velocity, atol=1e-9
    )
    np.testing.assert_allclose(f1.cos_pennation, f2.cos_pennation, rtol=1e-10)
    np.testing.assert_allclose(f1.normalized_tendon_length, f2.normalized_tendon_length, rtol=1e-12)
    # chain rule through the geometry, by a finite difference of lM cos(alpha) = sqrt(lM^2 - w^2)
    l_m = s["l_m_norm"] * params.optimal_fiber_length_m
    h = 1e-7
    along = np.sqrt(l_m**2 - params.fiber_width_m**2)
    along_next = np.sqrt(
        (l_m + h * rate2 * params.optimal_fiber_length_m) ** 2 - params.fiber_width_m**2
    )
    v_t = s["vMT"] - (along_next - along) / h
    expected = curves.tendon.derivative(f2.normalized_tendon_length, params.tendon_stiffness) * (
        v_t / params.tendon_slack_length_m
    )
    np.testing.assert_allclose(rate1, expected, rtol=1e-5, atol=1e-5)


@CURVE_SETS
def test_explicit_rate_matches_a_time_step_of_the_state(curves):
    """Integrate F2 one small step and compare the change of F~T with F1's rate."""
    params = parameters(curves)
    s = random_state(curves, params, 7)
    dt = 1e-7
    rate2, f2 = mt.fiber_length_explicit(curves, params, s["a"], s["l_m_norm"], s["lMT"], s["vMT"])
    rate1, _ = mt.tendon_force_explicit(
        curves, params, s["a"], f2.normalized_tendon_force, s["lMT"], s["vMT"]
    )
    _, later = mt.fiber_length_explicit(
        curves, params, s["a"], s["l_m_norm"] + dt * rate2, s["lMT"] + dt * s["vMT"], s["vMT"]
    )
    numeric = (later.normalized_tendon_force - f2.normalized_tendon_force) / dt
    np.testing.assert_allclose(rate1, numeric, rtol=1e-4, atol=1e-4)


@CURVE_SETS
@SEEDS
def test_rigid_tendon_matches_the_implicit_residuals_at_slack_length(curves, seed):
    """With l~T = 1 (F~T = ft(1)) and no tendon velocity (uF = 0), the F3 residual's fiber term
    is the rigid-tendon force; the same holds for F4 at the rigid fiber length and velocity."""
    params = parameters(curves)
    s = random_state(curves, params, seed)
    lMT = (
        params.tendon_slack_length_m
        + s["l_m_norm"] * params.optimal_fiber_length_m * s["cos_alpha"]
    )
    rigid = mt.rigid_tendon(curves, params, s["a"], lMT, s["vMT"])
    np.testing.assert_allclose(rigid.normalized_fiber_length, s["l_m_norm"], rtol=1e-10)
    np.testing.assert_allclose(rigid.normalized_tendon_length, 1.0)
    np.testing.assert_allclose(
        rigid.normalized_fiber_velocity,
        s["vMT"] * s["cos_alpha"] / params.max_contraction_velocity_m_per_s,
        rtol=1e-10,
    )
    slack_force = curves.tendon(1.0, params.tendon_stiffness)
    residual3, state3 = mt.tendon_force_implicit(
        curves, params, s["a"], slack_force, np.zeros_like(s["a"]), lMT, s["vMT"]
    )
    np.testing.assert_allclose(state3.normalized_tendon_length, 1.0, atol=1e-12)
    np.testing.assert_allclose(residual3 + slack_force, rigid.normalized_tendon_force, atol=1e-10)
    residual4, state4 = mt.fiber_length_implicit(
        curves, params, s["a"], rigid.normalized_fiber_length, rigid.normalized_fiber_velocity, lMT
    )
    # F4's residual is in tendon-length form: ft^-1(fiber force) - l~T, with l~T = 1 here
    np.testing.assert_allclose(state4.normalized_tendon_length, 1.0, atol=1e-12)
    np.testing.assert_allclose(
        curves.tendon(1.0 + residual4, params.tendon_stiffness),
        rigid.normalized_tendon_force,
        atol=1e-10,
    )
    np.testing.assert_allclose(
        state4.normalized_tendon_force, rigid.normalized_tendon_force, atol=1e-10
    )
    # linear in a: F~T = active a + passive
    active, passive, l_m_norm, v_m_norm = mt.rigid_tendon_force_coefficients(
        curves, params, lMT, s["vMT"]
    )
    np.testing.assert_allclose(active * s["a"] + passive, rigid.normalized_tendon_force, atol=1e-12)
    np.testing.assert_allclose(l_m_norm, rigid.normalized_fiber_length)
    np.testing.assert_allclose(v_m_norm, rigid.normalized_fiber_velocity)


def test_f3_residual_has_no_division_by_activation():
    """At a = 0 F3 and F4 stay finite (F1/F2 divide by a, method.md 5.4)."""
    curves = CurveSet.paper()
    params = parameters(curves)
    s = random_state(curves, params, 4)
    zero = np.zeros_like(s["a"])
    r3, _ = mt.tendon_force_implicit(curves, params, zero, s["force"], zero, s["lMT"], s["vMT"])
    r4, st4 = mt.fiber_length_implicit(curves, params, zero, s["l_m_norm"], zero, s["lMT"])
    assert np.all(np.isfinite(r3)) and np.all(np.isfinite(r4))
    # at a = 0 the (tendon-length form) residual compares the tendon length that the passive
    # force along the tendon would stretch to with the geometric tendon length
    passive_along = curves.passive_force_length(s["l_m_norm"]) * st4.cos_pennation
    np.testing.assert_allclose(
        r4,
        curves.tendon.inverse(passive_along, params.tendon_stiffness)
        - st4.normalized_tendon_length,
    )


def test_geometry_round_trip():
    curves = CurveSet.paper()
    params = parameters(curves)
    s = random_state(curves, params, 5)
    l_t, cos_f = mt.geometry_from_fiber_length(params, s["lMT"], s["l_m_norm"])
    l_m, cos_t = mt.geometry_from_tendon_length(params, s["lMT"], l_t)
    np.testing.assert_allclose(l_m / params.optimal_fiber_length_m, s["l_m_norm"], rtol=1e-12)
    np.testing.assert_allclose(cos_f, cos_t, rtol=1e-12)
    # constant width: lM sin(alpha) = lM0 sin(alpha0)
    np.testing.assert_allclose(l_m * np.sqrt(1 - cos_t**2), params.fiber_width_m, atol=1e-12)


def test_formulations_on_casadi_symbols_match_numpy():
    curves = CurveSet.paper()
    params = parameters(curves)
    s = random_state(curves, params, 6)
    n = len(s["a"])
    a, x, u, lmt, vmt = (ca.SX.sym(name, n) for name in ("a", "x", "u", "lmt", "vmt"))
    f1, _ = mt.tendon_force_explicit(curves, params, a, x, lmt, vmt)
    f2, _ = mt.fiber_length_explicit(curves, params, a, x, lmt, vmt)
    f3, _ = mt.tendon_force_implicit(curves, params, a, x, u, lmt, vmt)
    f4, _ = mt.fiber_length_implicit(curves, params, a, x, u, lmt)
    function = ca.Function("f", [a, x, u, lmt, vmt], [f1, f2, f3, f4])
    u_value = np.full(n, 0.3)
    got = function(s["a"], s["force"], u_value, s["lMT"], s["vMT"])
    np.testing.assert_allclose(
        np.array(got[0]).ravel(),
        mt.tendon_force_explicit(curves, params, s["a"], s["force"], s["lMT"], s["vMT"])[0],
        rtol=1e-10,
        atol=1e-10,
    )
    np.testing.assert_allclose(
        np.array(got[2]).ravel(),
        mt.tendon_force_implicit(curves, params, s["a"], s["force"], u_value, s["lMT"], s["vMT"])[
            0
        ],
        rtol=1e-10,
        atol=1e-12,
    )
    got = function(s["a"], s["l_m_norm"], u_value, s["lMT"], s["vMT"])
    np.testing.assert_allclose(
        np.array(got[1]).ravel(),
        mt.fiber_length_explicit(curves, params, s["a"], s["l_m_norm"], s["lMT"], s["vMT"])[0],
        rtol=1e-10,
        atol=1e-10,
    )
    np.testing.assert_allclose(
        np.array(got[3]).ravel(),
        mt.fiber_length_implicit(curves, params, s["a"], s["l_m_norm"], u_value, s["lMT"])[0],
        rtol=1e-10,
        atol=1e-12,
    )


def test_muscle_parameters_from_muscles():
    muscles = make_muscles()
    curves = CurveSet.paper()
    params = mt.MuscleParameters.from_muscles(muscles, curves)
    assert len(params.max_isometric_force_N) == len(muscles)
    np.testing.assert_allclose(
        params.max_contraction_velocity_m_per_s, 10 * params.optimal_fiber_length_m
    )
    np.testing.assert_allclose(params.tendon_stiffness, 35.0)
    soleus = [m.name for m in muscles].index("soleus_r")
    assert params.fiber_width_m[soleus] == pytest.approx(0.0440 * np.sin(np.deg2rad(25.0)))
    stiff = [m.with_changes(tendon_stiffness=20.0) if i == 0 else m for i, m in enumerate(muscles)]
    params = mt.MuscleParameters.from_muscles(stiff, CurveSet.opensim())
    assert params.tendon_stiffness[0] == 20.0
    assert params.tendon_stiffness[1] == pytest.approx(36.5665, abs=1e-4)
    sub = params.subset([0, 2])
    np.testing.assert_array_equal(sub.max_isometric_force_N, params.max_isometric_force_N[[0, 2]])


# --------------------------------------------------------------------------- the enum


@pytest.mark.parametrize(
    "formulation, contraction, tendon_force, fiber_length, implicit",
    [
        (Formulation.TENDON_FORCE_EXPLICIT, True, True, False, False),
        (Formulation.FIBER_LENGTH_EXPLICIT, True, False, True, False),
        (Formulation.TENDON_FORCE_IMPLICIT, True, True, False, True),
        (Formulation.FIBER_LENGTH_IMPLICIT, True, False, True, True),
        (Formulation.RIGID_TENDON, False, False, False, False),
    ],
)
def test_formulation_properties(formulation, contraction, tendon_force, fiber_length, implicit):
    assert formulation.has_contraction_state is contraction
    assert formulation.state_is_tendon_force is tendon_force
    assert formulation.state_is_fiber_length is fiber_length
    assert formulation.is_implicit is implicit
    assert formulation.value in formulation.label or formulation is Formulation.RIGID_TENDON


def test_formulation_values_are_the_paper_numbers():
    assert [f.value for f in Formulation] == ["F1", "F2", "F3", "F4", "rigid"]
    assert Formulation("F3") is Formulation.TENDON_FORCE_IMPLICIT
    assert Formulation.RIGID_TENDON.label == "rigid tendon"
    assert "explicit" in Formulation.TENDON_FORCE_EXPLICIT.label
    assert "implicit" in Formulation.FIBER_LENGTH_IMPLICIT.label
    with pytest.raises(ValueError):
        Formulation("F5")


@CURVE_SETS
def test_time_varying_bounds_are_the_other_states_bounds(curves):
    """The bounds on F~T derived from the l~M bounds (and vice versa) map onto each other."""
    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.problem.formulation import Formulation
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.transcription.bounds import state_bounds

    trial = make_example().trial
    settings = Settings()
    params = mt.MuscleParameters.from_muscles(trial.muscles, curves)
    inputs = trial.splines().evaluate(trial.time_s)
    M = len(trial.muscles)
    low, high = state_bounds(
        Formulation.TENDON_FORCE_IMPLICIT, settings, trial, params, curves, inputs
    )
    for bound in (low[M:], high[M:]):
        interior = (bound > 1e-9) & (bound < 3 - 1e-9)  # not clipped to F~T's own bounds
        l_t = curves.tendon.inverse(bound.T, params.tendon_stiffness) * params.tendon_slack_length_m
        l_m, _ = mt.geometry_from_tendon_length(params, inputs.lengths_m, l_t)
        l_m_norm = (l_m / params.optimal_fiber_length_m).T
        on_a_bound = np.isclose(l_m_norm, 1.6) | np.isclose(
            l_m_norm,
            np.maximum(
                0.4, np.sin([m.pennation_angle_at_optimal_rad for m in trial.muscles]) + 0.05
            )[:, None],
        )
        assert np.all(on_a_bound[interior])


@CURVE_SETS
@pytest.mark.parametrize(
    "bounds, expected",
    [
        # every fiber of the example is shorter than 1.3 optimal lengths with a slack tendon
        ({"lower": 1.3, "upper": 1.6}, "optimal lengths long (tendon force at its lower bound"),
        # and some longer than 0.6 with the tendon at F~T = 3
        ({"lower": 0.55, "upper": 0.6}, "optimal lengths long (tendon force at its upper bound"),
    ],
)
def test_contradictory_fiber_and_tendon_force_bounds_are_an_error(curves, bounds, expected):
    """Where no tendon force within its bounds puts the fiber within its bounds, every
    compliant formulation is infeasible: said, naming the muscle, not clipped into a solution
    that breaks the fiber bound. Rigid tendons have no fiber-length bounds."""
    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.problem.formulation import Formulation
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.transcription.bounds import fiber_bound_conflicts, state_bounds

    trial = make_example().trial
    settings = Settings(fiber_length_bounds=bounds)
    params = mt.MuscleParameters.from_muscles(trial.muscles, curves)
    inputs = trial.splines().evaluate(trial.time_s)
    conflicts = fiber_bound_conflicts(settings, trial, params, curves, inputs)
    assert any(expected in c for c in conflicts)
    assert all(c.startswith("muscle '") for c in conflicts)
    for formulation in ("F1", "F2", "F3", "F4"):
        with pytest.raises(ValueError, match="cannot both hold .the problem is infeasible"):
            state_bounds(Formulation(formulation), settings, trial, params, curves, inputs)
    state_bounds(Formulation.RIGID_TENDON, settings, trial, params, curves, inputs)
    assert not fiber_bound_conflicts(Settings(), trial, params, curves, inputs)


@CURVE_SETS
def test_a_tendon_longer_than_the_muscle_tendon_unit_is_a_conflict(curves):
    """A tendon slack length beyond the longest muscle-tendon length leaves no fiber at all, at
    every time: said, naming the lengths (it once passed as no conflict)."""
    import dataclasses

    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.transcription.bounds import fiber_bound_conflicts

    trial = make_example().trial
    first = trial.muscles[0]
    too_long = first.with_changes(
        tendon_slack_length_m=float(trial.geometry.lengths_m[:, 0].max()) + 0.01
    )
    trial = dataclasses.replace(trial, muscles=(too_long, *trial.muscles[1:]))
    params = mt.MuscleParameters.from_muscles(trial.muscles, curves)
    inputs = trial.splines().evaluate(trial.time_s)
    conflicts = fiber_bound_conflicts(Settings(), trial, params, curves, inputs)
    assert len(conflicts) == 1 and conflicts[0].startswith(f"muscle {first.name!r}")
    assert "longer than the whole muscle-tendon unit" in conflicts[0]
