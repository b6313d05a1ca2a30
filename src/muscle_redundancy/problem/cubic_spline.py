"""Cubic interpolating splines with not-a-knot ends, in NumPy.

The interpolant is the one of ``scipy.interpolate.CubicSpline(x, y, axis=0)`` with its
default ends (``bc_type='not-a-knot'``: the third derivative is continuous at the second and
the second-to-last knots), extrapolated with the end pieces as SciPy does; two knots give the
straight line and three the parabola through them. It is written here because importing
``scipy.interpolate`` took about 0.45 s of every command (it loads ``scipy.special`` and
``scipy.optimize``), a tenth of a 3D walk solved end to end; the tests compare the two to
1e-11 of the values' scale.

On the interval [x_i, x_i+1] of length h_i, with the secant slope m_i = (y_i+1 - y_i) / h_i
and the knot slopes s_i, the piece is the cubic Hermite polynomial

    y(x) = y_i + s_i t + c2_i t^2 + c3_i t^3,   t = x - x_i,
    c2_i = (3 m_i - 2 s_i - s_i+1) / h_i,       c3_i = (s_i + s_i+1 - 2 m_i) / h_i^2,

whose second derivative is continuous at the interior knots when, for i = 1 .. n-2,

    h_i s_i-1 + 2 (h_i-1 + h_i) s_i + h_i-1 s_i+1 = 3 (h_i m_i-1 + h_i-1 m_i);

the not-a-knot ends add the first and last rows of this tridiagonal system, which is solved
once for every column of the data (the factors depend on the knots only).
"""

from __future__ import annotations

import numpy as np


class CubicSpline:
    """The not-a-knot cubic spline through ``(x[i], values[i])``, along the first axis.

    ``x``: (n,) strictly increasing finite knots (n >= 2), e.g. times in s; ``values``: (n, ...)
    finite data. ``spline(t)`` has shape ``t.shape + values.shape[1:]``; ``spline(t, 1)`` is the
    first derivative (units of values per unit of x), ``spline(t, 2)`` the second.
    """

    def __init__(self, x, values) -> None:
        x = np.asarray(x, dtype=float)
        values = np.asarray(values, dtype=float)
        if x.ndim != 1 or x.size < 2:
            raise ValueError(f"a cubic spline needs at least 2 knots in a 1-D array, got {x.shape}")
        if values.shape[:1] != x.shape:
            raise ValueError(
                f"a cubic spline's values need {x.size} rows, one per knot, got {values.shape}"
            )
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(values)):
            raise ValueError("a cubic spline's knots and values must be finite (no NaN or inf)")
        h = np.diff(x)
        if np.any(h <= 0):
            raise ValueError("a cubic spline's knots must be strictly increasing")
        self._tail = values.shape[1:]
        y = values.reshape(x.size, -1).copy()  # not a view of the caller's array
        secant = np.diff(y, axis=0) / h[:, None]
        slopes = _knot_slopes(h, secant)
        self._x = x
        self._c0 = y[:-1]
        self._c1 = slopes[:-1]
        self._c2 = (3.0 * secant - 2.0 * slopes[:-1] - slopes[1:]) / h[:, None]
        self._c3 = (slopes[:-1] + slopes[1:] - 2.0 * secant) / (h * h)[:, None]

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        flat = t.ravel()
        piece = np.clip(np.searchsorted(self._x, flat, side="right") - 1, 0, self._x.size - 2)
        s = (flat - self._x[piece])[:, None]
        c0, c1, c2, c3 = self._c0[piece], self._c1[piece], self._c2[piece], self._c3[piece]
        if derivative == 0:
            out = c0 + s * (c1 + s * (c2 + s * c3))
        elif derivative == 1:
            out = c1 + s * (2.0 * c2 + s * 3.0 * c3)
        elif derivative == 2:
            out = 2.0 * c2 + s * 6.0 * c3
        else:
            raise ValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")
        return out.reshape(t.shape + self._tail)


def _knot_slopes(h: np.ndarray, secant: np.ndarray) -> np.ndarray:
    """The slopes s (n, k) at the knots from the intervals h (n-1,) and secants (n-1, k)."""
    n = h.size + 1
    if n == 2:  # the line
        return np.vstack([secant, secant])
    if n == 3:  # the parabola: its slope is linear, the secant at each interval's middle
        curvature = (secant[1] - secant[0]) / (0.5 * (h[0] + h[1]))
        return np.vstack(
            [
                secant[0] - 0.5 * h[0] * curvature,
                secant[0] + 0.5 * h[0] * curvature,
                secant[1] + 0.5 * h[1] * curvature,
            ]
        )
    sub, diag, sup = np.zeros(n), np.zeros(n), np.zeros(n)
    rhs = np.empty((n, secant.shape[1]))
    sub[1:-1], diag[1:-1], sup[1:-1] = h[1:], 2.0 * (h[:-1] + h[1:]), h[:-1]
    rhs[1:-1] = 3.0 * (h[1:, None] * secant[:-1] + h[:-1, None] * secant[1:])
    first, last = h[0] + h[1], h[-1] + h[-2]
    diag[0], sup[0] = h[1], first
    rhs[0] = ((h[0] + 2.0 * first) * h[1] * secant[0] + h[0] ** 2 * secant[1]) / first
    sub[-1], diag[-1] = last, h[-2]
    rhs[-1] = (h[-1] ** 2 * secant[-2] + (2.0 * last + h[-1]) * h[-2] * secant[-1]) / last
    # LU of the tridiagonal matrix without pivoting (its factors are scalars, shared by the
    # columns): pivot_i = diag_i - sub_i sup_i-1 / pivot_i-1
    pivot = diag.tolist()
    factor = [0.0] * n
    sub_list, sup_list = sub.tolist(), sup.tolist()
    for i in range(1, n):
        factor[i] = sub_list[i] / pivot[i - 1]
        pivot[i] -= factor[i] * sup_list[i - 1]
    for i in range(1, n):
        rhs[i] -= factor[i] * rhs[i - 1]
    rhs[-1] /= pivot[-1]
    for i in range(n - 2, -1, -1):
        rhs[i] -= sup_list[i] * rhs[i + 1]
        rhs[i] /= pivot[i]
    return rhs
