"""The contraction-dynamics formulations of De Groote et al. (2016), as one enum.

| value | paper | state | extra control | dynamics                 | Hill model as     |
|-------|-------|-------|---------------|--------------------------|-------------------|
| F1    | 1     | F~T   | -             | dF~T/dt = f1(a, F~T)     | inside f1 (1/a)   |
| F2    | 2     | l~M   | -             | dl~M/dt = f2(a, l~M)     | inside f2 (1/a)   |
| F3    | 3     | F~T   | uF            | dF~T/dt = 10 uF          | path constraint   |
| F4    | 4     | l~M   | uv = v~M      | dl~M/dt = (vMmax/lM0) uv | path constraint   |
| rigid | -     | -     | -             | lT = lTs (F~T algebraic) | -                 |
"""

from __future__ import annotations

from enum import StrEnum


class Formulation(StrEnum):
    TENDON_FORCE_EXPLICIT = "F1"
    FIBER_LENGTH_EXPLICIT = "F2"
    TENDON_FORCE_IMPLICIT = "F3"
    FIBER_LENGTH_IMPLICIT = "F4"
    RIGID_TENDON = "rigid"

    @property
    def has_contraction_state(self) -> bool:
        return self is not Formulation.RIGID_TENDON

    @property
    def state_is_tendon_force(self) -> bool:
        return self in (Formulation.TENDON_FORCE_EXPLICIT, Formulation.TENDON_FORCE_IMPLICIT)

    @property
    def state_is_fiber_length(self) -> bool:
        return self in (Formulation.FIBER_LENGTH_EXPLICIT, Formulation.FIBER_LENGTH_IMPLICIT)

    @property
    def is_implicit(self) -> bool:
        return self in (Formulation.TENDON_FORCE_IMPLICIT, Formulation.FIBER_LENGTH_IMPLICIT)

    @property
    def label(self) -> str:
        return {
            "F1": "F1 explicit, tendon force state",
            "F2": "F2 explicit, fiber length state",
            "F3": "F3 implicit, tendon force state",
            "F4": "F4 implicit, fiber length state",
            "rigid": "rigid tendon",
        }[self.value]
