"""Worker: one run of OUR package in its own process (never imports opensim).

    python bench/_ours_worker.py job.json out.json

job["mode"]:
  "cli"                 the ``mrs`` command itself with job["args"] (``cli.main``, as the console
                        script), e.g. ["solve", "config.json", "--output", "out"]; reports only
                        the process (memory); the results are read from the output folder.
  "solve_config"        end to end: TrialConfig.from_dict(job["config"]) -> solve_config(...,
                        output=job["output"]) (muscle analysis through OpenSim in a subprocess
                        when the config has no MuscleAnalysis folder; cache per MRS_CACHE_DIR or
                        the config's cache_dir). Reports the times and activations.
  "static_optimization" load_trial(config) then solve_static_optimization at job["times"]
                        ("trial": the trial's samples inside the window; "file:<path>": the time
                        column of a .sto/.mot inside the window).

Reports peak resident memory of this process (ru_maxrss of RUSAGE_SELF) and of its children
(the OpenSim muscle-analysis worker) separately.
"""

from __future__ import annotations

import json
import resource
import sys
import time
import warnings

STARTED = time.perf_counter()


def _maxrss_mb(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux: kilobytes


def _columns(df, names=None) -> dict:
    names = list(df.columns) if names is None else [n for n in names if n in df.columns]
    return {"time": df.index.to_numpy().tolist(),
            "columns": {n: df[n].to_numpy().tolist() for n in names}}


def run_solve_config(job: dict) -> dict:
    t0 = time.perf_counter()
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import solve_config

    t_import = time.perf_counter() - t0
    config = TrialConfig.from_dict(job["config"])
    t1 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solution = solve_config(config, output=job["output"], overwrite=True)
    t_solve_config = time.perf_counter() - t1
    so_time = solution.info.get("static_optimization_time_s")
    return {
        "ok": True,
        "import_s": t_import,
        "solve_config_s": t_solve_config,
        "ipopt_wall_s": solution.wall_time_s,
        "build_s": solution.build_time_s,
        # a trial solved in parts: wall_time_s is the elapsed time of all parts, builds included
        "solve_only_s": solution.wall_time_s if "independent_parts" in solution.info
        else solution.build_time_s + solution.wall_time_s,
        "static_optimization_guess_s": so_time,
        "converged": solution.converged,
        "status": solution.status,
        "iterations": solution.iterations,
        "objective": solution.objective,
        "max_reserve_torque_Nm": solution.max_reserve_torque_Nm,
        "max_moment_error_Nm": solution.max_moment_error_Nm,
        "nlp_variables": solution.info.get("nlp_variables"),
        "mesh_intervals": solution.info.get("mesh_intervals"),
        "n_muscles": len(solution.activations.columns),
        "activations": _columns(solution.activations),
    }


def run_static_optimization(job: dict) -> dict:
    t0 = time.perf_counter()
    import numpy as np

    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.solving.static_optimization import solve_static_optimization
    from muscle_redundancy.workflow import load_trial

    t_import = time.perf_counter() - t0
    config = TrialConfig.from_dict(job["config"])
    t1 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config)
    t_load = time.perf_counter() - t1
    start, end = trial.cycle_s
    times = job.get("times", "trial")
    if times == "trial":
        t = trial.time_s[(trial.time_s >= start - 1e-9) & (trial.time_s <= end + 1e-9)]
    elif times.startswith("file:"):
        from muscle_redundancy.io.storage import read_storage

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ft = np.unique(read_storage(times[5:]).time_s)
        t = ft[(ft >= start - 1e-9) & (ft <= end + 1e-9)]
    else:
        raise ValueError(times)
    settings = Settings(**job.get("settings", {}))
    t2 = time.perf_counter()
    result = solve_static_optimization(
        trial, settings, time_s=t, activation_lower_bound=settings.activation_lower_bound
    )
    t_call = time.perf_counter() - t2
    acts = {n: result.activations[:, i].tolist() for i, n in enumerate(result.muscle_names)}
    return {
        "ok": True,
        "import_s": t_import,
        "load_trial_s": t_load,
        "so_call_s": t_call,
        "so_reported_wall_s": result.wall_time_s,
        "frames": int(len(t)),
        "n_muscles": len(result.muscle_names),
        "converged": result.converged,
        "status": result.status,
        "iterations": result.iterations,
        "objective": result.objective,
        "max_abs_reserve_Nm": float(np.abs(result.reserve_torques_Nm).max()),
        "activations": {"time": np.asarray(t).tolist(), "columns": acts},
    }


def run_cli(job: dict, out_path: str) -> None:
    """The ``mrs`` command as its console script runs it (``cli.main``: the command, then its
    quick exit, which ends this process). The report is written by an exit handler, after the
    command is done; the driver reads the results folder (``_common.results_folder_report``)."""
    import atexit

    def report() -> None:
        out = {"ok": True, "mode": "cli", "args": job["args"],
               "worker_wall_s": time.perf_counter() - STARTED,
               "maxrss_self_mb": _maxrss_mb(resource.RUSAGE_SELF),
               "maxrss_children_mb": _maxrss_mb(resource.RUSAGE_CHILDREN),
               "opensim_imported": "opensim" in sys.modules}
        with open(out_path, "w", encoding="utf-8") as handle:
            json.dump(out, handle)

    atexit.register(report)
    sys.argv = ["mrs", *job["args"]]
    from muscle_redundancy.cli import main as mrs

    mrs()


def main() -> int:
    job_path, out_path = sys.argv[1], sys.argv[2]
    with open(job_path, encoding="utf-8") as handle:
        job = json.load(handle)
    mode = job["mode"]
    if mode == "cli":
        run_cli(job, out_path)
        return 0  # not reached: the command's quick exit ends the process
    if mode == "solve_config":
        out = run_solve_config(job)
    elif mode == "static_optimization":
        out = run_static_optimization(job)
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    out["worker_wall_s"] = time.perf_counter() - STARTED
    out["maxrss_self_mb"] = _maxrss_mb(resource.RUSAGE_SELF)
    out["maxrss_children_mb"] = _maxrss_mb(resource.RUSAGE_CHILDREN)
    out["opensim_imported"] = "opensim" in sys.modules
    with open(out_path, "w", encoding="utf-8") as handle:
        json.dump(out, handle)
    return 0


if __name__ == "__main__":
    sys.exit(main())
