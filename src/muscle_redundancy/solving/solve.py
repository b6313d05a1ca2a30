"""Solving the transcribed problem with IPOPT (CasADi), and collecting the solution."""

from __future__ import annotations

import os
import signal
import tempfile
import threading
import time as _time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pandas as pd

from ..parallelism import set_linear_algebra_threads
from ..problem.formulation import Formulation
from ..problem.settings import Settings
from ..problem.trial import Trial
from ..transcription.derivatives import derivative_options
from ..transcription.nlp import MuscleRedundancyNLP, build_nlp
from .allocator import reuse_freed_memory
from .arguments import checked_arguments
from .initial_guess import arbitrary_guess, static_optimization_guess
from .solution import Solution
from .solution_notes import noted
from .stall_guard import StallGuard


def ipopt_options(settings: Settings, hot_start: bool | None = None) -> dict:
    """The nlpsol options of IPOPT for these settings (the log file is added per solve);
    ``hot_start``: whether the solve starts from a converged static-optimization guess (None:
    as ``settings.initial_guess`` says)."""
    s = settings.solver
    ipopt = {
        "tol": s.tolerance,
        "max_iter": s.max_iterations,
        "linear_solver": s.linear_solver,
        "mu_strategy": s.barrier_strategy,
        "print_level": s.print_level,
        "sb": "yes",
        "hessian_approximation": "exact" if s.hessian == "exact" else "limited-memory",
        # iterative refinement only when a solve's residual needs it (IPOPT's default: at least
        # one step every time): the same objectives on the cases in bench/README.md (a few
        # iteration counts move by rounding), 3-10 % less time for the compliant formulations
        "min_refinement_steps": 0,
    }
    if s.options.get("linear_solver", s.linear_solver) == "mumps":
        ipopt.update(mumps_options(settings))
    if s.barrier_strategy == "adaptive":
        ipopt["adaptive_mu_globalization"] = barrier_globalization(settings)
        ipopt["sigma_min"] = barrier_min_centering(settings)
        chosen_corrector = corrector(settings, hot_start)
        if chosen_corrector != "none":
            ipopt["corrector_type"] = chosen_corrector
        # the corrector the solve will use: solver.options may set it too
        floor = barrier_floor(settings, str(s.options.get("corrector_type", chosen_corrector)))
        if floor is not None:
            ipopt["mu_min"] = floor
    ipopt.update(s.options)
    return {"ipopt": ipopt, "print_time": False, "error_on_fail": False}


def mumps_options(settings: Settings) -> dict:
    """MUMPS options chosen by the problem (``solver.options`` still overrides them).

    Trapezoidal collocation with compliant tendons: ``mumps_permuting_scaling`` 0, no
    maximum-weight matching before MUMPS orders the KKT matrix (IPOPT's default, 7, lets
    MUMPS choose one). With the package's default cost the iterations and objectives are the
    same for F3 and F4 (the paper's cost, F3 from the arbitrary guess: 63 -> 57 iterations),
    and the factorizations cheaper on long meshes: gait2392, F3, hot start, 200 / 400
    intervals 5.5 -> 4.5 s and 14.7 -> 11.1 s of IPOPT (the time per factorization then grows
    nearly linearly with the mesh), the 3D walking legs (57 intervals) 5-10 % faster, 50-100
    intervals and 86-172 muscles within 4 % (bench/README.md, seventeenth session). Not for
    Radau (3-11 % slower at 50-200 intervals) nor rigid tendons (gait2392 18 % slower)."""
    formulation = Formulation(settings.formulation)
    if settings.transcription == "trapezoidal" and formulation is not Formulation.RIGID_TENDON:
        return {"mumps_permuting_scaling": 0}
    return {}


def barrier_globalization(settings: Settings) -> str:
    """IPOPT's ``adaptive_mu_globalization`` for these settings (``solver.barrier_globalization``,
    ``auto`` resolved by the formulation)."""
    # IPOPT's default for the others: no consistent gain measured for them
    return _for_f3(settings, settings.solver.barrier_globalization, "never-monotone-mode",
                   "obj-constr-filter")


def barrier_min_centering(settings: Settings) -> float:
    """IPOPT's ``sigma_min`` for these settings (``solver.barrier_min_centering``, ``auto``
    resolved by the formulation: 1e-4 for F3, IPOPT's default 1e-6 otherwise)."""
    # IPOPT's default for the others: 1e-4 made F1 and F2 slower and F4 no faster
    return float(_for_f3(settings, settings.solver.barrier_min_centering, 1e-4, 1e-6))


#: IPOPT's own ``mu_min``
_IPOPT_MU_MIN = 1e-11


def barrier_floor(settings: Settings, chosen_corrector: str = "none") -> float | None:
    """IPOPT's ``mu_min`` for these settings: for F3 without a corrector step (auto leaves it
    off from the arbitrary guess; ``chosen_corrector``: the one the solve uses), a thousandth
    of the tolerance (1e-9 at the default 1e-6, never below IPOPT's own default, min(1e-11,
    tol / 2)); None (IPOPT's default) otherwise.

    F3's solves used to end with iterations at a barrier parameter of 1e-10 to 1e-11, five
    orders below the tolerance, where its KKT systems are ill-conditioned and the steps
    regularized: the constraint violation bounced between 1e-6 and 1e-3 for up to ten
    iterations after the objective had settled. IPOPT's monotone strategy never goes below
    tol / 11 either. Measured (bench/README.md, seventeenth session): the paper's cost from
    the arbitrary guess 57 -> 51 iterations (trapezoidal) and 58 -> 52 (Radau); gait2392 and
    gait10dof with the default cost from the arbitrary guess unchanged; objectives within
    1.6e-5 relative. With IPOPT's affine corrector the floor was two-sided: gait2392 at 400
    intervals 40 -> 34 iterations, but with the activations' lower bound at 0 (the paper's
    cost, hot start) the iterates stalled at the floor with the constraint violation at
    1.5e-6 until the iteration limit; so not with a corrector. Not for F1, F2, F4 and rigid
    tendons either, where it was mixed (gait2392 F4 trapezoidal 36 -> 46 iterations, F1 from
    the arbitrary guess 105 -> 130). ``solver.options`` with ``mu_min`` overrides it."""
    if Formulation(settings.formulation) is not Formulation.TENDON_FORCE_IMPLICIT:
        return None
    if chosen_corrector != "none":
        return None
    tolerance = settings.solver.tolerance
    # IPOPT's own default is min(1e-11, tol / 2): never below it
    return max(min(_IPOPT_MU_MIN, 0.5 * tolerance), tolerance * 1e-3)


def corrector(settings: Settings, hot_start: bool | None = None) -> str:
    """IPOPT's ``corrector_type`` for these settings (``solver.corrector``, ``auto`` resolved:
    affine for rigid tendons and for F3 from a static-optimization guess, none otherwise).
    ``hot_start``: whether the guess is a converged static optimization (None: as
    ``settings.initial_guess`` says; False after a failed one fell back to the arbitrary
    guess)."""
    chosen = settings.solver.corrector
    if chosen != "auto":
        return chosen
    if hot_start is None:
        hot_start = settings.initial_guess == "static-optimization"
    formulation = Formulation(settings.formulation)
    if formulation is Formulation.RIGID_TENDON or (
        formulation is Formulation.TENDON_FORCE_IMPLICIT and hot_start
    ):
        return "affine"
    return "none"


def _for_f3(settings: Settings, chosen, for_f3, otherwise):
    """A barrier setting's value: ``chosen`` unless it is ``auto``, then ``for_f3`` for F3
    (the barrier choices measured for its hot starts) and ``otherwise`` for the others."""
    if chosen != "auto":
        return chosen
    if Formulation(settings.formulation) is Formulation.TENDON_FORCE_IMPLICIT:
        return for_f3
    return otherwise


@dataclass
class PreparedProblem:
    """A transcribed problem with its initial guess, ready for IPOPT (the escape hatch:
    change ``nlp.lbw``/``nlp.ubw``, the guess or the CasADi problem before ``solve()``)."""

    nlp: MuscleRedundancyNLP
    initial_guess: np.ndarray
    build_time_s: float
    static_optimization: object | None = None

    def solve(self, raise_on_failure: bool = True) -> Solution:
        """IPOPT on this problem (one NLP for the whole trial, unlike ``solve``, which solves
        independent parts apart), with the solution's notes put on it and said as warnings
        (``solving.solution_notes``)."""
        solution = noted(run_ipopt(self, raise_on_failure=False), self.nlp.trial,
                         self.nlp.settings)
        if raise_on_failure:
            solution.require_converged()
        return solution


def prepare(trial: Trial, settings: Settings | None = None) -> PreparedProblem:
    trial, settings = checked_arguments("prepare", trial, settings)
    # a copy: the caller may change its Settings for the next case before solving this one
    settings = settings.model_copy(deep=True)
    started = _time.perf_counter()
    nlp = build_nlp(trial, settings)
    so = None
    if settings.initial_guess == "arbitrary":
        guess = arbitrary_guess(nlp)
    else:
        guess, so = static_optimization_guess(nlp)
        if not so.converged:
            where = (f": {so.unreachable}. Check the moments file there (its units: N m; "
                     "spikes), or raise settings.reserve_control_limit" if so.unreachable
                     else "")
            warnings.warn(
                f"static optimization for the initial guess did not converge ({so.status})"
                f"{where}; starting from the arbitrary guess instead",
                stacklevel=2,
            )
            guess = arbitrary_guess(nlp)
    return PreparedProblem(nlp, guess, _time.perf_counter() - started, so)


def solve(
    trial: Trial, settings: Settings | None = None, raise_on_failure: bool = True
) -> Solution:
    """Solve the muscle redundancy problem of one trial.

    A trial whose muscles fall into independent groups (no muscle links them, e.g. the two
    legs) is solved group by group (``settings.split_independent_parts``), in
    ``settings.parallel_workers`` processes, and the solutions merged.

    Raises ``SolverDidNotConverge`` (with the solution attached) when IPOPT fails, unless
    ``raise_on_failure`` is False; then check ``solution.converged``. The solution's notes
    (``solution.notes``: the trial's input notes and the solution's own, as ``mrs solve``
    prints them) are said as warnings, the solution's own as ``SolutionNote``.
    """
    trial, settings = checked_arguments("solve", trial, settings)
    parts = trial.independent_parts() if settings.split_independent_parts else [trial]
    if len(parts) > 1:
        from .independent_parts import solve_independent_parts

        solution = solve_independent_parts(trial, parts, settings, settings.parallel_workers)
    else:
        solution = run_ipopt(prepare(trial, settings), raise_on_failure=False)
    solution = noted(solution, trial, settings)
    if raise_on_failure:
        solution.require_converged()
    return solution


#: IPOPT's own constr_viol_tol: the stall guard never stops a solve this close to feasible
IPOPT_CONSTRAINT_VIOLATION_TOLERANCE = 1e-4

#: IPOPT stops at the user's own limits, which are for the whole solve (a solve again would
#: have none of them left), or at the user's request
_NOT_RETRIED = (
    "Maximum_Iterations_Exceeded",
    "Maximum_WallTime_Exceeded",
    "Maximum_CpuTime_Exceeded",
    "User_Requested_Stop",
)


def run_ipopt(prepared: PreparedProblem, raise_on_failure: bool = True) -> Solution:
    """IPOPT on the prepared problem. When the corrector that ``solver.corrector`` auto chose
    did not converge, the problem is solved again as with ``solver.corrector`` none (a 0.4 s
    window of the 3D walk's left leg, F3 trapezoidal, cycled at its optimum until the limit of
    2000 iterations with it and converged in 69 without, 56 with F3's barrier floor:
    bench/README.md, sixteenth and seventeenth sessions; the stall guard now stops it after
    52); ``info['corrector_retry']`` says so,
    and the times are those of both solves. The corrector's solve is stopped early when its
    constraint violation stops falling (``stall_guard``: a 0.6 s window of gait2392, F3,
    converged after 330 iterations with the corrector, 63 without; now stopped after 53).

    The user's limits are for the whole solve: a corrector's solve that reached
    ``solver.max_iterations`` or IPOPT's time limits is not solved again, and the solve again
    gets what is left of them; ``iterations`` and the times are those of both solves. Without
    the stall guard (a limited-memory Hessian) the corrector's solve gets half of the
    iterations, so that one that cycles still leaves the other half to the solve again."""
    settings = prepared.nlp.settings
    so = prepared.static_optimization
    hot_start = so is not None and so.converged
    options = ipopt_options(settings, hot_start=hot_start)
    auto_chose = (
        settings.solver.corrector == "auto"
        and "corrector_type" not in settings.solver.options
        and "corrector_type" in options["ipopt"]
    )
    # with a solve without the corrector to fall back on, a stalled one is stopped early (not
    # with a limited-memory Hessian, whose converging solves may plateau far longer)
    guarded = auto_chose and settings.solver.hessian == "exact"
    iteration_limit = int(options["ipopt"]["max_iter"])
    if auto_chose and not guarded and iteration_limit > 1:
        # nothing stops a cycling corrector's solve early: it gets half of the iterations
        options["ipopt"]["max_iter"] = (iteration_limit + 1) // 2
    solution = _solve_with(prepared, options, stall_guard=guarded)
    stalled = solution.info.get("stalled")
    halved = (solution.status == "Maximum_Iterations_Exceeded"
              and solution.iterations < iteration_limit)
    if auto_chose and not solution.converged and (
        stalled or halved or solution.status not in _NOT_RETRIED
    ):
        first = solution
        # as the user's own corrector none would solve it (F3 then gets its barrier floor)
        without = settings.model_copy(
            update={"solver": settings.solver.model_copy(update={"corrector": "none"})}
        )
        options = ipopt_options(without, hot_start=hot_start)
        for limit, spent in (("max_wall_time", first.wall_time_s),
                             ("max_cpu_time", first.cpu_time_s)):
            if limit in options["ipopt"]:  # the user's limit is for the whole solve
                options["ipopt"][limit] = max(float(options["ipopt"][limit]) - spent, 1e-3)
        # a stopped or halved solve is below the iteration limit (one at it is not retried)
        options["ipopt"]["max_iter"] = max(iteration_limit - first.iterations, 1)
        solution = _solve_with(prepared, options)
        second_iterations = solution.iterations
        solution.iterations += first.iterations
        solution.wall_time_s += first.wall_time_s
        solution.cpu_time_s += first.cpu_time_s
        solution.ipopt_log = (
            f"{first.ipopt_log}\n===== solved again without the corrector =====\n"
            f"{solution.ipopt_log}"
        )
        why = (
            f"was stopped after {first.iterations} iterations ({first.wall_time_s:.1f} s): "
            f"{stalled}"
            if stalled
            else f"stopped without converging ({first.status} after {first.iterations} "
            f"iterations, {first.wall_time_s:.1f} s"
            + (", half of max_iterations: its share without the stall guard)" if halved
               else ")")
        )
        solution.info["corrector_retry"] = (
            f"IPOPT with its {first.info.get('corrector')} corrector (solver.corrector auto) "
            f"{why}; solved again without it: {solution.status} after "
            f"{second_iterations} iterations ({solution.iterations} in all)"
        )
    if raise_on_failure:
        solution.require_converged()
    return solution


def _solve_with(prepared: PreparedProblem, options: dict, stall_guard: bool = False) -> Solution:
    """IPOPT with these nlpsol ``options``; ``stall_guard``: stop it when its constraint
    violation stops falling (see ``stall_guard``; ``info['stalled']`` then says how)."""
    problem = prepared.nlp
    settings = problem.settings
    build_started = _time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        log_path = os.path.join(tmp, "ipopt.log")
        # the log for the solution (solver.options may still set these, as before)
        ipopt = {"output_file": log_path, "file_print_level": 5, **options["ipopt"]}
        options = {**options, "ipopt": ipopt}
        options.update(derivative_options(problem, settings.solver.hessian == "exact"))
        guard = None
        if stall_guard:
            floor = float(ipopt.get("constr_viol_tol", IPOPT_CONSTRAINT_VIOLATION_TOLERANCE))
            guard = StallGuard(problem.nlp["x"].shape[0], problem.lbg, problem.ubg, floor)
            options["iteration_callback"] = guard
        set_linear_algebra_threads(settings.solver.linear_algebra_threads)
        if settings.solver.reuse_freed_memory:
            reuse_freed_memory()
        solver = ca.nlpsol("muscle_redundancy", "ipopt", problem.nlp, options)
        build_s = _time.perf_counter() - build_started
        wall0, cpu0 = _time.perf_counter(), _time.process_time()
        with _interrupt_is_raised():  # Ctrl-C: the user's, not a failed solve to report
            result = solver(
                x0=prepared.initial_guess,
                lbx=problem.lbw,
                ubx=problem.ubw,
                lbg=problem.lbg,
                ubg=problem.ubg,
            )
        wall, cpu = _time.perf_counter() - wall0, _time.process_time() - cpu0
        stats = solver.stats()
        try:
            with open(log_path, encoding="utf-8", errors="replace") as handle:
                log = handle.read()
        except OSError:
            log = ""
    w = np.array(result["x"]).ravel()
    solution = collect_solution(
        problem, w, stats, float(result["f"]), wall, cpu, prepared.build_time_s + build_s, log
    )
    if guard is not None and guard.stalled:
        solution.info["stalled"] = guard.stalled
    solution.info["ipopt_time_s"] = {
        key[len("t_wall_") :]: float(value)
        for key, value in stats.items()
        if key.startswith("t_wall_") and float(value) > 0
    }
    if "adaptive_mu_globalization" in options["ipopt"]:
        # what "auto" resolved to (or what solver.options set), for the summary
        solution.info["barrier_globalization"] = options["ipopt"]["adaptive_mu_globalization"]
    if "sigma_min" in options["ipopt"]:
        solution.info["barrier_min_centering"] = float(options["ipopt"]["sigma_min"])
    if options["ipopt"].get("mu_strategy") == "adaptive":
        solution.info["corrector"] = options["ipopt"].get("corrector_type", "none")
        if "mu_min" in options["ipopt"]:
            solution.info["barrier_floor"] = float(options["ipopt"]["mu_min"])
    if prepared.static_optimization is not None:
        so = prepared.static_optimization
        solution.info["static_optimization_time_s"] = so.wall_time_s
        if not so.converged and so.unreachable:  # the advice after a failed solve starts there
            solution.info["initial_guess_static_optimization_failed"] = so.unreachable
    return solution


@contextmanager
def _interrupt_is_raised() -> Iterator[None]:
    """Raise KeyboardInterrupt on leaving if SIGINT arrived meanwhile, whatever the block did.
    CasADi turns the KeyboardInterrupt raised inside IPOPT into a failed solve
    ('NonIpopt_Exception_Thrown'; under Python 3.13 into a SystemError), which would be
    written as a non-converged result over the old one. Only where Python handles SIGINT (the
    main thread, a handler of its own set); elsewhere the block runs as it is."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield
        return
    caught: list = []

    def record(signum, frame):
        caught.append(signum)
        previous(signum, frame)  # Python's own handler raises KeyboardInterrupt

    signal.signal(signal.SIGINT, record)
    try:
        yield
    except BaseException:
        if caught:
            raise KeyboardInterrupt("interrupted while IPOPT was solving") from None
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt("interrupted while IPOPT was solving")


def collect_solution(
    problem: MuscleRedundancyNLP, w, stats, objective, wall, cpu, build, log
) -> Solution:
    X, U = problem.unpack(w)
    grid, model = problem.grid, problem.model
    M = model.n_muscles
    outputs = problem.evaluate_outputs(X, U)
    times = grid.collocated_times_s
    start, end = problem.trial.cycle_s
    keep = (times >= start - 1e-9) & (times <= end + 1e-9)
    index = pd.Index(times[keep], name="time")
    muscles = list(problem.trial.muscle_names)
    coords = list(problem.trial.coordinate_names)

    def table(values, columns):
        return pd.DataFrame(np.asarray(values)[:, keep].T, index=index, columns=columns)

    ft = outputs["tendon_force"]
    fm0 = problem.params.max_isometric_force_N[:, None]
    inputs = problem.node_inputs
    arms = inputs.moment_arms_m[grid.collocated]  # (n, M, K)
    muscle_moments = np.einsum("nmk,mn->kn", arms, ft * fm0)
    formulation = Formulation(problem.settings.formulation)
    return Solution(
        trial_name=problem.trial.name,
        formulation=formulation.value,
        transcription=grid.name,
        converged=bool(stats.get("success", False)),
        status=str(stats.get("return_status", "unknown")),
        iterations=int(stats.get("iter_count", -1)),
        objective=objective,
        wall_time_s=wall,
        cpu_time_s=cpu,
        build_time_s=build,
        excitations=table(U[:M], muscles),
        activations=table(X[:M, grid.collocated], muscles),
        tendon_forces_normalized=table(ft, muscles),
        tendon_forces_N=table(ft * fm0, muscles),
        fiber_lengths_normalized=table(outputs["fiber_length"], muscles),
        fiber_velocities_normalized=table(outputs["fiber_velocity"], muscles),
        reserve_torques_Nm=table(
            U[M + model.n_extra :] * problem.settings.reserve_scale_Nm, coords
        ),
        moments_id_Nm=table(inputs.moments_Nm[grid.collocated].T, coords),
        muscle_moments_Nm=table(muscle_moments, coords),
        settings=problem.settings.model_dump(mode="json"),
        info={
            "mesh_intervals": len(grid.mesh_times_s) - 1,
            "padded_window_s": list(problem.padded_window_s),
            "padding_added_samples": list(problem.padding_added_samples),
            "padding_asked_samples": problem.padding_asked_samples,
            "initial_activation_tied": bool(problem.initial_activation_fixed),
            "window_s": [start, end],
            "nlp_variables": int(problem.nlp["x"].shape[0]),
            "nlp_constraints": int(problem.nlp["g"].shape[0]),
        },
        ipopt_log=log,
    )
