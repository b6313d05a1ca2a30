"""Validated settings of a muscle redundancy solve, with the paper's defaults.

Every field has the value De Groote et al. (2016) used unless noted (the README's settings
table lists the departures: e.g. the uF / uv weight, MUMPS, the padding's minimum, the tied
initial activation, a hot start from rigid-tendon static optimization). A wrong value is refused
with a message naming the field and the reason (pydantic ``ValidationError``).
"""

from __future__ import annotations

import math
import numbers
import typing
from collections.abc import Mapping
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.fields import FieldInfo

from ..merging import merge_layer
from .formulation import Formulation


def _is_finite_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _non_finite(value) -> bool:
    """Whether a value is a NaN or an infinity: a number, or a text such as 'inf' or 'NaN'
    (which pydantic would read as one)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return False
    return isinstance(value, numbers.Real) and not math.isfinite(value)


def _annotation_parts(annotation) -> list:
    """The annotation and, within unions and ``Annotated``, each type it is made of."""
    parts = [annotation]
    for argument in typing.get_args(annotation):
        if typing.get_origin(annotation) is Literal:
            break
        parts += _annotation_parts(argument)
    return parts


def _what_a_field_takes(field: FieldInfo) -> str | None:
    """'a finite number in (0, 1)', "'auto' or a finite number > 0", 'an integer >= 2 or
    none': what a numeric field takes, from its constraints (and the words and None it takes
    besides, from its annotation); None for a field that takes no number (pydantic's own
    message then says what it takes)."""
    parts = _annotation_parts(field.annotation)
    numbers = [part for part in parts if part in (int, float)]
    if not numbers:
        return None
    metadata = list(field.metadata)
    words: list = []
    for part in parts:
        if typing.get_origin(part) is Literal:
            words += typing.get_args(part)
        for extra in getattr(part, "__metadata__", ()):
            metadata += getattr(extra, "metadata", [extra])
    limits = {
        name: getattr(item, name)
        for item in metadata
        for name in ("gt", "ge", "lt", "le")
        if getattr(item, name, None) is not None
    }
    low = high = None
    if "gt" in limits or "ge" in limits:
        low = ("(", limits["gt"]) if "gt" in limits else ("[", limits["ge"])
    if "lt" in limits or "le" in limits:
        high = (limits["lt"], ")") if "lt" in limits else (limits["le"], "]")
    if low and high:
        span = f" in {low[0]}{low[1]:g}, {high[0]:g}{high[1]}"
    elif low:
        span = f" {'>' if low[0] == '(' else '>='} {low[1]:g}"
    elif high:
        span = f" {'<' if high[1] == ')' else '<='} {high[0]:g}"
    else:
        span = ""
    kind = "an integer" if float not in numbers else "a finite number"
    choices = "".join(f"{word!r} or " for word in words)
    unset = " or none" if type(None) in parts else ""
    return f"{choices}{kind}{span}{unset}"


class _FiniteNumbers(BaseModel):
    """Refuses a NaN or an infinity in any field, naming the field and what it takes (pydantic
    checked the constraints alone: a NaN tolerance was 'not less than 1', an infinite reserve
    scale was accepted)."""

    @field_validator("*", mode="before")
    @classmethod
    def _finite(cls, value, info: ValidationInfo):
        if _non_finite(value):
            takes = _what_a_field_takes(cls.model_fields[info.field_name])
            if takes is not None:  # else pydantic's own message says what the field takes
                raise ValueError(f"{info.field_name} must be {takes}")
        return value


class Bounds(_FiniteNumbers):
    """A closed interval [lower, upper]."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    lower: float
    upper: float

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if not self.lower < self.upper:
            raise ValueError(f"lower bound {self.lower} must be below upper bound {self.upper}")
        return self


def _bounds(lower: float, upper: float):
    """A bounds setting's field: its default, and the side a partial table leaves out."""
    return Field(default_factory=lambda: Bounds(lower=lower, upper=upper))


#: the Settings fields that are bounds (a table given without one side takes it from the default)
BOUNDS_FIELDS = (
    "tendon_force_bounds",
    "fiber_length_bounds",
    "tendon_force_control_bounds",
    "fiber_velocity_bounds",
)


class SolverSettings(_FiniteNumbers):
    """IPOPT options (paper: exact Hessian, tolerance 1e-6, at most 2000 iterations)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    tolerance: float = Field(1e-6, gt=0, lt=1)
    max_iterations: int = Field(2000, ge=1)
    hessian: Literal["exact", "limited-memory"] = "exact"
    linear_solver: Literal["mumps", "ma27", "ma57", "ma86", "ma97"] = "mumps"
    barrier_strategy: Literal["adaptive", "monotone"] = Field(
        "adaptive",
        description="IPOPT's mu_strategy; adaptive took about 15 % fewer iterations on the "
        "built-in example (all formulations, both guesses) and the gait2392 case",
    )
    barrier_globalization: Literal[
        "auto", "obj-constr-filter", "kkt-error", "never-monotone-mode"
    ] = Field(
        "auto",
        description="IPOPT's adaptive_mu_globalization: when the adaptive barrier update gives up "
        "and restarts from a larger barrier parameter (the monotone mode). auto: "
        "never-monotone-mode for F3, whose hot starts reached that mode after a too-fast "
        "barrier decrease and then spent most of their iterations there (gait2392, Radau, 100 "
        "intervals: 57 -> 37 iterations, 95 -> 44 with the paper's cost; bench/README.md, "
        "eighth session); IPOPT's default obj-constr-filter "
        "for F1, F2, F4 and rigid tendons, where never-monotone-mode gained nothing consistent",
    )
    barrier_min_centering: Literal["auto"] | Annotated[float, Field(gt=0, lt=1)] = Field(
        "auto",
        description="IPOPT's sigma_min: the smallest centering parameter the adaptive barrier "
        "update may choose, so that one step lowers the barrier parameter to no less than this "
        "times the average complementarity. auto: 1e-4 for F3, whose static-optimization hot "
        "starts otherwise let the barrier fall by up to six orders of magnitude in a step "
        "while still far from the optimum (gait2392, Radau: 37 -> 26 iterations at 100 "
        "intervals, 49 -> 35 at 200, 95 -> 54 at 400; the 3D walking legs 34 / 32 -> 29 / 27; "
        "bench/README.md, ninth session); IPOPT's default 1e-6 for F1, F2, F4 and rigid "
        "tendons, where 1e-4 gained nothing consistent",
    )
    corrector: Literal["auto", "none", "affine", "primal-dual"] = Field(
        "auto",
        description="IPOPT's corrector_type (with the adaptive barrier): a Mehrotra-type "
        "corrector step, aimed at zero complementarity (affine) or at the current barrier "
        "parameter (primal-dual), tried in the line search for one more back-solve. auto: "
        "affine for rigid tendons, and for F3 when it starts from a converged "
        "static-optimization guess; none otherwise (F1, F2, F4, and F3 from the arbitrary "
        "guess, where it was mixed: F2 Radau 56 -> 114 iterations, F3 Radau arbitrary 25 -> "
        "31). On the walking cases it took 20-50 % fewer iterations (the 3D legs 23-29 -> "
        "13-15, gait2392 F3 Radau 26 -> 20 and 54 -> 43 at 400 intervals, rigid 21 -> 14), "
        "excitations within 4e-3 (RMS <= 2.6e-4) of those without. Over 218 varied pairs "
        "(meshes, windows of 0.4-0.8 s, curve sets, stiffer tendons, the paper's cost) the "
        "median was 0.9 times the iterations, with a tail of up to 2.7 times on short windows "
        "and unusual settings, and other local optima where the problem has several (short "
        "windows; the built-in example at 40-60 intervals: objectives 0.2-0.8 % apart either "
        "way). One solve cycled at its optimum until the iteration limit: when the corrector "
        "auto chose does not converge, the problem is solved again without it "
        "(info['corrector_retry'], a note), within what is left of max_iterations and of "
        "IPOPT's time limits (they are for the whole solve: one that reached them is not "
        "solved again), and that solve is stopped early once its "
        "constraint violation has not fallen a decade below its lowest level in 50 iterations "
        "(exact Hessian; solving.stall_guard; "
        "gait2392 F3 on 0.8-1.4 s: 330 iterations with the corrector, now 53 + 63 without). "
        "bench/README.md, sixteenth and eighteenth sessions",
    )

    @field_validator("corrector", mode="before")
    @classmethod
    def _none_is_a_choice(cls, value):
        # 'none' is one of the choices, not the unset state (--set ...corrector=none gives None)
        return "none" if value is None else value

    print_level: int = Field(0, ge=0, le=12)
    linear_algebra_threads: int = Field(
        1,
        ge=1,
        le=64,
        description="BLAS threads inside MUMPS (casadi's OpenBLAS); 1 was fastest on every "
        "walking case measured (see muscle_redundancy.parallelism)",
    )
    compiled_derivatives: bool = Field(
        True,
        description="evaluate the constraint Jacobian and the Hessian with the per-muscle kernels "
        "compiled to C (once per machine, cached; see muscle_redundancy.transcription.compiled); "
        "false, or no C compiler: CasADi's virtual machine (same numbers, slower)",
    )
    reuse_freed_memory: bool = Field(
        True,
        description="serve MUMPS's workspace from the heap and keep freed memory for the next "
        "factorization (glibc's mallopt; 15-20 % faster IPOPT on the walking cases, see "
        "muscle_redundancy.solving.allocator); false leaves the allocator as it is",
    )
    options: dict[str, float | int | str] = Field(
        default_factory=dict,
        description="further IPOPT options, passed as they are (each checked with IPOPT when "
        "the settings are made: a misspelled name or a wrong value is refused then, naming it)",
    )

    @field_validator("options")
    @classmethod
    def _ipopt_takes_them(cls, options):
        from .ipopt_option_check import ipopt_option_problem

        problems = [
            problem
            for name, value in options.items()
            if (problem := ipopt_option_problem(name, value)) is not None
        ]
        if problems:
            raise ValueError("; ".join(problems))
        return options


class Settings(_FiniteNumbers):
    """Settings of the optimal control problem, its transcription and its solution.

    Units: seconds, N m; normalized quantities: a, e (0..1), F~T = FT/FM0, l~M = lM/lM0,
    uv = v~M = vM/vMmax, uF (dF~T/dt = 10 uF), eT (reserve torque = eT * reserve_scale_Nm).
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    formulation: Formulation = Formulation.TENDON_FORCE_IMPLICIT
    transcription: Literal["radau", "trapezoidal"] = "radau"
    radau_degree: int = Field(3, ge=1, le=9, description="collocation points per interval")
    mesh_intervals: int | None = Field(
        None,
        ge=2,
        le=100_000,
        description="intervals over the whole padded window (default 100, as the paper)",
    )
    mesh_interval_s: float | None = Field(
        None, gt=0, description="alternatively, the length of one interval (MocoInverse: 0.02)"
    )
    padding_samples: int = Field(
        5,
        ge=0,
        description="data samples added at each end of the window and discarded (0: none)",
    )
    padding_min_s: float = Field(
        0.05,
        ge=0,
        description="at least this long a padding (to within the sample a window edge between "
        "samples loses) where the samples are dense (1 kHz: 50 samples), the time the free "
        "initial/final state shapes the results; 0: exactly padding_samples",
    )

    initial_activation: Literal["auto", "free", "equals-excitation"] = Field(
        "auto",
        description="'free' (the paper: initial states free, effects absorbed by the padding); "
        "'equals-excitation' (a(t0) = e at the first collocation point, as MocoInverse); "
        "'auto': free when the padding is at least one sample and all of it fits in the data "
        "before the window, otherwise tied (so also with padding_samples = 0), because an "
        "unpadded free initial activation makes force at no cost; the solution's info "
        "(summary.json) records it as initial_activation_tied",
    )

    curve_set: Literal["paper", "opensim"] = "paper"
    activation_time_constant_s: float = Field(0.015, gt=0, le=1)
    deactivation_time_constant_s: float = Field(0.060, gt=0, le=1)
    activation_smoothing: float = Field(0.1, gt=0, description="tanh steepness b of eq. 1")
    tendon_stiffness: float | None = Field(
        None, gt=0, description="kT for every muscle without its own (None: curve set default)"
    )
    ignore_passive_fiber_force: bool = False
    active_force_width_scale: float = Field(1.0, ge=1.0)

    activation_lower_bound: float = Field(0.01, ge=0, lt=1)
    tendon_force_bounds: Bounds = _bounds(0.0, 3.0)
    fiber_length_bounds: Bounds = _bounds(0.4, 1.6)
    tendon_force_control_bounds: Bounds = _bounds(-50.0, 50.0)
    fiber_velocity_bounds: Bounds = _bounds(-1.0, 1.0)
    fiber_length_margin_above_width: float = Field(
        0.05,
        ge=1e-3,
        description="l~M >= sin(alpha0) + margin, so fiber-length formulations stay defined",
    )

    reserve_scale_Nm: float = Field(150.0, gt=0, description="Tmax: reserve torque = eT Tmax")
    reserve_weight: float = Field(1000.0, gt=0, description="w of eq. 8 on eT^2")
    reserve_control_limit: float = Field(
        1.0,
        gt=0,
        description="eT in [-limit, limit] (paper: 1, i.e. reserves within +-Tmax); raise it "
        "with reserve_scale_Nm = 1 to match MocoInverse's unbounded 1 N m reserves",
    )
    extra_control_weight: float = Field(
        1e-3,
        ge=0,
        description="weight on uF^2 (F3) or uv^2 (F4) in the cost: a small regularization "
        "(the paper: 0, the authors' v2.1 solver: 0.01). Without it uF is barely determined "
        "while a muscle is nearly inactive: on gait2392 (F3, 100 intervals) the optimum of the "
        "paper's cost has fiber velocities up to 2.9 vMmax and IPOPT needs 47-49 iterations "
        "instead of 25-27, while 1e-3 moves the excitations by 6-7e-4 RMS (bench/README.md)",
    )

    initial_guess: Literal["static-optimization", "arbitrary"] = "static-optimization"
    split_independent_parts: bool = Field(
        True,
        description="solve groups of muscles that share no coordinate (e.g. the two legs) as "
        "separate NLPs; the optimum is the same",
    )
    parallel_workers: int | Literal["auto"] = Field(
        "auto",
        description="processes for independent parts: 'auto' = one per part up to the CPUs "
        "this process may use, where forking is safe (Linux, no non-daemon threads, not a "
        "daemonic process such as a Dask worker), else one after the other; 1 = one after "
        "the other",
    )
    solver: SolverSettings = Field(default_factory=SolverSettings)

    @field_validator(*BOUNDS_FIELDS, mode="before")
    @classmethod
    def _missing_bound_from_the_default(cls, value, info: ValidationInfo):
        # fiber_length_bounds.lower = 0.2 alone (the README's advice) keeps the default upper
        # bound, as it does when merged over other settings (with_changes, --set, a manifest)
        if not isinstance(value, Mapping) or {"lower", "upper"} <= value.keys():
            return value
        default = cls.model_fields[info.field_name].get_default(call_default_factory=True)
        filled = {"lower": default.lower, "upper": default.upper, **value}
        missing = "upper" if "upper" not in value else "lower"
        lower, upper = filled["lower"], filled["upper"]
        if _is_finite_number(lower) and _is_finite_number(upper) and not lower < upper:
            raise ValueError(
                f"lower bound {lower:g} must be below upper bound {upper:g} (the default "
                f"{missing} bound: {missing} was not given); give {missing} too"
            )
        return filled

    @field_validator("reserve_weight", mode="before")
    @classmethod
    def _reserves_cost_something(cls, value):
        if _is_finite_number(value) and value <= 0:
            raise ValueError(
                "reserve_weight must be above 0: the cost is the squared excitations plus "
                "reserve_weight times the squared reserve controls, so at 0 the reserve torques "
                "cost nothing and may supply the joint moments (up to reserve_control_limit * "
                "reserve_scale_Nm) while the muscles stay idle, which makes the muscle forces "
                "meaningless (and the static optimization divides by it); the paper uses 1000"
            )
        return value

    @field_validator("parallel_workers", mode="before")
    @classmethod
    def _workers_in_range(cls, value):
        if value == "auto":
            return value
        if isinstance(value, str) and value.strip().isdigit():
            value = int(value)  # e.g. from the command line
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 64:
            raise ValueError(
                f"parallel_workers must be 'auto' or a number of processes, 1 to 64 (got {value!r})"
            )
        return value

    @field_validator("formulation", mode="before")
    @classmethod
    def _formulation_aliases(cls, value):
        if isinstance(value, str):
            key = value.strip()
            aliases = {
                "1": "F1",
                "2": "F2",
                "3": "F3",
                "4": "F4",
                "f1": "F1",
                "f2": "F2",
                "f3": "F3",
                "f4": "F4",
                "rigid": "rigid",
                "rigid-tendon": "rigid",
                "rigid_tendon": "rigid",
            }
            key = aliases.get(key, aliases.get(key.lower(), key))
            valid = [f.value for f in Formulation]
            if key not in valid:
                raise ValueError(f"unknown formulation {value!r}: choose one of {', '.join(valid)}")
            return key
        return value

    @model_validator(mode="after")
    def _consistent(self) -> Settings:
        if self.mesh_intervals is not None and self.mesh_interval_s is not None:
            raise ValueError("give either mesh_intervals or mesh_interval_s, not both")
        explicit = self.formulation in (
            Formulation.TENDON_FORCE_EXPLICIT,
            Formulation.FIBER_LENGTH_EXPLICIT,
        )
        if explicit and self.activation_lower_bound <= 0:
            raise ValueError(
                f"formulation {self.formulation.value} divides by the activation: "
                "activation_lower_bound must be positive (the paper uses 0.01); "
                "use F3, F4 or rigid for a lower bound of 0"
            )
        if self.fiber_length_bounds.lower <= 0.15:
            raise ValueError(
                "fiber_length_bounds.lower must be above 0.15: the active force-length curve "
                "has a pole at l~M = 0.1495"
            )
        if self.fiber_velocity_bounds.lower < -1.0 or self.fiber_velocity_bounds.upper > 1.0:
            raise ValueError(
                "fiber_velocity_bounds (normalized, v~M = vM/vMmax) must lie within [-1, 1], the "
                "force-velocity curve's domain (fv < 0 below -1.03)"
            )
        if self.tendon_force_bounds.lower < 0:
            raise ValueError("tendon_force_bounds.lower must be >= 0 (the tendon only pulls)")
        return self

    def __setattr__(self, name, value):
        # pydantic issue #7105: when the "after" model validator refuses an assignment, the new
        # value stays assigned; put the old one back so a refused change leaves no trace.
        old = self.__dict__.get(name)
        try:
            super().__setattr__(name, value)
        except ValidationError:
            if name in type(self).model_fields:
                self.__dict__[name] = old
            raise

    def padding_samples_for(self, sample_interval_s: float) -> int:
        """Data samples of padding at each end for data sampled every ``sample_interval_s``:
        ``padding_samples``, or more where they span less than ``padding_min_s`` (none when
        ``padding_samples`` is 0)."""
        if self.padding_samples == 0:
            return 0
        if not sample_interval_s > 0:
            return self.padding_samples
        return max(self.padding_samples, math.ceil(self.padding_min_s / sample_interval_s - 1e-6))

    def number_of_intervals(self, duration_s: float) -> int:
        """Mesh intervals over a window of the given duration."""
        if self.mesh_interval_s is not None:
            intervals = max(2, int(round(duration_s / self.mesh_interval_s)))
            if intervals > 100_000:
                raise ValueError(
                    f"mesh_interval_s = {self.mesh_interval_s:g} s gives {intervals} intervals "
                    f"over {duration_s:g} s, more than 100000; choose a longer interval"
                )
            return intervals
        return 100 if self.mesh_intervals is None else self.mesh_intervals

    def with_changes(self, **changes) -> Settings:
        """A validated copy with some fields changed. A section given as a dict is changed
        key by key: ``with_changes(solver={"max_iterations": 50})`` keeps the other solver
        settings (and ``solver={"options": {...}}`` the other IPOPT options; an empty
        ``options`` table clears them, an empty section changes nothing); a section given as
        an object (``solver=SolverSettings(...)``) replaces the whole section. Setting one of
        ``mesh_intervals`` / ``mesh_interval_s`` clears the other (giving both is refused)."""
        data = self.model_dump()
        layer = {}
        for key, value in changes.items():
            if isinstance(value, BaseModel):  # the whole section, not merged with the old one
                data.pop(key, None)
                value = value.model_dump()
            layer[key] = value
        data = merge_layer(data, layer)
        return Settings.model_validate(data)
