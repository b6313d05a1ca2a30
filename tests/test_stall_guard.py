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
        x = np.full(3, float(iteration))  # another iterate each time
        stop = guard(x, 1.0, g, zeros, np.zeros(3), np.zeros(0))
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
    # near IPOPT's constr_viol_tol the message names it, not a tenth of the level
    guard = _guard()
    assert _run(guard, [0.3, 5e-4] + [2e-4] * 60) == 1 + STALL_WINDOW
    assert "had not fallen below 1.0e-04 (IPOPT's constr_viol_tol)" in guard.stalled


def test_an_iterate_passed_twice_counts_once():
    """CasADi passes the iterate again as IPOPT enters its restoration phase."""
    guard = _guard()
    zeros = np.zeros(3)
    for _ in range(3 * STALL_WINDOW):
        assert float(guard(zeros, 1.0, np.array([0.0, 1e-2, 0.0]), zeros, zeros, [])) == 0


def test_converging_solves_are_not_stopped():
    # a decade and a bit every 40 iterations, with bounces between
    slow = [0.8 * 10.0 ** -(1.05 * (k // 40)) * (3.0 if k % 3 else 1.0) for k in range(300)]
    guard = _guard()
    assert _run(guard, slow) is None and guard.stalled is None
    # nearly feasible for a long time (what remains is optimality): never stopped
    assert _run(_guard(), [0.3, 1e-2] + [5e-5, 9e-5] * 100) is None
    # a lucky first iterate, then a climb and a steady fall (a review's case): the level
    # restarts from the climb instead of holding the fall to the lucky value
    climb = [1e-3] + list(np.geomspace(1.0, 2e-5, 80))
    assert _run(_guard(), climb) is None


def test_a_stalled_corrector_solve_is_solved_again_without_it(monkeypatch):
    """Through IPOPT on the built-in example (F3, hot start: the corrector auto chooses), with
    a guard that stops at the first iteration without a decade's fall: the solve is stopped,
    solved again without the corrector within what is left of the user's wall-time limit, and
    converges. Not with a limited-memory Hessian."""
    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.solving import solve as solve_module
    from muscle_redundancy.solving import stall_guard

    monkeypatch.setattr(stall_guard, "STALL_WINDOW", 1)
    limits = []
    solve_with = solve_module._solve_with

    def recording(prepared, options, stall_guard=False):
        limits.append((options["ipopt"].get("max_wall_time"), stall_guard,
                       options["ipopt"]["max_iter"]))
        solved = solve_with(prepared, options, stall_guard=stall_guard)
        limits[-1] += (solved.iterations,)
        return solved

    monkeypatch.setattr(solve_module, "_solve_with", recording)
    trial = make_example().trial
    settings = Settings(transcription="trapezoidal", mesh_intervals=30,
                        solver={"options": {"max_wall_time": 600.0}, "max_iterations": 500})
    solution = solve_module.solve(trial, settings)
    assert solution.converged and solution.info["corrector"] == "none"
    note = solution.info["corrector_retry"]
    assert "was stopped after" in note and "its constraint violation had not fallen" in note
    assert [guarded for _, guarded, *_ in limits] == [True, False]
    assert limits[0][0] == 600.0 and 590.0 < limits[1][0] < 600.0
    # the iteration limit too is for the whole solve, and the iterations are both solves'
    (_, _, limit_first, stopped_after), (_, _, limit_again, again) = limits
    assert limit_first == 500 and limit_again == 500 - stopped_after
    assert solution.iterations == stopped_after + again
    assert f"after {again} iterations ({solution.iterations} in all)" in note

    limits.clear()
    lbfgs = settings.with_changes(solver={"hessian": "limited-memory", "max_iterations": 40})
    limited = solve_module.solve(trial, lbfgs, raise_on_failure=False)
    assert limits[0][1] is False  # no guard
    # ... so the corrector's solve gets half of the iterations (a review: one that cycled
    # would otherwise use them all, with no solve again left), the solve again the rest
    # (L-BFGS on the example takes more than 20 iterations with the corrector: 2026-12-24)
    assert [limit for _, _, limit, _ in limits] == [20, 20] and limits[0][3] == 20
    assert limited.iterations == 20 + limits[1][3]
    assert "half of max_iterations: its share without the stall guard" in (
        limited.info["corrector_retry"])
    # the bound sides count as IPOPT's inf_pr: lbg - g and g - ubg
    guard = StallGuard(2, np.array([0.0, -1.0]), np.array([0.0, 1.0]), 1e-4)
    assert guard.violation(np.array([0.0, 1.5])) == 0.5
    assert guard.violation(np.array([-0.2, 0.0])) == 0.2
    assert guard.violation(np.array([0.0, 0.3])) == 0.0
