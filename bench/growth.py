"""How our solve time grows with the number of muscles and of mesh intervals, and the paper's
complex case against its time targets.

    python bench/growth.py                      # everything (trapezoidal and Radau)
    python bench/growth.py --quick              # trapezoidal only, fewer sizes
    python bench/growth.py --only target        # just the complex-case time targets
    python bench/growth.py --sweep-transcriptions trapezoidal --time-limit 400

Case: gait2392 walking, right leg, 5 DOFs, 43 muscles, precomputed MuscleAnalysis, window
0.516-1.95 s, fiber-length bounds [0.2, 1.8] (see README), formulation F3. The target runs start
from the arbitrary guess (the paper's case with the hardest start); the sweeps from
``--sweep-guess`` (default: the static-optimization hot start, the package default), with an
IPOPT wall-time limit per solve (``--time-limit``; a capped run makes the slope a lower bound).
Every figure is the wall time of
``solve(trial, settings)``: NLP build, initial guess, IPOPT, collecting the solution (the trial is
loaded once before; its load time is reported separately).

* Muscles: the 43-muscle leg duplicated into 86 and 172 muscles. Every muscle is copied with a
  renamed copy (``<name>_copy<j>``) with the same geometry and parameters except the peak
  isometric force, split equally between the copies (so the same moments need the same
  activations and the problem stays equally feasible). 100 mesh intervals.
* Legs: the leg duplicated into 2 and 4 legs, each copy with its own coordinates (renamed
  ``<coordinate>_leg<j>``, same moments), so 43, 86 and 172 muscles in independent groups.
  Solved as one NLP (``split_independent_parts`` off: the growth of the solver itself) and as a
  user gets it by default (the independent legs solved as separate NLPs, in parallel
  processes). 100 mesh intervals.
* Mesh: 50, 100, 200, 400 intervals with the 43 muscles.
* Slopes: least-squares slope of log(time) against log(size), for total time and for time per
  IPOPT iteration (iteration counts change with size, which the per-iteration slope removes).
  Target: total-time slope <= 1.2, for duplicated legs as one NLP and for the mesh (the other
  two sweeps are shown, not targets); a sweep with a run that did not converge (the time
  limit) gives a lower bound, and says so. A target run that did not converge is not timed.
* Complex-case targets: 100 intervals, F3, arbitrary guess, wall time including the build:
  <= 2 s trapezoidal, <= 6 s Radau (degree 3), each with the package's default cost (uF
  weight 1e-3, a regularization) and with the paper's cost (uF weight 0); the sweeps use the
  default. The best of ``--repeats`` runs is compared.
  One extra run per transcription and cost is profiled (CasADi's per-callback timings of the
  same NLP and IPOPT options) to show where the time goes.

This process never imports opensim.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    COMPLEX_FIBER_BOUNDS,
    complex_config,
    fmt,
    loadavg,
    machine_info,
    machine_line,
    md_table,
    print_targets,
    slope_loglog,
    target_line,
    targets_md,
    write_results,
)


def load_complex_trial():
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import load_trial

    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(TrialConfig.from_dict(complex_config()))
    return trial, time.perf_counter() - started


def duplicated(trial, copies: int):
    """The trial with every muscle present ``copies`` times, peak force split between copies."""
    from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
    from muscle_redundancy.problem.trial import Trial

    if copies == 1:
        return trial
    muscles, names = [], []
    for j in range(copies):
        for m in trial.muscles:
            name = m.name if j == 0 else f"{m.name}_copy{j}"
            muscles.append(m.with_changes(name=name,
                                          max_isometric_force_N=m.max_isometric_force_N / copies))
            names.append(name)
    g = trial.geometry
    geometry = MuscleGeometry(
        time_s=g.time_s,
        muscle_names=tuple(names),
        coordinate_names=g.coordinate_names,
        lengths_m=np.concatenate([g.lengths_m] * copies, axis=1),
        moment_arms_m=np.concatenate([g.moment_arms_m] * copies, axis=1),
    )
    return Trial(tuple(muscles), geometry, trial.moments_Nm, trial.window_s,
                 f"{trial.name}_x{copies}", dict(trial.metadata))


def duplicated_legs(trial, copies: int):
    """The trial with its leg present ``copies`` times, each copy with its own coordinates
    (``<coordinate>_leg<j>``) and the same moments: independent groups of muscles."""
    from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
    from muscle_redundancy.problem.trial import Trial

    if copies == 1:
        return trial
    muscles = [m if j == 0 else m.with_changes(name=f"{m.name}_leg{j}")
               for j in range(copies) for m in trial.muscles]
    coordinates = [c if j == 0 else f"{c}_leg{j}"
                   for j in range(copies) for c in trial.geometry.coordinate_names]
    g = trial.geometry
    n, M, K = g.moment_arms_m.shape
    arms = np.zeros((n, M * copies, K * copies))
    for j in range(copies):
        arms[:, j * M:(j + 1) * M, j * K:(j + 1) * K] = g.moment_arms_m
    geometry = MuscleGeometry(
        time_s=g.time_s,
        muscle_names=tuple(m.name for m in muscles),
        coordinate_names=tuple(coordinates),
        lengths_m=np.concatenate([g.lengths_m] * copies, axis=1),
        moment_arms_m=arms,
    )
    return Trial(tuple(muscles), geometry, np.concatenate([trial.moments_Nm] * copies, axis=1),
                 trial.window_s, f"{trial.name}_{copies}legs", dict(trial.metadata))


def settings_for(transcription: str, intervals: int, guess: str = "arbitrary",
                 time_limit: float | None = None, split: bool = True,
                 extra_control_weight: float | None = None):
    """F3 settings of these runs; ``extra_control_weight`` None: the package default (the
    regularization of uF), 0: the paper's cost."""
    from muscle_redundancy.problem.settings import Settings

    solver = {"options": {"max_wall_time": float(time_limit)}} if time_limit else {}
    weight = {} if extra_control_weight is None else {"extra_control_weight": extra_control_weight}
    return Settings(formulation="F3", initial_guess=guess, transcription=transcription,
                    mesh_intervals=intervals, fiber_length_bounds=COMPLEX_FIBER_BOUNDS,
                    solver=solver, split_independent_parts=split, **weight)


def timed_solve(trial, transcription: str, intervals: int, guess: str = "arbitrary",
                time_limit: float | None = None, split: bool = True,
                extra_control_weight: float | None = None) -> dict:
    from muscle_redundancy.solving.solve import solve

    settings = settings_for(transcription, intervals, guess, time_limit, split,
                            extra_control_weight)
    load = loadavg()
    started = time.perf_counter()
    solution = solve(trial, settings, raise_on_failure=False)
    total = time.perf_counter() - started
    row = {
        "muscles": len(trial.muscles),
        "transcription": transcription,
        "guess": guess,
        "extra_control_weight": settings.extra_control_weight,
        "mesh_intervals": intervals,
        "converged": solution.converged,
        "status": solution.status,
        "iterations": solution.iterations,
        "objective": solution.objective,
        "total_wall_s": total,
        "ipopt_wall_s": solution.wall_time_s,
        "build_s": solution.build_time_s,
        "per_iteration_s": solution.wall_time_s / max(solution.iterations, 1),
        "nlp_variables": solution.info.get("nlp_variables"),
        "nlp_constraints": solution.info.get("nlp_constraints"),
        "loadavg_1min": load,
        "one_nlp": not split or len(trial.independent_parts()) == 1,
    }
    print(f"  {row['muscles']:4d} muscles {transcription:11s} {intervals:4d} intervals"
          f"{'' if row['one_nlp'] else ' (legs split)'}"
          f"{'' if extra_control_weight is None else f' uF weight {extra_control_weight:g}'}: "
          f"{'ok ' if row['converged'] else 'NOT converged'} {row['iterations']:4d} it, "
          f"total {total:7.2f} s (IPOPT {row['ipopt_wall_s']:.2f} s, build+guess "
          f"{row['build_s']:.2f} s), {row['per_iteration_s'] * 1e3:.0f} ms/it, load {load}",
          flush=True)
    return row


def profiled_solve(trial, transcription: str, intervals: int,
                   extra_control_weight: float | None = None) -> dict:
    """The same NLP and IPOPT options as ``solve``, with CasADi's per-callback wall times."""
    import casadi as ca

    from muscle_redundancy.parallelism import set_linear_algebra_threads
    from muscle_redundancy.solving.allocator import reuse_freed_memory
    from muscle_redundancy.solving.solve import ipopt_options, prepare
    from muscle_redundancy.transcription.derivatives import derivative_options

    settings = settings_for(transcription, intervals,
                            extra_control_weight=extra_control_weight)
    t0 = time.perf_counter()
    prepared = prepare(trial, settings)
    t1 = time.perf_counter()
    problem = prepared.nlp
    options = ipopt_options(settings, None)
    options.update(derivative_options(problem))
    set_linear_algebra_threads(problem.settings.solver.linear_algebra_threads)  # as solve() does
    if problem.settings.solver.reuse_freed_memory:
        reuse_freed_memory()
    solver = ca.nlpsol("profile", "ipopt", problem.nlp, options)
    t2 = time.perf_counter()
    solver(x0=prepared.initial_guess, lbx=problem.lbw, ubx=problem.ubw, lbg=problem.lbg,
           ubg=problem.ubg)
    t3 = time.perf_counter()
    stats = solver.stats()
    callbacks = {k[len("t_wall_"):]: float(v) for k, v in stats.items()
                 if k.startswith("t_wall_") and k != "t_wall_total"}
    ipopt_total = float(stats.get("t_wall_total", t3 - t2))
    in_callbacks = sum(v for k, v in callbacks.items() if k.startswith("nlp_"))
    out = {
        "transcription": transcription,
        "extra_control_weight": settings.extra_control_weight,
        "prepare_s": t1 - t0,
        "nlpsol_construction_s": t2 - t1,
        "ipopt_s": t3 - t2,
        "iterations": int(stats.get("iter_count", -1)),
        "callbacks_s": callbacks,
        "function_evaluations_s": in_callbacks,
        "ipopt_internal_s": ipopt_total - in_callbacks,
        "n_call": {k[len("n_call_"):]: int(v) for k, v in stats.items()
                   if k.startswith("n_call_")},
    }
    print(f"  profile {transcription} (uF weight {settings.extra_control_weight:g}): prepare "
          f"{out['prepare_s']:.2f} s, nlpsol "
          f"{out['nlpsol_construction_s']:.2f} s, IPOPT {out['ipopt_s']:.2f} s = callbacks "
          f"{in_callbacks:.2f} s ({', '.join(f'{k} {v:.2f}' for k, v in callbacks.items())}) + "
          f"IPOPT internal (linear algebra etc.) {out['ipopt_internal_s']:.2f} s", flush=True)
    return out


def _partial(data: dict) -> None:
    """Rows so far (results/growth_partial.json), in case a long run is stopped."""
    import json

    from _common import RESULTS, _json_default

    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "growth_partial.json").write_text(json.dumps(data, default=_json_default))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="trapezoidal only; muscles 43, 86; intervals 50, 100, 200")
    parser.add_argument("--transcriptions", default=None,
                        help="comma-separated (default trapezoidal,radau; --quick: trapezoidal)")
    parser.add_argument("--only", choices=["all", "target", "muscles", "legs", "mesh"],
                        default="all")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each target case")
    parser.add_argument("--tag", default="", help="suffix of the results files")
    parser.add_argument("--sweep-transcriptions", default=None,
                        help="transcriptions of the sweeps (default: --transcriptions)")
    parser.add_argument("--copies", default=None, help="muscle copies, e.g. 1,2,4")
    parser.add_argument("--intervals", default=None, help="mesh intervals, e.g. 50,100,200,400")
    parser.add_argument("--sweep-guess", choices=["arbitrary", "static-optimization"],
                        default="static-optimization",
                        help="initial guess of the sweeps (the target case is always "
                             "arbitrary)")
    parser.add_argument("--time-limit", type=float, default=600.0,
                        help="IPOPT max_wall_time per sweep solve, s")
    args = parser.parse_args(argv)
    transcriptions = (args.transcriptions.split(",") if args.transcriptions
                      else ["trapezoidal"] if args.quick else ["trapezoidal", "radau"])
    sweep_transcriptions = (args.sweep_transcriptions.split(",")
                            if args.sweep_transcriptions else transcriptions)
    copies_list = ([int(c) for c in args.copies.split(",")] if args.copies
                   else [1, 2] if args.quick else [1, 2, 4])
    intervals_list = ([int(n) for n in args.intervals.split(",")] if args.intervals
                      else [50, 100, 200] if args.quick else [50, 100, 200, 400])

    info = machine_info()
    print(f"growth.py {info['date']}, load {info['loadavg_at_start']}")
    trial, load_s = load_complex_trial()
    print(f"complex case loaded in {load_s:.2f} s: {len(trial.muscles)} muscles, "
          f"{len(trial.coordinate_names)} DOFs, window {trial.window_s}")
    data = {"machine": info, "trial_load_s": load_s, "target": {}, "muscles": [], "legs": [],
            "mesh": [], "slopes": {}, "profile": []}
    targets = []

    if args.only in ("all", "target"):
        print("complex case, F3, 100 intervals, arbitrary guess (wall incl. build), with the "
              "package's default uF weight and with the paper's cost (uF weight 0):")
        for transcription, limit in (("trapezoidal", 2.0), ("radau", 6.0)):
            if transcription not in transcriptions and args.transcriptions:
                continue
            for weight in (None, 0.0):
                runs = [timed_solve(trial, transcription, 100, extra_control_weight=weight)
                        for _ in range(max(args.repeats, 1))]
                converged = [r["total_wall_s"] for r in runs if r["converged"]]
                best = min(converged) if converged else None  # a failed solve is not timed
                key = transcription if weight is None else f"{transcription}/paper cost"
                data["target"][key] = {"runs": runs, "best_total_wall_s": best}
                cost = (f"uF weight {runs[0]['extra_control_weight']:g} (the package default)"
                        if weight is None else "the paper's cost (uF weight 0)")
                line = target_line(f"complex F3 100 intervals arbitrary guess, "
                                   f"{transcription}, {cost}, wall incl. build"
                                   + ("" if converged else " (no run converged)"), best,
                                   "<=", limit, " s")
                if not converged:
                    line["met"] = False  # a solve that failed meets no time target
                targets.append(line)
                data["profile"].append(profiled_solve(trial, transcription, 100, weight))
                _partial(data)

    if args.only in ("all", "muscles"):
        print("muscles (100 intervals):")
        for transcription in sweep_transcriptions:
            for copies in copies_list:
                data["muscles"].append(timed_solve(duplicated(trial, copies), transcription, 100,
                                                   args.sweep_guess, args.time_limit))
                _partial(data)
    if args.only in ("all", "legs"):
        print("legs (100 intervals; one NLP, then split as by default):")
        for transcription in sweep_transcriptions:
            for split in (False, True):
                for copies in copies_list:
                    if split and copies == 1:
                        continue  # one leg: nothing to split, the same run as one NLP
                    data["legs"].append(timed_solve(duplicated_legs(trial, copies),
                                                    transcription, 100, args.sweep_guess,
                                                    args.time_limit, split=split))
                    _partial(data)
    if args.only in ("all", "mesh"):
        print("mesh intervals (43 muscles):")
        for transcription in sweep_transcriptions:
            for n in intervals_list:
                data["mesh"].append(timed_solve(trial, transcription, n, args.sweep_guess,
                                                args.time_limit))
                _partial(data)

    # (kind, size key, label, one NLP or not (None: either), a target of the issue): the
    # issue's muscle growth is by duplicated legs, solved as one NLP; the split legs run on
    # the second core from 86 muscles on (not the solver's growth), and copies on the same DOFs
    # make each moment constraint couple more muscles: both are shown, not targets
    sweeps = [("muscles", "muscles", "muscles (copies on the same DOFs)", None, False),
              ("legs", "muscles", "muscles (duplicated legs, one NLP)", True, True),
              ("legs", "muscles", "muscles (duplicated legs, split as by default)", False, False),
              ("mesh", "mesh_intervals", "mesh intervals", None, True)]
    for kind, key, label, one_nlp, is_target in sweeps:
        for transcription in sweep_transcriptions:
            rows = [r for r in data[kind] if r["transcription"] == transcription
                    and (one_nlp is None or r["one_nlp"] == one_nlp
                         or r["muscles"] == len(trial.muscles))]
            if len(rows) < 2:
                continue
            x = [r[key] for r in rows]
            s_total = slope_loglog(x, [r["total_wall_s"] for r in rows])
            s_iter = slope_loglog(x, [r["per_iteration_s"] for r in rows])
            # a run stopped by the wall-time limit (or failed) took at least that long: with
            # the largest sizes capped, the slope is a lower bound (below 1.2 it shows nothing)
            capped = [r[key] for r in rows if not r["converged"]]
            data["slopes"][f"{label}/{transcription}"] = {
                "total": s_total, "per_iteration": s_iter, "target": is_target,
                "not_converged_at": capped}
            bound = " (a lower bound: runs not converged at " + ", ".join(map(str, capped)) + ")"
            name = (f"log-log slope of time vs {label}, {transcription}"
                    f"{bound if capped else ''}")
            if is_target:
                line = target_line(name, s_total, "<=", 1.2)
                if capped and line["met"]:
                    line["met"] = None  # a lower bound cannot show that a slope is small
                targets.append(line)
            print(f"  slope {label} {transcription}: total {s_total:.2f}, per iteration "
                  f"{s_iter:.2f}{bound if capped else ''}{'' if is_target else ' (not a target)'}")

    data["targets"] = targets
    data["loadavg_at_end"] = loadavg()
    md = [f"# Growth of our solve time ({info['date']})", "",
          machine_line(info) + ", "
          f"at end {data['loadavg_at_end']} (other work may have shared the machine).",
          "Case: gait2392 right leg, F3, fiber-length bounds [0.2, 1.8]; the target runs start "
          f"from the arbitrary guess, the sweeps from the {args.sweep_guess} guess. "
          "Times are wall seconds of `solve()` (build + guess + IPOPT + solution); "
          f"loading the trial took {load_s:.2f} s.", "", "## Targets", "", targets_md(targets)]
    header = ["muscles", "transcription", "guess", "uF weight", "intervals", "converged",
              "iterations",
              "objective",
              "total s", "IPOPT s", "build+guess s", "ms/iteration", "NLP vars", "load"]

    def rows_of(rows):
        return [[r["muscles"], r["transcription"], r["guess"], r["extra_control_weight"],
                 r["mesh_intervals"], r["converged"],
                 r["iterations"], r["objective"], r["total_wall_s"], r["ipopt_wall_s"],
                 r["build_s"], r["per_iteration_s"] * 1e3, r["nlp_variables"],
                 r["loadavg_1min"]] for r in rows]

    if data["target"]:
        md += ["", "## Complex case, 100 intervals (every run)", "",
               md_table(header, rows_of([r for v in data["target"].values()
                                         for r in v["runs"]]))]
    if data["profile"]:
        md += ["", "## Where the time goes (one profiled run each)", "",
               md_table(["transcription", "uF weight", "prepare s", "nlpsol s", "IPOPT s",
                         "iterations", "function evaluations s", "IPOPT internal s",
                         "callbacks"],
                        [[p["transcription"], p["extra_control_weight"], p["prepare_s"],
                          p["nlpsol_construction_s"],
                          p["ipopt_s"], p["iterations"], p["function_evaluations_s"],
                          p["ipopt_internal_s"],
                          ", ".join(f"{k} {fmt(v)}" for k, v in p["callbacks_s"].items())]
                         for p in data["profile"]])]
    if data["muscles"]:
        md += ["", "## Time vs muscles (100 intervals)", "", md_table(header,
                                                                      rows_of(data["muscles"]))]
    if data["legs"]:
        md += ["", "## Time vs muscles in duplicated legs (100 intervals; one NLP, then split)",
               "", md_table(header + ["one NLP"], [row + [r["one_nlp"]] for row, r in
                                                  zip(rows_of(data["legs"]), data["legs"],
                                                      strict=True)])]
    if data["mesh"]:
        md += ["", "## Time vs mesh intervals (43 muscles)", "", md_table(header,
                                                                          rows_of(data["mesh"]))]
    if data["slopes"]:
        md += ["", "## Log-log slopes", "",
               md_table(["sweep", "slope of total time", "slope of time per iteration",
                         "a target", "not converged at"],
                        [[k, v["total"], v["per_iteration"], v["target"],
                          ", ".join(map(str, v["not_converged_at"])) or "-"]
                         for k, v in data["slopes"].items()]),
               "", "The issue's targets are the slopes against duplicated legs solved as one "
               "NLP and against mesh intervals. Split legs run on the second core from 86 "
               "muscles on, so their slope is not the solver's growth; copies of the muscles on "
               "the same DOFs make every moment constraint couple more muscles (fill in the "
               "factorization grows faster than the muscles). Both are shown for information."]
    write_results("growth" + (f"_{args.tag}" if args.tag else ""), "\n".join(md), data)
    print("targets:")
    print_targets(targets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
