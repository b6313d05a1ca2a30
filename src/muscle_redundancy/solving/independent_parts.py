"""Solving a trial as independent parts (e.g. the two legs) and merging the solutions.

When no muscle links two groups of coordinates, the optimal control problem separates: the
cost is a sum and every constraint belongs to one group. Smaller NLPs factorize faster than
one large one, and the parts can run in parallel processes (each builds its own CasADi
problem; only the trial and settings are shipped).
"""

from __future__ import annotations

import multiprocessing
import time as _time
import warnings
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import pandas as pd

from ..parallelism import available_cpus, fork_is_safe, in_daemonic_process
from ..problem.settings import Settings
from ..problem.trial import Trial
from .solution import Solution

_TABLES = (
    "excitations",
    "activations",
    "tendon_forces_normalized",
    "tendon_forces_N",
    "fiber_lengths_normalized",
    "fiber_velocities_normalized",
    "reserve_torques_Nm",
    "moments_id_Nm",
    "muscle_moments_Nm",
)


def _solve_part(trial: Trial, settings: Settings) -> Solution:
    from .solve import prepare, run_ipopt

    # the notes are the whole trial's, put on the merged solution
    return run_ipopt(prepare(trial, settings), raise_on_failure=False)


def _solve_part_in_worker(trial: Trial, settings: Settings) -> tuple[Solution, list]:
    """``_solve_part`` in a worker process, with the warnings it raised (re-emitted by the
    parent: a forked child's warnings would otherwise be lost with its copy of the caller's
    ``catch_warnings`` list)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solution = _solve_part(trial, settings)
    return solution, [(str(w.message), w.category) for w in caught]


def number_of_workers(setting: int | str, n_parts: int) -> int:
    """Processes for ``n_parts`` parts: ``setting`` ('auto': one per part up to the available
    CPUs, where forking is safe and the process may start processes (not daemonic, e.g. a Dask
    worker); otherwise 1)."""
    if setting == "auto":
        if in_daemonic_process() or not fork_is_safe():
            return 1
        return max(1, min(n_parts, available_cpus()))
    return max(1, min(int(setting), n_parts))


def solve_parts(parts: list[Trial], settings: Settings, workers: int | str = 1) -> list[Solution]:
    """Solve each part, in ``workers`` processes (1: here, one after the other; 'auto':
    see ``number_of_workers``)."""
    workers = number_of_workers(workers, len(parts))
    if workers <= 1:
        return [_solve_part(part, settings) for part in parts]
    # fork where available: no re-import of the caller's script (spawn would need the
    # 'if __name__ == "__main__"' guard); CasADi holds no threads at this point
    methods = multiprocessing.get_all_start_methods()
    context = get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        results = list(pool.map(_solve_part_in_worker, parts, [settings] * len(parts)))
    for _, caught in results:
        for message, category in caught:
            warnings.warn(message, category, stacklevel=3)
    return [solution for solution, _ in results]


def merge_solutions(trial: Trial, parts: list[Solution], wall_time_s: float) -> Solution:
    """One solution of the whole trial from the solutions of its parts (same time grid)."""
    first = parts[0]
    tables = {}
    for name in _TABLES:
        merged = pd.concat([getattr(p, name) for p in parts], axis=1)
        columns = (
            trial.muscle_names
            if name not in ("reserve_torques_Nm", "moments_id_Nm", "muscle_moments_Nm")
            else trial.coordinate_names
        )
        tables[name] = merged[list(columns)]
    failed = [p for p in parts if not p.converged]
    info = dict(first.info)
    info["independent_parts"] = [
        {
            "muscles": list(p.activations.columns),
            "coordinates": list(p.reserve_torques_Nm.columns),
            "converged": p.converged,
            "status": p.status,
            "iterations": p.iterations,
            "objective": p.objective,
            "wall_time_s": p.wall_time_s,
        }
        for p in parts
    ]
    hot_starts = [p.info["initial_guess_static_optimization_failed"] for p in parts
                  if p.info.get("initial_guess_static_optimization_failed")]
    info.pop("initial_guess_static_optimization_failed", None)
    if hot_starts:
        info["initial_guess_static_optimization_failed"] = "; ".join(hot_starts)
    retries = [f"{', '.join(p.reserve_torques_Nm.columns)}: {p.info['corrector_retry']}"
               for p in parts if p.info.get("corrector_retry")]
    info.pop("corrector_retry", None)
    if retries:
        info["corrector_retry"] = "; ".join(retries)
    info["nlp_variables"] = sum(p.info.get("nlp_variables", 0) for p in parts)
    info["nlp_constraints"] = sum(p.info.get("nlp_constraints", 0) for p in parts)
    log = "\n".join(
        f"===== part {i + 1} of {len(parts)}: {', '.join(p.reserve_torques_Nm.columns)} =====\n"
        + p.ipopt_log
        for i, p in enumerate(parts)
    )
    return Solution(
        trial_name=trial.name,
        formulation=first.formulation,
        transcription=first.transcription,
        converged=not failed,
        status=failed[0].status if failed else first.status,
        iterations=max(p.iterations for p in parts),
        objective=sum(p.objective for p in parts),
        wall_time_s=wall_time_s,
        cpu_time_s=sum(p.cpu_time_s for p in parts),
        build_time_s=sum(p.build_time_s for p in parts),
        settings=first.settings,
        info=info,
        ipopt_log=log,
        **tables,
    )


def solve_independent_parts(
    trial: Trial, parts: list[Trial], settings: Settings, workers: int | str = 1
) -> Solution:
    started = _time.perf_counter()
    solutions = solve_parts(parts, settings, workers)
    return merge_solutions(trial, solutions, _time.perf_counter() - started)
