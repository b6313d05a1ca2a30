"""Direct-collocation schemes, each reduced to a ``CollocationGrid``."""

from .grid import CollocationGrid
from .radau import radau_grid
from .trapezoidal import trapezoidal_grid


def make_grid(scheme: str, mesh_times_s, radau_degree: int = 3) -> CollocationGrid:
    """The grid of the named scheme ('radau' or 'trapezoidal') on the given mesh."""
    if scheme == "radau":
        return radau_grid(mesh_times_s, radau_degree)
    if scheme == "trapezoidal":
        return trapezoidal_grid(mesh_times_s)
    raise ValueError(f"unknown transcription {scheme!r}: choose 'radau' or 'trapezoidal'")


__all__ = ["CollocationGrid", "make_grid", "radau_grid", "trapezoidal_grid"]
