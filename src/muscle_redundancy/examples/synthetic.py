"""A built-in lower-limb walking example with a known answer.

A deterministic generator of a synthetic trial: right hip flexion, knee and ankle (sagittal),
nine muscles with plausible parameters (after the gait10dof18musc model), smooth gait-like joint
angles over one 1-s cycle, muscle-tendon lengths consistent with the moment arms
(dlMT/dq = -d exactly) and joint moments from a forward simulation of the same muscle model
(paper curves, activation and compliant-tendon dynamics) under a known excitation pattern.

The true excitations are not the optimum of the effort cost, but the joint moments are exactly
producible by the muscles, so a solve must match them with small reserves, and its tendon
forces can be compared with the simulated ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..physics import musculotendon as mt
from ..physics.activation import ActivationDynamics
from ..physics.curves import CurveSet
from ..problem.muscle_geometry import MuscleGeometry
from ..problem.muscles import Muscle
from ..problem.trial import Trial

COORDINATES = ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")

#: name, FM0 (N), lM0 (m), lTs (m), alpha0 (deg), moment arms (m) about hip, knee, ankle at q=0,
#: their slope with the angle (m/rad), excitation burst centre (fraction of cycle), height, width
_MUSCLES = (
    (
        "hamstrings_r",
        2594.0,
        0.0976,
        0.319,
        0.0,
        (-0.060, -0.030, 0.0),
        (0.010, -0.010, 0.0),
        0.95,
        0.35,
        8.0,
    ),
    (
        "bifemsh_r",
        804.0,
        0.1730,
        0.089,
        23.0,
        (0.0, -0.030, 0.0),
        (0.0, -0.008, 0.0),
        0.70,
        0.25,
        8.0,
    ),
    (
        "glut_max_r",
        1944.0,
        0.1569,
        0.111,
        0.0,
        (-0.055, 0.0, 0.0),
        (0.015, 0.0, 0.0),
        0.05,
        0.40,
        8.0,
    ),
    (
        "iliopsoas_r",
        2342.0,
        0.1066,
        0.142,
        7.0,
        (0.035, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        0.55,
        0.35,
        8.0,
    ),
    (
        "rect_fem_r",
        1169.0,
        0.0759,
        0.336,
        5.0,
        (0.030, 0.035, 0.0),
        (0.0, 0.008, 0.0),
        0.58,
        0.20,
        10.0,
    ),
    ("vasti_r", 5000.0, 0.0993, 0.130, 3.0, (0.0, 0.045, 0.0), (0.0, 0.010, 0.0), 0.08, 0.40, 10.0),
    (
        "gastroc_r",
        2241.0,
        0.0510,
        0.384,
        17.0,
        (0.0, -0.020, -0.050),
        (0.0, -0.005, 0.0),
        0.40,
        0.45,
        10.0,
    ),
    (
        "soleus_r",
        3549.0,
        0.0440,
        0.248,
        25.0,
        (0.0, 0.0, -0.050),
        (0.0, 0.0, -0.005),
        0.38,
        0.40,
        8.0,
    ),
    (
        "tib_ant_r",
        1579.0,
        0.0683,
        0.243,
        5.0,
        (0.0, 0.0, 0.040),
        (0.0, 0.0, 0.004),
        0.70,
        0.35,
        6.0,
    ),
)


@dataclass(frozen=True)
class SyntheticExample:
    """The trial and its ground truth (at the trial's sample times)."""

    trial: Trial
    angles_rad: np.ndarray  # (n, 3)
    excitations: np.ndarray  # (n, M) the known excitation pattern
    activations: np.ndarray  # (n, M) simulated
    tendon_forces_N: np.ndarray  # (n, M) simulated


def joint_angles_rad(time_s: np.ndarray) -> np.ndarray:
    """Gait-like hip flexion, knee angle (negative = flexion) and ankle angle, 1-s cycle."""
    phase = 2 * np.pi * np.asarray(time_s)
    hip = 0.20 + 0.40 * np.cos(phase) + 0.05 * np.sin(2 * phase)
    knee = (
        -0.55
        + 0.25 * np.cos(phase + 0.3)
        - 0.30 * np.cos(2 * phase - 1.0)
        + 0.05 * np.sin(3 * phase)
    )
    ankle = 0.02 + 0.15 * np.sin(phase - 0.8) + 0.10 * np.cos(2 * phase + 0.4)
    return np.stack([hip, knee, ankle], axis=-1)


def joint_velocities_rad_per_s(time_s: np.ndarray, step_s: float = 1e-6) -> np.ndarray:
    return (joint_angles_rad(time_s + step_s) - joint_angles_rad(time_s - step_s)) / (2 * step_s)


def _burst(time_s, centre, height, concentration):
    """A periodic smooth burst (von Mises shape) on a 1-s cycle."""
    return height * np.exp(
        concentration * (np.cos(2 * np.pi * (np.asarray(time_s) - centre)) - 1.0)
    )


def make_muscles() -> tuple[Muscle, ...]:
    return tuple(
        Muscle(name, fm0, lm0, lts, np.deg2rad(alpha), 10.0 * lm0)
        for name, fm0, lm0, lts, alpha, *_ in _MUSCLES
    )


def _moment_arm_tables():
    r0 = np.array([row[5] for row in _MUSCLES])
    r1 = np.array([row[6] for row in _MUSCLES])
    return r0, r1


def geometry_at(time_s: np.ndarray, muscles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lMT (n, M), vMT (n, M), moment arms (n, M, 3)).

    d = r0 + r1 q and lMT = L0 - integral of d dq, so dlMT/dq = -d exactly.
    """
    q = joint_angles_rad(time_s)
    qdot = joint_velocities_rad_per_s(time_s)
    r0, r1 = _moment_arm_tables()
    arms = r0[None] + r1[None] * q[:, None, :]
    # L0 puts the fiber at optimal length with a slightly stretched tendon at the cycle's
    # mean angles, so fibers stay near the plateau of the force-length curve
    lm0 = np.array([m.optimal_fiber_length_m for m in muscles])
    lts = np.array([m.tendon_slack_length_m for m in muscles])
    alpha0 = np.array([m.pennation_angle_at_optimal_rad for m in muscles])
    reference = lts * 1.01 + lm0 * np.cos(alpha0)
    q_mean = joint_angles_rad(np.linspace(0.0, 1.0, 200, endpoint=False)).mean(axis=0)

    def excursion(angles):
        return (r0[None] * angles[:, None, :] + 0.5 * r1[None] * angles[:, None, :] ** 2).sum(
            axis=2
        )

    lengths = reference[None] - (excursion(q) - excursion(q_mean[None]))
    velocities = -(arms * qdot[:, None, :]).sum(axis=2)
    return lengths, velocities, arms


def true_excitations(time_s) -> np.ndarray:
    t = np.asarray(time_s)
    return np.stack(
        [0.03 + _burst(t, centre, height, width) for *_, centre, height, width in _MUSCLES], axis=-1
    )


def make_example(sample_rate_Hz: float = 100.0, padding_s: float = 0.1) -> SyntheticExample:
    """Simulate the known excitation pattern and build the trial (window 0-1 s, padded data)."""
    muscles = make_muscles()
    curves = CurveSet.paper()
    params = mt.MuscleParameters.from_muscles(muscles, curves)
    activation = ActivationDynamics()
    M = len(muscles)

    def rhs(t, y):
        a, ft = y[:M], np.clip(y[M:], 1e-4, None)
        lMT, vMT, _ = geometry_at(np.array([t]), muscles)
        e = true_excitations(np.array([t]))[0]
        dft, _ = mt.tendon_force_explicit(curves, params, a, ft, lMT[0], vMT[0])
        return np.r_[activation.derivative(e, a), dft]

    # start one cycle early so the initial state is forgotten; the cycle is periodic
    t_start = -1.0 - padding_s
    y0 = np.r_[true_excitations(np.array([t_start]))[0], np.full(M, 0.1)]
    time = np.arange(-padding_s, 1.0 + padding_s + 1e-9, 1.0 / sample_rate_Hz)
    simulation = solve_ivp(
        rhs,
        (t_start, time[-1]),
        y0,
        method="LSODA",
        t_eval=time,
        rtol=1e-9,
        atol=1e-10,
        max_step=0.005,
    )
    if not simulation.success:  # pragma: no cover - deterministic
        raise RuntimeError(f"forward simulation of the example failed: {simulation.message}")
    a, ft = simulation.y[:M].T, simulation.y[M:].T
    lengths, _, arms = geometry_at(time, muscles)
    forces = ft * params.max_isometric_force_N[None]
    moments = np.einsum("nmk,nm->nk", arms, forces)
    geometry = MuscleGeometry(time, tuple(m.name for m in muscles), COORDINATES, lengths, arms)
    trial = Trial(muscles, geometry, moments, window_s=(0.0, 1.0), name="synthetic_gait")
    return SyntheticExample(trial, joint_angles_rad(time), true_excitations(time), a, forces)


def two_leg_trial(trial: Trial) -> Trial:
    """The trial with a left leg added: copies of every muscle and coordinate (``_r`` ->
    ``_l``) driven by the time-reversed data, so that no muscle links the two legs."""
    from dataclasses import replace

    g = trial.geometry
    M, K = len(g.muscle_names), len(g.coordinate_names)
    arms = np.zeros((len(g.time_s), 2 * M, 2 * K))
    arms[:, :M, :K] = g.moment_arms_m
    arms[:, M:, K:] = g.moment_arms_m[::-1]
    left = tuple(replace(m, name=m.name.replace("_r", "_l")) for m in trial.muscles)
    geometry = MuscleGeometry(
        g.time_s,
        g.muscle_names + tuple(m.name for m in left),
        g.coordinate_names + tuple(c.replace("_r", "_l") for c in g.coordinate_names),
        np.hstack([g.lengths_m, g.lengths_m[::-1]]),
        arms,
    )
    moments = np.hstack([trial.moments_Nm, np.asarray(trial.moments_Nm)[::-1]])
    return Trial(trial.muscles + left, geometry, moments, trial.window_s, f"{trial.name}_two_legs")
