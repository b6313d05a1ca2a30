"""The four DeGroote-Fregly 2016 muscle-tendon curves, each an object carrying its constants.

Every curve has ``__call__`` (the curve), ``derivative`` and ``inverse``; all three accept
numbers, NumPy arrays and CasADi symbols. Two constant sets are provided (``CurveSet``):

``paper``
    De Groote et al. (2016) supplement, Table 1, at the full precision of the authors' code
    (method.md section 4): tendon c = (0.2, 0.995, 0.25); active force-length with the
    denominator squared (the supplement's eq. S2 omits the square); passive force-length in the
    Thelen form of eq. S3 (zero at optimal length); force-velocity with the inverse of eq. S13
    corrected (subtract d3 before dividing by d2).
``opensim``
    OpenSim 4.6 ``DeGrooteFregly2016Muscle`` (method.md section 4.5): tendon c2 = 1, c3 = 0.2 so
    that ft(1) = 0, kT from 4.9 % strain at one normalized force; b11 rescaled so fact(1) = 1;
    d1, d4 re-solved so fv(-1) = 0 and fv(0) = 1; passive curve zero at 0.2 and 1 at 1.6.

Notation: l~T = lT/lTs (normalized tendon length), l~M = lM/lM0, v~M = vM/vMmax (positive when
lengthening), F~T = FT/FM0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .backend import math_for


@dataclass(frozen=True)
class TendonForceLength:
    """Tendon force-length curve ft(l~T) = c1 exp(kT (l~T - c2)) - c3 + shift(kT) (eq. S1).

    ``tendon_stiffness`` (kT) is the default; every method takes a per-muscle ``kT`` too.
    With the paper's constants ft(1) = -0.01175 (the tendon is not force-free at slack
    length) and ft = 1 at 4.74 % strain.

    ``shift_reference_stiffness``: when set (the paper's curves: 35), a muscle with another kT
    has its curve shifted vertically so that ft(1) keeps the value it has at that reference
    stiffness, shift(kT) = c1 (exp(k_ref (1 - c2)) - exp(kT (1 - c2))), as the authors'
    solver does (getShift.m); without it a stiff tendon (kT = 1000) would sit at 0.995 lTs
    instead of lTs.
    Zero for kT = k_ref. OpenSim's curve (c2 = 1) needs no shift.
    """

    c1: float = 0.2
    c2: float = 0.995
    c3: float = 0.25
    tendon_stiffness: float = 35.0
    shift_reference_stiffness: float | None = 35.0

    def shift(self, kT=None):
        """The vertical shift of the curve for stiffness kT (0 at the reference stiffness)."""
        kT = self.tendon_stiffness if kT is None else kT
        if self.shift_reference_stiffness is None:
            return 0.0 * kT
        m = math_for(kT)
        reference = math.exp(self.shift_reference_stiffness * (1.0 - self.c2))
        return self.c1 * (reference - m.exp(kT * (1.0 - self.c2)))

    def __call__(self, normalized_tendon_length, kT=None):
        kT = self.tendon_stiffness if kT is None else kT
        m = math_for(normalized_tendon_length, kT)
        return self.c1 * m.exp(kT * (normalized_tendon_length - self.c2)) - self.c3 + self.shift(kT)

    def derivative(self, normalized_tendon_length, kT=None):
        """dft/dl~T = c1 kT exp(kT (l~T - c2))."""
        kT = self.tendon_stiffness if kT is None else kT
        m = math_for(normalized_tendon_length, kT)
        return self.c1 * kT * m.exp(kT * (normalized_tendon_length - self.c2))

    def inverse(self, normalized_tendon_force, kT=None):
        """l~T = c2 + ln((F~T + c3 - shift)/c1)/kT, for F~T > shift - c3 (eq. S7)."""
        kT = self.tendon_stiffness if kT is None else kT
        m = math_for(normalized_tendon_force, kT)
        argument = (normalized_tendon_force + self.c3 - self.shift(kT)) / self.c1
        return self.c2 + m.log(argument) / kT

    def stiffness_for_strain(self, strain_at_one_normalized_force: float) -> float:
        """kT such that ft(1 + strain) = 1 (OpenSim's tendon_strain_at_one_norm_force).

        Closed form for an unshifted curve, kT = ln((1 + c3)/c1) / (1 + strain - c2); with a
        shift (the paper's curves), ft(1 + strain; kT) increases with kT and the root is found
        by bisection on log kT (to 1e-12 relative).
        """
        strain = float(strain_at_one_normalized_force)
        if self.shift_reference_stiffness is None:
            if not strain > self.c2 - 1.0:
                raise ValueError(f"tendon strain {strain!r} must exceed {self.c2 - 1.0:g}")
            return math.log((1.0 + self.c3) / self.c1) / (1.0 + strain - self.c2)
        # shifted: ft(1) is the same for every kT (below 1), so only a positive strain has one
        if not strain > 0.0:
            raise ValueError(f"tendon strain {strain!r} must be positive")
        # the bracket's top keeps exp(kT (1 + strain - c2)) finite (no overflow warnings)
        top = min(1e5, 700.0 / (1.0 + strain - self.c2))
        low, high = math.log(1e-2), math.log(top)
        if not float(self(1.0 + strain, math.exp(low))) < 1.0 <= float(
            self(1.0 + strain, math.exp(high))
        ):
            raise ValueError(f"tendon strain {strain!r} gives no kT in [0.01, {top:.3g}]")
        for _ in range(200):
            middle = 0.5 * (low + high)
            if float(self(1.0 + strain, math.exp(middle))) < 1.0:
                low = middle
            else:
                high = middle
            if high - low < 1e-12:
                break
        return math.exp(0.5 * (low + high))


@dataclass(frozen=True)
class ActiveForceLength:
    """Active fiber force-length curve, a sum of three Gaussian-like terms (eq. S2, corrected):

    fact(l~M) = sum_i b1i exp(-0.5 (l~M - b2i)^2 / (b3i + b4i l~M)^2).

    ``width_scale`` widens the curve about l~M = 1 as OpenSim's ``active_force_width_scale``
    does: the curve is evaluated at (l~M - 1)/width_scale + 1. The second term's width vanishes
    at l~M = -b32/b42 = 0.1495: keep fiber lengths well above it.
    """

    b1: tuple[float, float, float] = (0.8144834783430084, 0.4330049843926473, 0.1)
    b2: tuple[float, float, float] = (1.0550334289705745, 0.7167754133977603, 1.0)
    b3: tuple[float, float, float] = (0.1623845735995737, -0.0299471169706956, 0.5 * math.sqrt(0.5))
    b4: tuple[float, float, float] = (0.0633034484654646, 0.2003568472961878, 0.0)
    width_scale: float = 1.0

    def _scaled(self, normalized_fiber_length):
        if self.width_scale == 1.0:
            return normalized_fiber_length
        return (normalized_fiber_length - 1.0) / self.width_scale + 1.0

    def __call__(self, normalized_fiber_length):
        x = self._scaled(normalized_fiber_length)
        m = math_for(x)
        total = 0.0
        for b1, b2, b3, b4 in zip(self.b1, self.b2, self.b3, self.b4, strict=True):
            total = total + b1 * m.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
        return total

    def derivative(self, normalized_fiber_length):
        """dfact/dl~M, term by term: each term times -(x-b2)(b3+b4 b2)/(b3+b4 x)^3."""
        x = self._scaled(normalized_fiber_length)
        m = math_for(x)
        total = 0.0
        for b1, b2, b3, b4 in zip(self.b1, self.b2, self.b3, self.b4, strict=True):
            width = b3 + b4 * x
            term = b1 * m.exp(-0.5 * (x - b2) ** 2 / width**2)
            total = total + term * (-(x - b2) * (b3 + b4 * b2) / width**3)
        return total / self.width_scale


@dataclass(frozen=True)
class PassiveForceLength:
    """Passive fiber force-length curve (supplement eq. S3, Thelen 2003 form with an offset):

    fpas(l~M) = (exp(kpe (l~M - 1)/e0) - p0) / (q - d),   q = exp(kpe)

    Paper: p0 = d = 1 (zero at l~M = 1, slightly negative below, 1 at 1.6).
    OpenSim: ``zero_at`` 0.2, p0 = d = exp(kpe (0.2 - 1)/e0) (zero at 0.2, 1 at 1.6).
    Another ``offset`` p0 keeps d = 1 (the authors' MRS v2 form; then fpas(1.6) is not 1).
    """

    kpe: float = 4.0
    e0: float = 0.6
    offset: float = 1.0
    zero_at: float | None = None  # if set, the offset is chosen so the curve is zero there

    @property
    def _offset(self) -> float:
        if self.zero_at is None:
            return self.offset
        return math.exp(self.kpe * (self.zero_at - 1.0) / self.e0)

    @property
    def _denominator(self) -> float:
        scale = math.exp(self.kpe)
        return scale - (self._offset if self.zero_at is not None else 1.0)

    def __call__(self, normalized_fiber_length):
        m = math_for(normalized_fiber_length)
        return (m.exp(self.kpe * (normalized_fiber_length - 1.0) / self.e0) - self._offset) / (
            self._denominator
        )

    def derivative(self, normalized_fiber_length):
        m = math_for(normalized_fiber_length)
        return (
            (self.kpe / self.e0)
            * m.exp(self.kpe * (normalized_fiber_length - 1.0) / self.e0)
            / self._denominator
        )

    def inverse(self, normalized_force):
        """l~M = 1 + e0 ln(f (q - d) + p0)/kpe (d and p0 as in the class docstring)."""
        m = math_for(normalized_force)
        return 1.0 + self.e0 * m.log(normalized_force * self._denominator + self._offset) / self.kpe


@dataclass(frozen=True)
class ForceVelocity:
    """Force-velocity curve fv(v~M) = d1 asinh(d2 v~M + d3) + d4 (supplement eq. S4).

    Positive v~M is lengthening; the intended domain is [-1, 1]. The inverse is
    v~M = (sinh((fv - d4)/d1) - d3)/d2 (eq. S13 with its missing -d3 restored).
    """

    d1: float = -0.3183234368991275
    d2: float = -8.14915604347525
    d3: float = -0.3741215086478631
    d4: float = 0.8856440599150038

    def __call__(self, normalized_fiber_velocity):
        m = math_for(normalized_fiber_velocity)
        return self.d1 * m.asinh(self.d2 * normalized_fiber_velocity + self.d3) + self.d4

    def derivative(self, normalized_fiber_velocity):
        m = math_for(normalized_fiber_velocity)
        z = self.d2 * normalized_fiber_velocity + self.d3
        return self.d1 * self.d2 / m.sqrt(z * z + 1.0)

    def inverse(self, force_velocity_multiplier):
        m = math_for(force_velocity_multiplier)
        return (m.sinh((force_velocity_multiplier - self.d4) / self.d1) - self.d3) / self.d2

    def inverse_extended(self, force_velocity_multiplier, argument_limit: float = 3.5):
        """The inverse, continued linearly (C1) where |(fv - d4)/d1| > ``argument_limit``.

        With the default limit the inverse is exact for |v~M| up to about 2, twice the curve's
        domain, so solutions inside the domain are unchanged; beyond it the exponential growth
        of sinh, which makes explicit formulations overflow far from the solution, is replaced
        by its tangent. Used by the explicit formulations F1 and F2.
        """
        m = math_for(force_velocity_multiplier)
        z = (force_velocity_multiplier - self.d4) / self.d1
        z0 = argument_limit
        s0, c0 = math.sinh(z0), math.cosh(z0)
        sinh_z = m.where(
            z > z0, s0 + c0 * (z - z0), m.where(z < -z0, -s0 + c0 * (z + z0), m.sinh(z))
        )
        return (sinh_z - self.d3) / self.d2


@dataclass(frozen=True)
class CurveSet:
    """The four curves used together, with a name."""

    name: str
    tendon: TendonForceLength = field(default_factory=TendonForceLength)
    active_force_length: ActiveForceLength = field(default_factory=ActiveForceLength)
    passive_force_length: PassiveForceLength = field(default_factory=PassiveForceLength)
    force_velocity: ForceVelocity = field(default_factory=ForceVelocity)

    @classmethod
    def paper(cls) -> CurveSet:
        """The published curves of De Groote et al. (2016) (method.md section 4)."""
        return cls(name="paper")

    @classmethod
    def opensim(cls, tendon_strain_at_one_normalized_force: float = 0.049) -> CurveSet:
        """OpenSim 4.6 DeGrooteFregly2016Muscle's curves (method.md section 4.5)."""
        base = TendonForceLength(c1=0.2, c2=1.0, c3=0.2, shift_reference_stiffness=None)
        kT = base.stiffness_for_strain(tendon_strain_at_one_normalized_force)
        return cls(
            name="opensim",
            tendon=TendonForceLength(
                c1=0.2, c2=1.0, c3=0.2, tendon_stiffness=kT, shift_reference_stiffness=None
            ),
            active_force_length=ActiveForceLength(
                b1=(0.8150671134243542, 0.433004984392647, 0.1),
                b2=(1.055033428970575, 0.716775413397760, 1.0),
                b3=(0.162384573599574, -0.029947116970696, 0.353553390593274),
                b4=(0.063303448465465, 0.200356847296188, 0.0),
            ),
            passive_force_length=PassiveForceLength(kpe=4.0, e0=0.6, zero_at=0.2),
            force_velocity=ForceVelocity(
                d1=-0.3211346127989808, d2=-8.149, d3=-0.374, d4=0.8825327733249912
            ),
        )

    @classmethod
    def named(cls, name: str) -> CurveSet:
        if name == "paper":
            return cls.paper()
        if name == "opensim":
            return cls.opensim()
        raise ValueError(f"unknown curve set {name!r}: choose 'paper' or 'opensim'")


@dataclass(frozen=True)
class NoPassiveForce:
    """A passive force-length curve that is zero everywhere (MocoInverse's
    ``ModOpIgnorePassiveFiberForcesDGF``)."""

    def __call__(self, normalized_fiber_length):
        return 0.0 * normalized_fiber_length

    def derivative(self, normalized_fiber_length):
        return 0.0 * normalized_fiber_length


def adjusted_curves(
    curves: CurveSet, *, ignore_passive: bool = False, active_width_scale: float = 1.0
) -> CurveSet:
    """A curve set with the passive curve removed and/or the active curve widened."""
    from dataclasses import replace

    result = curves
    if ignore_passive:
        result = replace(result, passive_force_length=NoPassiveForce())
    if active_width_scale != 1.0:
        result = replace(
            result,
            active_force_length=replace(result.active_force_length, width_scale=active_width_scale),
        )
    return result
