"""Muscle-tendon geometry along a motion: lengths and moment arms sampled in time.

This is what OpenSim's Muscle Analysis gives: for every time sample, the muscle-tendon length
lMT of each muscle and its moment arm about each chosen coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MuscleGeometry:
    """Muscle-tendon lengths and moment arms sampled in time.

    Attributes
    ----------
    time_s: (n_times,) strictly increasing sample times.
    muscle_names: the muscles, in column order.
    coordinate_names: the coordinates (DOFs), in order.
    lengths_m: (n_times, n_muscles) muscle-tendon length lMT.
    moment_arms_m: (n_times, n_muscles, n_coordinates) moment arm d = -dlMT/dq
        (for a rotational coordinate: m, i.e. N m per N).
    """

    time_s: np.ndarray
    muscle_names: tuple[str, ...]
    coordinate_names: tuple[str, ...]
    lengths_m: np.ndarray
    moment_arms_m: np.ndarray

    def __post_init__(self) -> None:
        # built by hand, the fields may come as lists; they are kept as tuples and float arrays
        for name in ("muscle_names", "coordinate_names"):
            names = getattr(self, name)
            if isinstance(names, str):
                raise ValueError(f"{name} must be a sequence of names, not the string {names!r}")
            names = tuple(str(n) for n in names)
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise ValueError(f"{name} repeats {', '.join(repeated)}; give each name once")
            object.__setattr__(self, name, names)
        for name in ("time_s", "lengths_m", "moment_arms_m"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        if self.time_s.ndim != 1:
            raise ValueError(f"time_s must be one-dimensional (n_times,), not {self.time_s.shape}")
        n_t, n_m, n_c = len(self.time_s), len(self.muscle_names), len(self.coordinate_names)
        if self.lengths_m.shape != (n_t, n_m):
            raise ValueError(f"lengths_m has shape {self.lengths_m.shape}, expected {(n_t, n_m)}")
        if self.moment_arms_m.shape != (n_t, n_m, n_c):
            raise ValueError(
                f"moment_arms_m has shape {self.moment_arms_m.shape}, expected {(n_t, n_m, n_c)}"
            )

    def select(self, muscle_names=None, coordinate_names=None) -> MuscleGeometry:
        """The same geometry restricted to some muscles and/or coordinates (in the given order)."""
        muscles = tuple(muscle_names) if muscle_names is not None else self.muscle_names
        coords = tuple(coordinate_names) if coordinate_names is not None else self.coordinate_names
        for kind, wanted, have in (
            ("muscle", muscles, self.muscle_names),
            ("coordinate", coords, self.coordinate_names),
        ):
            missing = [n for n in wanted if n not in have]
            if missing:
                raise KeyError(
                    f"unknown {kind} name(s) {missing}; the muscle geometry has: {', '.join(have)}"
                )
        mi = [self.muscle_names.index(n) for n in muscles]
        ci = [self.coordinate_names.index(n) for n in coords]
        return MuscleGeometry(
            self.time_s,
            muscles,
            coords,
            self.lengths_m[:, mi],
            self.moment_arms_m[:, mi][:, :, ci],
        )
