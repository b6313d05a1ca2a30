"""First-order activation dynamics with a smooth tanh switch (De Groote et al. 2016, eqs. 1-2).

    f = 0.5 tanh(b (e - a))                                            (1)
    da/dt = [ (f + 0.5)/(tau_a (0.5 + 1.5 a)) + (0.5 + 1.5 a)(0.5 - f)/tau_d ] (e - a)   (2)

With the paper's b = 0.1 the switch barely switches (|f| <= 0.05): activation and deactivation
are nearly averaged. OpenSim suggests b = 10 for rates that follow tau_a and tau_d.
"""

from __future__ import annotations

from dataclasses import dataclass

from .backend import math_for


@dataclass(frozen=True)
class ActivationDynamics:
    """Winters-type activation dynamics; times in seconds, e and a normalized in [0, 1]."""

    activation_time_constant_s: float = 0.015
    deactivation_time_constant_s: float = 0.060
    smoothing: float = 0.1

    def __post_init__(self) -> None:
        if not (self.activation_time_constant_s > 0 and self.deactivation_time_constant_s > 0):
            raise ValueError("activation and deactivation time constants must be positive")
        if not self.smoothing > 0:
            raise ValueError("the tanh smoothing b must be positive")

    def derivative(self, excitation, activation):
        """da/dt in 1/s (eq. 2)."""
        m = math_for(excitation, activation)
        f = 0.5 * m.tanh(self.smoothing * (excitation - activation))
        tau_a = self.activation_time_constant_s
        tau_d = self.deactivation_time_constant_s
        g = 0.5 + 1.5 * activation
        return ((f + 0.5) / (tau_a * g) + g * (0.5 - f) / tau_d) * (excitation - activation)

    def excitation_for(self, activation, activation_rate):
        """The excitation e that gives da/dt for activation a, by Newton's method on eq. 2.

        NumPy only (used to build initial guesses and the synthetic example).
        """
        import numpy as np

        a = np.asarray(activation, dtype=float)
        rate = np.asarray(activation_rate, dtype=float)
        g = 0.5 + 1.5 * a
        # first guess from the averaged time constant (b -> 0: f = 0)
        e = a + rate / (
            0.5 / (self.activation_time_constant_s * g)
            + 0.5 * g / self.deactivation_time_constant_s
        )
        for _ in range(20):
            residual = self.derivative(e, a) - rate
            step = 1e-7
            slope = (self.derivative(e + step, a) - self.derivative(e - step, a)) / (2 * step)
            e = e - residual / slope
        return e
