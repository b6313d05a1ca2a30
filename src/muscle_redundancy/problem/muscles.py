"""Muscle parameters: the five Hill-model parameters of each muscle plus its tendon stiffness.

Everything here is in SI units, named with the unit; normalized quantities are marked as such.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Muscle:
    """One muscle-tendon unit (De Groote et al. 2016, eqs. 3-7).

    Attributes
    ----------
    name: the muscle's name as in the OpenSim model.
    max_isometric_force_N: FM0.
    optimal_fiber_length_m: lM0.
    tendon_slack_length_m: lTs.
    pennation_angle_at_optimal_rad: alpha0.
    max_contraction_velocity_m_per_s: vMmax (OpenSim: max_contraction_velocity x lM0).
    tendon_stiffness: kT of the tendon force-length curve (dimensionless); None uses the
        curve set's default (35 for the paper's curves).
    """

    name: str
    max_isometric_force_N: float
    optimal_fiber_length_m: float
    tendon_slack_length_m: float
    pennation_angle_at_optimal_rad: float = 0.0
    max_contraction_velocity_m_per_s: float | None = None
    tendon_stiffness: float | None = None

    def __post_init__(self) -> None:
        problems = []
        for field, value in (
            ("max_isometric_force_N", self.max_isometric_force_N),
            ("optimal_fiber_length_m", self.optimal_fiber_length_m),
            ("tendon_slack_length_m", self.tendon_slack_length_m),
        ):
            if not (
                isinstance(value, numbers.Real)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and value > 0
            ):
                problems.append(f"{field} must be a positive finite number, got {value!r}")
        alpha = self.pennation_angle_at_optimal_rad
        if not (math.isfinite(alpha) and 0 <= alpha < math.pi / 2):
            in_degrees = (f" (radians: {alpha!r} degrees would be {math.radians(alpha):.4g})"
                          if math.isfinite(alpha) and math.pi / 2 <= alpha < 90 else "")
            problems.append(
                f"pennation_angle_at_optimal_rad must be in [0, pi/2), got {alpha!r}{in_degrees}"
            )
        if self.max_contraction_velocity_m_per_s is None:
            object.__setattr__(
                self, "max_contraction_velocity_m_per_s", 10.0 * self.optimal_fiber_length_m
            )
        elif not self.max_contraction_velocity_m_per_s > 0:
            problems.append("max_contraction_velocity_m_per_s must be positive")
        if self.tendon_stiffness is not None and not self.tendon_stiffness > 0:
            problems.append(f"tendon_stiffness must be positive, got {self.tendon_stiffness!r}")
        if problems:
            raise ValueError(f"muscle {self.name!r}: " + "; ".join(problems))

    @property
    def fiber_width_m(self) -> float:
        """Constant fiber-bundle height w = lM0 sin(alpha0) (eq. 6)."""
        return self.optimal_fiber_length_m * math.sin(self.pennation_angle_at_optimal_rad)

    def with_changes(self, **changes) -> Muscle:
        """A copy with some parameters changed (e.g. ``tendon_stiffness=20``). A new
        ``optimal_fiber_length_m`` without a new ``max_contraction_velocity_m_per_s`` keeps
        vMmax in optimal fiber lengths per second (OpenSim's ``max_contraction_velocity``), so
        vMmax scales with lM0."""
        if (
            "optimal_fiber_length_m" in changes
            and "max_contraction_velocity_m_per_s" not in changes
            and isinstance(changes["optimal_fiber_length_m"], numbers.Real)
            and math.isfinite(changes["optimal_fiber_length_m"])
            and changes["optimal_fiber_length_m"] > 0  # else __post_init__ names the value
        ):
            per_optimal_length = self.max_contraction_velocity_m_per_s / self.optimal_fiber_length_m
            changes["max_contraction_velocity_m_per_s"] = (
                per_optimal_length * changes["optimal_fiber_length_m"]
            )
        return replace(self, **changes)
