"""A trial: what the optimal control problem needs to know about one motion.

Muscles, their muscle-tendon lengths and moment arms over time, and the inverse-dynamics
moments of the chosen coordinates. Inputs are splined (cubic) so the transcription can evaluate
them at its collocation points; muscle-tendon velocity is the derivative of the lMT spline.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .cubic_spline import CubicSpline
from .muscle_geometry import MuscleGeometry
from .muscles import Muscle


@dataclass(frozen=True)
class TrialInputs:
    """Inputs evaluated at given times (arrays with time along the first axis)."""

    time_s: np.ndarray
    lengths_m: np.ndarray  # (n, n_muscles) lMT
    velocities_m_per_s: np.ndarray  # (n, n_muscles) vMT
    moment_arms_m: np.ndarray  # (n, n_muscles, n_coordinates)
    moments_Nm: np.ndarray  # (n, n_coordinates) inverse-dynamics moments


@dataclass(frozen=True)
class Trial:
    """One motion to solve.

    Attributes
    ----------
    muscles: the muscles, in the order of the geometry's columns.
    geometry: lMT and moment arms sampled in time.
    moments_Nm: (n_times, n_coordinates) inverse-dynamics moments at ``geometry.time_s``.
    window_s: (start, end) of the motion cycle to report; ``None`` is the whole data.
    name: a label for results and reports.
    """

    muscles: tuple[Muscle, ...]
    geometry: MuscleGeometry
    moments_Nm: np.ndarray
    window_s: tuple[float, float] | None = None
    name: str = "trial"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # built by hand, the fields may come as lists; they are kept as tuples and arrays
        object.__setattr__(self, "muscles", tuple(self.muscles))
        object.__setattr__(self, "moments_Nm", np.asarray(self.moments_Nm, dtype=float))
        if self.window_s is not None:
            try:
                if np.shape(self.window_s) != (2,):
                    raise ValueError
                window = tuple(float(t) for t in self.window_s)
            except (TypeError, ValueError):
                raise ValueError(f"trial {self.name!r}: window_s must be (start, end) in s, "
                                 f"not {self.window_s!r}") from None
            object.__setattr__(self, "window_s", window)
        names = tuple(m.name for m in self.muscles)
        if names != self.geometry.muscle_names:
            raise ValueError(
                "muscles and geometry disagree: muscles "
                f"{list(names)} vs geometry columns {list(self.geometry.muscle_names)}"
            )
        expected = (len(self.geometry.time_s), len(self.geometry.coordinate_names))
        if np.shape(self.moments_Nm) != expected:
            raise ValueError(
                f"moments_Nm has shape {np.shape(self.moments_Nm)}, expected {expected}"
            )
        time = np.asarray(self.geometry.time_s)
        if len(time) < 4 or np.any(np.diff(time) <= 0):
            raise ValueError("trial time samples must be at least 4 and strictly increasing")
        for label, values in (
            ("muscle-tendon lengths", self.geometry.lengths_m),
            ("moment arms", self.geometry.moment_arms_m),
            ("moments", self.moments_Nm),
        ):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"trial {self.name!r}: {label} contain NaN or infinite values")
        if self.window_s is not None:
            start, end = self.window_s
            if not (time[0] - 1e-9 <= start < end <= time[-1] + 1e-9):
                raise ValueError(
                    f"trial {self.name!r}: window {start:g} to {end:g} s lies outside the data "
                    f"({time[0]:g} to {time[-1]:g} s); choose a window inside the data"
                )

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return self.geometry.muscle_names

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return self.geometry.coordinate_names

    @property
    def time_s(self) -> np.ndarray:
        return self.geometry.time_s

    @property
    def sample_interval_s(self) -> float:
        """The data's median time step (s)."""
        return float(np.median(np.diff(self.time_s))) if len(self.time_s) > 1 else 0.0

    @property
    def cycle_s(self) -> tuple[float, float]:
        """The window to report (the whole data if no window was given)."""
        if self.window_s is None:
            return float(self.time_s[0]), float(self.time_s[-1])
        return float(self.window_s[0]), float(self.window_s[1])

    def padded_window_s(self, padding_samples: int) -> tuple[tuple[float, float], int, int]:
        """The window extended by up to ``padding_samples`` data samples at each end.

        Returns ((start, end), samples added before, samples added after); padding is cut
        short where the data end.
        """
        time = self.time_s
        start, end = self.cycle_s
        i0 = int(np.searchsorted(time, start - 1e-9))
        i1 = int(np.searchsorted(time, end + 1e-9)) - 1
        j0 = max(0, i0 - padding_samples)
        j1 = min(len(time) - 1, i1 + padding_samples)
        padded_start = min(start, time[j0])
        padded_end = max(end, time[j1])
        return (float(padded_start), float(padded_end)), i0 - j0, j1 - i1

    def splines(self) -> TrialSplines:
        return TrialSplines(self)

    def select(self, muscle_names=None, coordinate_names=None, name: str | None = None) -> Trial:
        """The same trial restricted to some muscles and/or coordinates (in the given order)."""
        geometry = self.geometry.select(muscle_names, coordinate_names)
        by_name = {m.name: m for m in self.muscles}
        columns = [self.coordinate_names.index(c) for c in geometry.coordinate_names]
        return Trial(
            tuple(by_name[n] for n in geometry.muscle_names),
            geometry,
            np.asarray(self.moments_Nm)[:, columns],
            self.window_s,
            self.name if name is None else name,
            self.metadata,
        )

    def independent_parts(self, threshold_m: float = 0.0) -> list[Trial]:
        """The trial split into parts that share no muscle and no coordinate.

        Muscles and coordinates are linked where the moment arm exceeds ``threshold_m`` at some
        sample (default: any arm that is not zero, so that the parts' problems together are
        exactly the whole one: the part of a muscle keeps only its arms about its own part's
        coordinates); each connected group is an independent optimal control problem (the cost
        is a sum over muscles and coordinates, and each constraint involves one group), e.g.
        the left and right legs, whose muscles OpenSim gives arms of exactly zero about the
        other leg's coordinates. Returns ``[self]`` when everything is connected, or when some
        muscle spans no coordinate or some coordinate no muscle (nothing to gain there).
        """
        arms = np.abs(self.geometry.moment_arms_m).max(axis=0) > threshold_m  # (M, K)
        M, K = arms.shape
        parent = list(range(M + K))

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for m, k in zip(*np.nonzero(arms), strict=True):
            parent[find(m)] = find(M + k)
        groups: dict[int, tuple[list[int], list[int]]] = {}
        for i in range(M + K):
            muscles, coords = groups.setdefault(find(i), ([], []))
            (muscles if i < M else coords).append(i if i < M else i - M)
        parts = list(groups.values())
        if len(parts) <= 1 or not all(muscles and coords for muscles, coords in parts):
            return [self]
        return [
            self.select(
                [self.muscle_names[m] for m in muscles],
                [self.coordinate_names[k] for k in coords],
                name=self.name,
            )
            for muscles, coords in sorted(parts, key=lambda g: min(g[1]))
        ]

    def select_muscles(self, names) -> Trial:
        """The same trial with a subset of muscles (in the given order)."""
        geometry = self.geometry.select(muscle_names=names)
        by_name = {m.name: m for m in self.muscles}
        return Trial(
            tuple(by_name[n] for n in geometry.muscle_names),
            geometry,
            self.moments_Nm,
            self.window_s,
            self.name,
            self.metadata,
        )


class TrialSplines:
    """Cubic splines of a trial's inputs; ``evaluate(t)`` gives ``TrialInputs`` at times t."""

    def __init__(self, trial: Trial) -> None:
        time = trial.time_s
        self._lengths = CubicSpline(time, trial.geometry.lengths_m)
        self._moment_arms = CubicSpline(time, trial.geometry.moment_arms_m)
        self._moments = CubicSpline(time, np.asarray(trial.moments_Nm, dtype=float))

    def evaluate(self, time_s) -> TrialInputs:
        t = np.asarray(time_s, dtype=float)
        return TrialInputs(
            time_s=t,
            lengths_m=self._lengths(t),
            velocities_m_per_s=self._lengths(t, 1),
            moment_arms_m=self._moment_arms(t),
            moments_Nm=self._moments(t),
        )
