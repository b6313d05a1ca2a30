"""A watch on IPOPT's iterates that stops a solve whose constraint violation has stopped falling.

With IPOPT's affine corrector, some solves (short windows: gait2392 F3 on 0.8-1.4 s, 330
iterations against 63 without it; a 0.4 s window of the 3D walk's left leg, 2000) spend
hundreds of iterations near their optimum while the constraint violation bounces between 1e-3
and 1e-1. ``run_ipopt`` solves again without the corrector when its first solve stops, so that
solve is stopped early instead: when the constraint violation has not fallen to a tenth of its
level for ``window`` iterations, none of them at or below ``floor``. The level is the lowest
violation so far, taken a decade at a time; a level left behind by a lucky early iterate (the
violation then above a hundred times it for ``RESTART_AFTER`` iterations in a row) restarts
from the current violation. The violation is the largest amount by which g leaves [lbg, ubg]
(the unscaled inf_pr of IPOPT's log); an iterate passed twice (CasADi does so as IPOPT enters
its restoration phase) counts once.

Converging solves fall a decade in far fewer iterations (gait2392 F3 hot start, 400 intervals,
at most 25 trapezoidal and 31 Radau between decades; its rigid-tendon solves at most 8), and a
solve stopped wrongly costs its iterations so far before the solve without the corrector.
``run_ipopt`` uses it with the exact Hessian only (a limited-memory one may plateau longer).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

#: iterations without a decade's fall in the constraint violation that stop a solve
STALL_WINDOW = 50
#: iterations in a row above a hundred times the level after which the level restarts
RESTART_AFTER = 10


class StallGuard(ca.Callback):
    """IPOPT's iteration callback (nlpsol option ``iteration_callback``): returns 1, which
    stops IPOPT (status User_Requested_Stop), once the solve has stalled; ``stalled`` then
    says how. ``floor``: violations at or below it never stop the solve (the solve is nearly
    feasible: what remains is its optimality)."""

    def __init__(self, n_variables: int, lbg, ubg, floor: float, window: int | None = None):
        ca.Callback.__init__(self)
        self._n_x = int(n_variables)
        self._lbg = np.asarray(lbg, dtype=float).ravel()
        self._ubg = np.asarray(ubg, dtype=float).ravel()
        self._floor = float(floor)
        self._window = int(STALL_WINDOW if window is None else window)
        self._iteration = -1
        self._level = np.inf  # the violation a decade below which the next fall counts
        self._level_iteration = 0
        self._far_above = 0  # iterations in a row above a hundred times the level
        self._last_x: np.ndarray | None = None
        self.stalled: str | None = None
        self.construct("stall_guard", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._n_x)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._lbg.size)
        return ca.Sparsity(0, 0)

    def violation(self, g) -> float:
        """The largest amount by which ``g`` leaves [lbg, ubg]."""
        g = np.asarray(g, dtype=float).ravel()
        if g.size == 0:
            return 0.0
        return float(max(np.max(self._lbg - g), np.max(g - self._ubg), 0.0))

    def eval(self, arg):
        x = np.asarray(arg[0], dtype=float).ravel()
        if self._last_x is not None and np.array_equal(x, self._last_x):
            return [0]  # the same iterate again
        self._last_x = x
        self._iteration += 1
        violation = self.violation(arg[2])
        threshold = max(0.1 * self._level, self._floor)
        self._far_above = self._far_above + 1 if violation > 100 * self._level else 0
        if violation <= threshold or self._far_above >= RESTART_AFTER:
            # a decade down, nearly feasible, or a lucky early level left far behind
            self._level, self._level_iteration, self._far_above = violation, self._iteration, 0
        elif self._iteration - self._level_iteration >= self._window:
            below = (
                f"a tenth of {self._level:.1e}, reached at iteration {self._level_iteration}"
                if 0.1 * self._level >= self._floor
                else "IPOPT's constr_viol_tol"
            )
            self.stalled = (
                f"its constraint violation had not fallen below {threshold:.1e} ({below}) in "
                f"{self._window} iterations"
            )
            return [1]
        return [0]
