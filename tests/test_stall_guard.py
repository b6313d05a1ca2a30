"""The stall guard that stops a corrector solve whose constraint violation stopped falling."""

from __future__ import annotations

import numpy as np

from muscle_redundancy.solving.stall_guard import STALL_WINDOW, StallGuard


def _run(guard: StallGuard, violations) -> int | None:
    """Feed g with these violations (of g = 0 constraints); the iteration that stopped, or
    None. Goes through the CasADi Function call, as IPOPT's callback does."""
    zeros = np.zeros(3)
    for iteration, violation in enumerate(violations):
        g = np.array([0.0, violation, -0.5 * violation])
        stop = guard(zeros, 1.0, g, zeros, np.zeros(3), np.zeros(0))
        if float(stop) != 0:
            return iteration
    return None


def _guard(floor=1e-4) -> StallGuard:
    return StallGuard(3, np.zeros(3), np.zeros(3), floor)


def test_a_violation_bouncing_above_the_floor_stops_the_solve():
    bouncing = [0.4, 0.05, 1e-3] + [1e-2, 3e-3, 5e-2] * 40
    guard = _guard()
    assert _run(guard, bouncing) == 2 + STALL_WINDOW
    assert "had not fallen below 1.0e-04 (a tenth of 1.0e-03, reached at iteration 2)" in (
        guard.stalled)


def test_converging_solves_are_not_stopped():
    # a decade every 40 iterations, with bounces between
    slow = [10.0 ** -(k // 40) * (3.0 if k % 3 else 1.0) for k in range(300)]
    guard = _guard()
    assert _run(guard, slow) is None and guard.stalled is None
    # nearly feasible for a long time (what remains is optimality): never stopped
    assert _run(_guard(), [0.3, 1e-2] + [5e-5, 9e-5] * 100) is None
    # the bound sides count as IPOPT's inf_pr: lbg - g and g - ubg
    guard = StallGuard(2, np.array([0.0, -1.0]), np.array([0.0, 1.0]), 1e-4)
    assert guard.violation(np.array([0.0, 1.5])) == 0.5
    assert guard.violation(np.array([-0.2, 0.0])) == 0.2
    assert guard.violation(np.array([0.0, 0.3])) == 0.0
