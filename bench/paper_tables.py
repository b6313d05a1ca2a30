"""The evaluation of De Groote et al. (2016), Tables 1-4, with our solver.

    python bench/paper_tables.py                         # both cases, everything (long)
    python bench/paper_tables.py --case simple           # gait10dof18musc only
    python bench/paper_tables.py --quick                 # F3 and F4 only
    python bench/paper_tables.py --case complex --quick --time-limit 120

Cases:
* simple: gait10dof18musc_walking, right leg (hip_flexion_r, knee_angle_r, ankle_angle_r),
  9 muscles, muscle-tendon lengths and moment arms computed by OpenSim (in a subprocess, cached),
  window 0.6-1.9 s (this data set's cycle; the paper's trial is not distributed with this model).
* complex: gait2392_walking, right leg, 5 DOFs, 43 muscles, its precomputed muscle_analysis
  folder, window 0.516-1.95 s, fiber-length bounds [0.2, 1.8] (semimem_r reaches 0.37 optimal
  lengths with a slack tendon, which makes the paper's [0.4, 1.6] infeasible; see README).

Grid: formulations F1-F4 x initial guess {static-optimization hot start, arbitrary} x
activation lower bound {0.01 (Tables 1-2), 0 (Tables 3-4; F3 and F4 only, F1/F2 divide by a and
refuse 0)}, each solved with 100 and 200 mesh intervals; paper settings otherwise (paper curves,
the paper's cost, i.e. without the package's default regularization of uF / uv, Radau degree 3,
padding 5 samples, exact Hessian, MUMPS, tolerance 1e-6, at most 2000 iterations, plus an
optional wall-time limit per solve).

Columns as the paper's tables: converged, optimal cost, accuracy (RMS of the excitation
difference between the 100- and 200-interval solutions, both interpolated onto the union of
their collocation times inside the cycle), robustness (RMS excitation difference between the
two initial guesses, 100 intervals), IPOPT iterations, wall time (of ``solve()``: build, guess,
IPOPT). This process never imports opensim.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    COMPLEX_FIBER_BOUNDS,
    complex_config,
    fmt,
    loadavg,
    machine_info,
    machine_line,
    md_table,
    rms_between,
    simple_config,
    write_results,
)

GUESSES = ("static-optimization", "arbitrary")
TABLE_NUMBER = {("simple", 0.01): 1, ("complex", 0.01): 2, ("simple", 0.0): 3,
                ("complex", 0.0): 4}
PAPER_NOTES = {
    "simple": "Paper (GPOPS-II + IPOPT/ma57, 2016 laptop): 7-45 s; F3 from the arbitrary guess "
              "7 s; accuracy about 0.002; F3/F4 converged from both guesses.",
    "complex": "Paper: 16-45 min; F3 from the arbitrary guess 988 s; accuracy about 0.002; "
               "F1 failed once (arbitrary guess), F2 failed from both guesses.",
}


def load_case(case: str):
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.workflow import fiber_length_warnings, load_trial

    cfg = simple_config() if case == "simple" else complex_config()
    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(TrialConfig.from_dict(cfg))
    load_s = time.perf_counter() - started
    extra = {} if case == "simple" else {"fiber_length_bounds": COMPLEX_FIBER_BOUNDS}
    notes = fiber_length_warnings(trial, Settings(**extra))
    if notes and case == "simple":
        extra = {"fiber_length_bounds": COMPLEX_FIBER_BOUNDS}
    return trial, load_s, extra, notes


def solve_one(trial, formulation, guess, bound, intervals, transcription, extra, time_limit):
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.solving.solve import solve

    solver = {"options": {"max_wall_time": float(time_limit)}} if time_limit else {}
    # the paper's cost: no regularization of uF / uv (the package default is 1e-3)
    settings = Settings(formulation=formulation, initial_guess=guess,
                        activation_lower_bound=bound, mesh_intervals=intervals,
                        transcription=transcription, solver=solver, extra_control_weight=0.0,
                        **extra)
    load = loadavg()
    started = time.perf_counter()
    solution = solve(trial, settings, raise_on_failure=False)
    wall = time.perf_counter() - started
    ex = solution.excitations
    row = {"formulation": formulation, "guess": guess, "activation_lower_bound": bound,
           "mesh_intervals": intervals, "converged": solution.converged,
           "status": solution.status, "iterations": solution.iterations,
           "objective": solution.objective, "wall_s": wall, "ipopt_wall_s": solution.wall_time_s,
           "build_s": solution.build_time_s,
           "max_reserve_torque_Nm": solution.max_reserve_torque_Nm, "loadavg_1min": load}
    print(f"  {formulation} {guess:19s} a>={bound:<4g} N={intervals}: "
          f"{'converged' if solution.converged else 'NOT converged (' + solution.status + ')'}"
          f", {solution.iterations} it, J {solution.objective:.6g}, {wall:.1f} s, load {load}",
          flush=True)
    return row, (ex.index.to_numpy(), ex.to_numpy())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", choices=["simple", "complex", "all"], default="all")
    parser.add_argument("--quick", action="store_true", help="F3 and F4 only")
    parser.add_argument("--formulations", default=None, help="e.g. F1,F3")
    parser.add_argument("--bounds", default="0.01,0", help="activation lower bounds")
    parser.add_argument("--transcription", choices=["radau", "trapezoidal"], default="radau")
    parser.add_argument("--tag", default="", help="suffix of the results files")
    parser.add_argument("--time-limit", type=float, default=600.0,
                        help="IPOPT max_wall_time per solve, s (0: none)")
    args = parser.parse_args(argv)
    formulations = (args.formulations.split(",") if args.formulations
                    else ["F3", "F4"] if args.quick else ["F1", "F2", "F3", "F4"])
    bounds = [float(b) for b in args.bounds.split(",")]
    info = machine_info()
    print(f"paper_tables.py {info['date']}, load {info['loadavg_at_start']}", flush=True)
    data = {"machine": info, "transcription": args.transcription, "time_limit_s":
            args.time_limit, "cases": {}}
    md = [f"# The paper's Tables 1-4 with our solver ({info['date']})", "",
          machine_line(info) + " "
          "(other work may have shared the machine). Transcription "
          f"{args.transcription}{' (degree 3)' if args.transcription == 'radau' else ''}, "
          f"IPOPT exact Hessian, MUMPS, tol 1e-6, at most 2000 iterations, wall limit "
          f"{args.time_limit:g} s per solve. Wall = `solve()` (build + guess + IPOPT). "
          "Accuracy: RMS excitation difference 100 vs 200 intervals (shown when both "
          "converged); robustness: RMS excitation difference between the two guesses (100 "
          "intervals; shown when both converged). Departure from the paper: our hot start is a "
          "rigid-tendon static optimization, not De Groote et al. (2009)'s method with "
          "activation dynamics, so the hot-start iterations and the robustness are not the "
          "paper's measure of the same thing.", ""]
    for case in (["simple", "complex"] if args.case == "all" else [args.case]):
        trial, load_s, extra, notes = load_case(case)
        print(f"[{case}] {len(trial.muscles)} muscles, {len(trial.coordinate_names)} DOFs, "
              f"window {trial.window_s}, loaded in {load_s:.2f} s, extra settings {extra}",
              flush=True)
        case_data = {"muscles": list(trial.muscle_names), "load_s": load_s,
                     "extra_settings": extra, "fiber_length_notes": notes, "tables": {}}
        for bound in bounds:
            forms = [f for f in formulations if bound > 0 or f in ("F3", "F4")]
            if not forms:
                continue
            table_rows, records = [], []
            for f in forms:
                exc = {}
                for guess in GUESSES:
                    for n in (100, 200):
                        row, e = solve_one(trial, f, guess, bound, n, args.transcription,
                                           extra, args.time_limit)
                        records.append(row)
                        exc[(guess, n)] = e
                start, end = trial.cycle_s
                robustness = rms_between(*exc[(GUESSES[0], 100)], *exc[(GUESSES[1], 100)],
                                         start, end)
                # the difference between two guesses' solutions: only if both converged
                both_guesses = all(r["converged"] for r in records if r["formulation"] == f
                                   and r["mesh_intervals"] == 100)
                if not both_guesses:
                    robustness = None
                for guess in GUESSES:
                    r100 = next(r for r in records if r["formulation"] == f and
                                r["guess"] == guess and r["mesh_intervals"] == 100)
                    r200 = next(r for r in records if r["formulation"] == f and
                                r["guess"] == guess and r["mesh_intervals"] == 200)
                    accuracy = rms_between(*exc[(guess, 100)], *exc[(guess, 200)], start, end)
                    both = r100["converged"] and r200["converged"]
                    r100["accuracy_rms"] = accuracy
                    r100["robustness_rms"] = robustness
                    r100["accuracy_valid"] = both
                    table_rows.append([
                        f, guess, r100["converged"], f"{r100['objective']:.6g}",
                        accuracy if both else None, robustness, r100["iterations"],
                        r100["wall_s"], r200["converged"], r200["iterations"], r200["wall_s"],
                        r100["max_reserve_torque_Nm"]])
            number = TABLE_NUMBER[(case, bound)]
            case_data["tables"][f"table{number}"] = {"activation_lower_bound": bound,
                                                     "runs": records}
            md += [f"## Table {number}: {case} model, activation >= {bound:g}", "",
                   md_table(["formulation", "initial guess", "converged", "optimal cost",
                             "accuracy (RMS e, 100 vs 200)", "robustness (RMS e, guesses)",
                             "iterations", "wall s", "converged (200)", "iterations (200)",
                             "wall s (200)", "max reserve N m"], table_rows), "",
                   PAPER_NOTES[case] + (f" Extra settings: {extra}." if extra else ""), ""]
        data["cases"][case] = case_data
    data["loadavg_at_end"] = loadavg()
    write_results("paper_tables" + ("" if args.case == "all" else f"_{args.case}")
                  + (f"_{args.tag}" if args.tag else ""), "\n".join(md), data)
    for case, c in data["cases"].items():
        for name, t in c["tables"].items():
            runs = [r for r in t["runs"] if r["mesh_intervals"] == 100]
            print(f"{case} {name}: " + "; ".join(
                f"{r['formulation']}/{r['guess'][:3]} {'ok' if r['converged'] else 'FAIL'} "
                f"{fmt(r['wall_s'])} s acc {fmt(r.get('accuracy_rms'))}" for r in runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
