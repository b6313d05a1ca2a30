"""The result of a solve: status, statistics and the time series, as tables.

A solution whose solver did not converge keeps its numbers (for diagnosis) but says so:
``converged`` is False, ``status`` gives IPOPT's reason, and ``require_converged()`` raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

#: an activation this high in a muscle that only cancels a negative passive force (the
#: workflow's ``info['passive_force_cancelling_muscles']``) is the upper bound: see
#: ``non_convergence_advice``
SATURATED_ACTIVATION = 0.95


def non_convergence_advice(solution: Solution) -> str:
    """What to try after a solve that did not converge, from its IPOPT status and the
    settings it used (field names of ``Settings``)."""
    settings = solution.settings or {}
    solver = settings.get("solver") or {}
    status = solution.status
    if getattr(solution, "formulation", None) == "static-optimization":
        return (
            "The static optimization found no activations meeting the moments at every "
            f"frame: the reserves (reserve_scale_Nm {settings.get('reserve_scale_Nm')}, "
            f"reserve_control_limit {settings.get('reserve_control_limit')}) may be too small "
            "for them, or the muscles too few or too weak: raise the reserves or add muscles"
        )
    hot_start = (getattr(solution, "info", None) or {}).get(
        "initial_guess_static_optimization_failed")
    if hot_start:
        # more iterations cannot reach moments that are out of reach
        return (
            f"The rigid-tendon static optimization of the initial guess had failed: "
            f"{hot_start}. If the compliant tendons cannot make up for it either, more "
            "iterations will not help: check the moments file there (units, spikes), raise the "
            f"reserves (reserve_control_limit {settings.get('reserve_control_limit')}, "
            f"reserve_scale_Nm {settings.get('reserve_scale_Nm')}), or add muscles"
        )
    if status == "Maximum_Iterations_Exceeded":
        return (
            f"IPOPT stopped at its iteration limit ({solver.get('max_iterations')}, "
            "settings.solver.max_iterations): raise it, or start from the static-optimization "
            "initial guess"
            if settings.get("initial_guess") != "static-optimization"
            else f"IPOPT stopped at its iteration limit ({solver.get('max_iterations')}, "
            "settings.solver.max_iterations): raise it"
        )
    if status in ("Infeasible_Problem_Detected", "Restoration_Failed"):
        held = sorted(
            muscle
            for muscle, activation in _passive_force_cancelling(solution).items()
            if activation >= SATURATED_ACTIVATION
        )
        if held:  # reserves cannot help these: no activation holds such a fiber
            return (
                f"In the last iterate {', '.join(held)} reach full activation with a slack "
                "tendon on a short fiber, where the "
                f"{settings.get('curve_set')!r} passive force-length curve is negative: even "
                "full activation cannot hold such a fiber, and more reserve does not change "
                "that. settings.curve_set = 'opensim' (a passive force never negative) or "
                "settings.ignore_passive_fiber_force = true removes that force; otherwise check "
                "those muscles' tendon slack and optimal fiber lengths in the model (their "
                "fibers are that short because the tendon takes up the path)"
            )
        return (
            "IPOPT could not reach a point meeting all constraints: the reserves "
            "(reserve_scale_Nm "
            f"{settings.get('reserve_scale_Nm')}, reserve_control_limit "
            f"{settings.get('reserve_control_limit')}) may be too small for the moments, or the "
            "bounds (fiber_length_bounds, tendon_force_bounds, activation_lower_bound) too tight "
            "for these muscles: raise the reserves, loosen the bounds, or add muscles"
        )
    tips = []
    if settings.get("initial_guess") != "static-optimization":
        tips.append("the static-optimization initial guess")
    if settings.get("formulation") != "F3":
        tips.append("formulation F3")
    tips += ["more iterations (settings.solver.max_iterations)", "a finer mesh"]
    return "Try " + ", ".join(tips[:-1]) + " or " + tips[-1] + "."


def _passive_force_cancelling(solution) -> dict:
    """Muscle -> its largest activation at a slack tendon on a short fiber (see
    ``passive_force_cancelling``): as the workflow recorded it in ``info``, else found in the
    solution's tables (a solution of ``solve()``)."""
    info = getattr(solution, "info", None) or {}
    if "passive_force_cancelling_muscles" in info:
        return info["passive_force_cancelling_muscles"] or {}
    if getattr(solution, "fiber_lengths_normalized", None) is None or not solution.settings:
        return {}
    from ..problem.settings import Settings
    from .passive_force_cancelling import cancelled_passive_force_muscles

    try:
        settings = Settings.model_validate(solution.settings)
    except ValueError:
        return {}
    found = cancelled_passive_force_muscles(solution, settings)
    return {muscle: float(activation) for activation, muscle, *_ in found}


class SolverDidNotConverge(RuntimeError):
    """IPOPT stopped without an optimal solution; ``solution`` holds what it had."""

    def __init__(self, message: str, solution: Solution) -> None:
        super().__init__(message)
        self.solution = solution

    def __reduce__(self):
        # pickled with its solution: process pools send exceptions back to the caller
        return (type(self), (str(self), self.solution))


@dataclass
class Solution:
    """Time series at the collocation points inside the reported window (padding discarded).

    Tables (pandas, index ``time`` in s, one column per muscle or coordinate):
    excitations, activations (normalized), tendon_forces_normalized (F~T), tendon_forces_N,
    fiber_lengths_normalized (l~M), fiber_velocities_normalized (v~M), reserve_torques_Nm,
    plus ``moments_id_Nm`` (inverse dynamics) and ``muscle_moments_Nm`` (sum of d FT).

    Times: ``wall_time_s`` / ``cpu_time_s`` of IPOPT, ``build_time_s`` of the NLP build and
    initial guess; for a trial solved in independent parts (``info["independent_parts"]``),
    ``wall_time_s`` is the elapsed time of solving all parts, their builds included, and the
    other two are sums over the parts.
    """

    trial_name: str
    formulation: str
    transcription: str
    converged: bool
    status: str
    iterations: int
    objective: float
    wall_time_s: float
    cpu_time_s: float
    build_time_s: float
    excitations: pd.DataFrame
    activations: pd.DataFrame
    tendon_forces_normalized: pd.DataFrame
    tendon_forces_N: pd.DataFrame
    fiber_lengths_normalized: pd.DataFrame
    fiber_velocities_normalized: pd.DataFrame
    reserve_torques_Nm: pd.DataFrame
    moments_id_Nm: pd.DataFrame
    muscle_moments_Nm: pd.DataFrame
    settings: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    ipopt_log: str = ""

    @property
    def time_s(self) -> np.ndarray:
        return self.excitations.index.to_numpy()

    @property
    def notes(self) -> list[str]:
        """What ``mrs solve`` notes of this solve: the notes on its inputs, then those on the
        solution itself (``info['input_notes']``, ``info['solution_notes']``; summary.json keeps
        both)."""
        return [*self.info.get("input_notes", []), *self.info.get("solution_notes", [])]

    @property
    def max_reserve_torque_Nm(self) -> float:
        return float(np.abs(self.reserve_torques_Nm.to_numpy()).max())

    @property
    def max_moment_error_Nm(self) -> float:
        """Largest |T_ID - muscle moments - reserves| over time and coordinates."""
        error = self.moments_id_Nm - self.muscle_moments_Nm - self.reserve_torques_Nm
        return float(np.abs(error.to_numpy()).max())

    def require_converged(self) -> Solution:
        if not self.converged:
            raise SolverDidNotConverge(
                f"the solver did not converge for trial {self.trial_name!r} "
                f"({self.formulation}, {self.transcription}): IPOPT status {self.status!r} after "
                f"{self.iterations} iterations; this is not a solution. "
                + non_convergence_advice(self),
                self,
            )
        return self

    def summary(self) -> dict:
        """Status, statistics and settings as a JSON-ready dict."""
        return {
            "trial": self.trial_name,
            "converged": self.converged,
            "status": self.status,
            "formulation": self.formulation,
            "transcription": self.transcription,
            "iterations": self.iterations,
            "objective": self.objective,
            "wall_time_s": self.wall_time_s,
            "cpu_time_s": self.cpu_time_s,
            "build_time_s": self.build_time_s,
            "max_reserve_torque_Nm": self.max_reserve_torque_Nm,
            "max_moment_error_Nm": self.max_moment_error_Nm,
            "peak_activation": {k: float(v) for k, v in self.activations.max().items()},
            "muscles": list(self.activations.columns),
            "coordinates": list(self.reserve_torques_Nm.columns),
            "settings": self.settings,
            **self.info,
        }

    def write(self, folder, overwrite: bool = False) -> Path:
        """Write .sto tables, a Moco-style solution file, summary.json and the IPOPT log."""
        from ..io.solution_files import write_solution

        return write_solution(self, folder, overwrite=overwrite)
