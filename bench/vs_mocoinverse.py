"""MocoInverse (OpenSim 4.6) against our solver, run alternately on the same machine.

    python bench/vs_mocoinverse.py            # 3D and 2D, rigid and compliant, 1 repeat
    python bench/vs_mocoinverse.py --case 3d --variant compliant --repeats 2
    python bench/vs_mocoinverse.py --transcriptions trapezoidal

Peer (its own process, ``_opensim_worker.py``), configured as the shared docs/peers.md:
ModelProcessor with external loads, mtp welded (3D), ModOpAddResiduals(250, 50, 1),
ModOpIgnoreTendonCompliance (rigid), DeGrooteFregly2016 muscles, passive fiber force ignored,
active force-length width x1.5, implicit tendon compliance for all muscles (compliant),
function-based paths (3D), ModOpAddReserves(1.0); 2D with an extra lumbar CoordinateActuator
(50 N m, control in [-1, 1]); kinematics from a TableProcessor (3D: coordinates.sto, 2D: the RRA
kinematics without its repeated last row, in a temporary file) with extra columns allowed;
mesh interval 0.02 s. Timed: ``inverse.solve()`` (Moco's set-up included), and the process.

Ours (its own process, ``_ours_worker.py``), end to end from the user's files to the written
results folder: the ``mrs solve CONFIG.json --output FOLDER`` command as its console script
runs it (``cli.main``), timed from process start to exit; 3D from coordinates_assembled.sto +
id_walk.sto + function-based paths (unfiltered, as Moco uses the kinematics as given), 10 leg
DOFs, 80 muscles; 2D from the 60 Hz IK + ID (default 6 Hz filter), 6 leg DOFs, 18 muscles. The
2D muscle analysis runs in OpenSim (a subprocess of ours); "cold" runs point MRS_CACHE_DIR at a
fresh temporary folder, "warm" runs reuse it. The 3D paths are polynomials of the coordinates,
which the package evaluates itself (no OpenSim process, nothing cached: cold and warm are the
same work; ``geometry_source`` in the results says which it was). Matched settings:
curve_set='opensim', ignore_passive_fiber_force, active_force_width_scale=1.5,
mesh_interval_s=0.02,
padding_samples=0, reserve_scale_Nm=1 and reserve_weight=1 (Moco's weight-1 cost on 1 N m
reserves), formulation 'rigid' or 'F3' (Moco's implicit tendon compliance = the paper's
formulation 3) with extra_control_weight=1 on uF^2 (= Moco's 0.01 (dF~T/dt)^2, since
dF~T/dt = 10 uF); trapezoidal and Radau (degree 3) transcriptions.

Our stopping rule is the package's (IPOPT tol 1e-6, as in the paper), Moco's looser 1e-3
(``set_convergence_tolerance`` and ``set_constraint_tolerance``) unless a transcription is
given as ``NAME@moco-tolerance`` (``--transcriptions radau,radau@moco-tolerance``): then our
IPOPT ``tol`` and ``constr_viol_tol`` are 1e-3 too, and the activations are also compared with
ours at the package's tolerance (what the looser rule costs in accuracy).

Order in each repeat of each case and variant: Moco, ours cold (each transcription), ours warm
(each transcription); after the repeats, per transcription, one untimed cold run of ours for
memory (the process tree's PSS sampled every 20 ms: the forked leg solvers and the OpenSim
worker included) and one "first use" run with fresh compiled derivative kernels as well
(``MRS_COMPILED_DIR``; the timed runs reuse the machine's, built once per formulation and curve
set). Ratios use the best time of the converged runs of each (Moco's ``success``). Targets: 3D
all compliant >= 50x faster than MocoInverse, 3D rigid >= 20x (Moco's solve() wall over our
cold end-to-end process wall), our peak memory <= 500 MB on 3D.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    DATA,
    GAIT10_COORDS_BOTH,
    MATCHED_MUSCLE_MODEL,
    PEER_WORKER,
    REFERENCE,
    bytecode_sentence,
    fmt,
    machine_info,
    machine_line,
    md_table,
    print_failure,
    print_targets,
    python_for_opensim,
    rajagopal_config,
    run_json_subprocess,
    run_mrs_command,
    simple_config,
    target_line,
    targets_md,
    write_results,
)
from vs_static_optimization import dedup_kinematics  # noqa: E402

MAIN_3D = [f"{m}_{s}" for s in ("r", "l") for m in
           ("soleus", "gasmed", "gaslat", "tibant", "vaslat", "vasmed", "vasint", "recfem",
            "bflh", "semimem", "glmax1", "glmax2", "glmed1", "glmed2", "iliacus", "psoas")]
MAIN_2D = [f"{m}_{s}" for s in ("r", "l") for m in
           ("hamstrings", "bifemsh", "glut_max", "iliopsoas", "rect_fem", "vasti", "gastroc",
            "soleus", "tib_ant")]
REFERENCE_SOLUTIONS = {
    ("3d", "rigid"): "walk3d_rigid_fbp_mesh0.02",
    ("3d", "compliant"): "walk3d_compliant_all_fbp_mesh0.02",
    ("2d", "rigid"): "walk2d_rigid_rra_mesh0.02",
    ("2d", "compliant"): "walk2d_compliant_all_rra_mesh0.02",
}
MATCHED = dict(MATCHED_MUSCLE_MODEL, mesh_interval_s=0.02, padding_samples=0)


def case_specs(tmp: Path) -> dict:
    r = DATA / "rajagopal_walking_3d"
    g = DATA / "gait10dof18musc_walking"
    rra = dedup_kinematics(g / "subject_adjusted_Kinematics_q.sto", tmp)
    return {
        "3d": {"peer": {"model": str(r / "subject_walk_scaled.osim"),
                        "external_loads": str(r / "grf_walk.xml"),
                        "weld_joints": ["mtp_r", "mtp_l"],
                        "function_based_paths":
                            str(r / "subject_walk_scaled_FunctionBasedPathSet.xml"),
                        "kinematics": str(r / "coordinates.sto"), "t0": 0.48, "t1": 1.61},
               "ours": rajagopal_config(), "main": MAIN_3D},
        "2d": {"peer": {"model": str(g / "subject01.osim"),
                        "external_loads": str(g / "subject01_walk_grf.xml"),
                        "lumbar_actuator": "lumbar_extension",
                        "kinematics": str(rra), "t0": 0.6, "t1": 1.9},
               "ours": simple_config(coordinates=list(GAIT10_COORDS_BOTH)), "main": MAIN_2D},
    }


#: a transcription label's suffix for Moco's stopping rule (``radau@moco-tolerance``)
MOCO_TOLERANCE = "moco-tolerance"
#: MocoInverse's convergence and constraint tolerances (docs/peers.md)
MOCO_TOLERANCE_VALUE = 1e-3


def split_label(label: str) -> tuple[str, bool]:
    """'radau@moco-tolerance' -> ('radau', True); 'radau' -> ('radau', False)."""
    transcription, _, rule = label.partition("@")
    if rule not in ("", MOCO_TOLERANCE):
        raise SystemExit(f"unknown stopping rule {rule!r} in {label!r} (only {MOCO_TOLERANCE})")
    return transcription, bool(rule)


def our_settings(variant: str, label: str) -> dict:
    transcription, moco_tolerance = split_label(label)
    s = dict(MATCHED, transcription=transcription)
    if variant == "rigid":
        s["formulation"] = "rigid"
    else:
        s["formulation"] = "F3"
        s["extra_control_weight"] = 1.0
    if moco_tolerance:
        s["solver"] = {"tolerance": MOCO_TOLERANCE_VALUE,
                       "options": {"constr_viol_tol": MOCO_TOLERANCE_VALUE}}
    return s


def agreement(ours: dict, theirs: dict, muscles: list[str]) -> dict:
    """Activation RMS per muscle (median and max over the main muscles) and the largest absolute
    difference at any time, ours interpolated at Moco's times inside the overlap."""
    t_p = np.asarray(theirs["time"])
    t_o = np.asarray(ours["time"])
    inside = (t_p >= t_o[0] - 1e-9) & (t_p <= t_o[-1] + 1e-9)
    rms, peak_diff, max_abs = {}, {}, 0.0
    for m in muscles:
        if m not in ours["columns"] or m not in theirs["columns"]:
            continue
        p = np.asarray(theirs["columns"][m])[inside]
        o = np.interp(t_p[inside], t_o, np.asarray(ours["columns"][m]))
        rms[m] = float(np.sqrt(np.mean((o - p) ** 2)))
        peak_diff[m] = float(o.max() - p.max())
        max_abs = max(max_abs, float(np.abs(o - p).max()))
    if not rms:
        return {"muscles": 0}
    values = np.array(list(rms.values()))
    return {"muscles": len(rms), "rms_median": float(np.median(values)),
            "rms_max": float(values.max()), "rms_max_muscle": max(rms, key=rms.get),
            "max_abs_difference": max_abs,
            "peak_difference_abs_max": float(np.abs(list(peak_diff.values())).max()),
            "rms_by_muscle": rms}


def reference_solution(case: str, variant: str) -> dict | None:
    from muscle_redundancy.io.storage import read_storage

    path = REFERENCE / "mocoinverse" / f"{REFERENCE_SOLUTIONS[(case, variant)]}_solution.sto"
    if not path.is_file():
        return None
    table = read_storage(path)
    cols = {}
    for label in table.labels:
        if label.startswith("/forceset/") and label.endswith("/activation"):
            cols[label[len("/forceset/"):-len("/activation")]] = table.column(label).tolist()
    return {"time": table.time_s.tolist(), "columns": cols}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", choices=["3d", "2d", "all"], default="all")
    parser.add_argument("--variant", choices=["rigid", "compliant", "all"], default="all")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--transcriptions", default="trapezoidal,radau",
                        help="ours, comma-separated; NAME@moco-tolerance stops at Moco's "
                             "tolerances (1e-3) instead of the package's (1e-6)")
    parser.add_argument("--warm-transcriptions", default=None,
                        help="transcriptions also run with a warm cache (default: all; "
                             "'none' for no warm runs)")
    parser.add_argument("--tag", default="", help="suffix of the results files")
    parser.add_argument("--mesh-interval", type=float, default=0.02)
    args = parser.parse_args(argv)
    transcriptions = args.transcriptions.split(",")
    for label in transcriptions:
        split_label(label)  # an unknown stopping rule stops here, before Moco runs
    warm_transcriptions = (transcriptions if args.warm_transcriptions is None else
                           [] if args.warm_transcriptions == "none" else
                           args.warm_transcriptions.split(","))
    # one file per case (and variant) run, so a later run of another case keeps this one
    stem = "_".join(["vs_mocoinverse"] + [v for v in (args.case, args.variant, args.tag)
                                          if v and v != "all"])
    info = machine_info()
    print(f"vs_mocoinverse.py {info['date']}, load {info['loadavg_at_start']}", flush=True)
    data = {"machine": info, "results": {}}
    targets = []
    rows = []
    with tempfile.TemporaryDirectory(prefix="mrs-bench-moco-") as tmp:
        tmp = Path(tmp)
        specs = case_specs(tmp)
        for case in (["3d", "2d"] if args.case == "all" else [args.case]):
            for variant in (["rigid", "compliant"] if args.variant == "all" else [args.variant]):
                key = f"{case}/{variant}"
                spec = specs[case]
                runs = {"moco": [], **{f"{t}/{w}": [] for t in transcriptions
                                       for w in ("cold", "warm")}}
                for rep in range(args.repeats):
                    job = dict(spec["peer"], mode="mocoinverse", variant=variant,
                               mesh_interval=args.mesh_interval, name=f"{case}_{variant}")
                    print(f"[{key}] repeat {rep + 1}: MocoInverse ...", flush=True)
                    peer = run_json_subprocess(PEER_WORKER, job, python=python_for_opensim())
                    runs["moco"].append(peer)
                    print(f"  Moco: ok={peer.get('ok')} success={peer.get('success')} "
                          f"solve() {peer.get('solve_wall_s', float('nan')):.1f} s, process "
                          f"{peer['process_wall_s']:.1f} s, {peer.get('iterations')} it, "
                          f"objective {peer.get('objective')}", flush=True)
                    print_failure(peer)
                    caches = {t: tmp / f"cache_{case}_{variant}_{t}_{rep}".replace("@", "_")
                              for t in transcriptions}
                    for warmth in ("cold", "warm"):
                        for t in (transcriptions if warmth == "cold" else warm_transcriptions):
                            config = dict(spec["ours"], settings=our_settings(variant, t))
                            config_path = tmp / f"config_{case}_{variant}_{t}.json".replace(
                                "@", "_")
                            config_path.write_text(json.dumps(config), encoding="utf-8")
                            output = tmp / f"out_{case}_{variant}_{t}_{warmth}".replace("@", "_")
                            # the user's command: mrs solve CONFIG --output FOLDER
                            ours = run_mrs_command(
                                ["solve", str(config_path), "--output", str(output),
                                 "--overwrite"], output, env={"MRS_CACHE_DIR": str(caches[t])})
                            runs[f"{t}/{warmth}"].append(ours)
                            print(f"  ours {t} {warmth}: ok={ours.get('ok')} converged="
                                  f"{ours.get('converged')} process "
                                  f"{ours['process_wall_s']:.2f} s (solve-only "
                                  f"{ours.get('solve_only_s', float('nan')):.2f}), "
                                  f"{ours.get('iterations')} it, objective "
                                  f"{ours.get('objective')}, memory "
                                  f"{ours.get('maxrss_self_mb', float('nan')):.0f} MB",
                                  flush=True)
                            print_failure(ours)
                for t in transcriptions:
                    config_path = tmp / f"config_{case}_{variant}_{t}.json".replace("@", "_")
                    extra = tmp / f"extra_{case}_{variant}_{t}".replace("@", "_")
                    output = tmp / f"out_{case}_{variant}_{t}_extra".replace("@", "_")
                    command = ["solve", str(config_path), "--output", str(output), "--overwrite"]
                    # memory: a cold run with the process tree sampled (not timed: the sampling
                    # takes CPU); first use: fresh compiled kernels too, as on a new machine
                    memory = run_mrs_command(command, output, tree_memory=True,
                                             env={"MRS_CACHE_DIR": str(extra / "cache_m")})
                    first = run_mrs_command(command, output, env={
                        "MRS_CACHE_DIR": str(extra / "cache_f"),
                        "MRS_COMPILED_DIR": str(extra / "compiled")})
                    runs[f"{t}/memory"], runs[f"{t}/first_use"] = [memory], [first]
                    print(f"  ours {t}: process tree peak PSS "
                          f"{memory.get('tree_peak_pss_mb', float('nan')):.0f} MB (RSS summed "
                          f"{memory.get('tree_peak_rss_sum_mb', float('nan')):.0f} MB); first "
                          f"use on this machine (kernels compiled) {first['process_wall_s']:.2f}"
                          f" s", flush=True)
                    print_failure(memory)
                    print_failure(first)
                result = summarize(case, variant, spec, runs, transcriptions)
                data["results"][key] = result
                _partial(stem, data, runs, key)
                for t in transcriptions:
                    s = result.get(t)
                    if not s:
                        if case == "3d":  # nothing to compare with: said, not left out
                            need = 20 if variant == "rigid" else 50
                            targets.append(target_line(
                                f"3D {variant} {t}: Moco solve() / our cold end-to-end (no "
                                "successful MocoInverse run)", None, ">=", need, "x"))
                        continue
                    rows.append([case.upper(), variant, t, result["moco_solve_s"],
                                 result["moco_process_s"], result["moco_iterations"],
                                 s["cold_process_s"], s["warm_process_s"], s["solve_only_s"],
                                 s["ratio_solve_vs_cold"], s["ratio_solve_vs_warm"],
                                 s["ratio_solve_vs_solve_only"], s["converged"],
                                 s["iterations"], s["peak_memory_mb"],
                                 s["agreement"].get("rms_median"), s["agreement"].get("rms_max"),
                                 s["agreement"].get("max_abs_difference")])
                    if case == "3d":
                        need = 20 if variant == "rigid" else 50
                        rule = (" (both at Moco's tolerance 1e-3)" if split_label(t)[1]
                                else "")
                        failed = s.get("cold_process_s") is None  # no run of ours converged
                        line = target_line(
                            f"3D {'rigid' if variant == 'rigid' else 'all compliant'} {t}: "
                            f"Moco solve() / our cold end-to-end{rule}"
                            + (" (no run of ours converged)" if failed else ""),
                            s["ratio_solve_vs_cold"], ">=", need, "x")
                        if failed:
                            line["met"] = False  # a solve that failed meets no target
                        targets.append(line)
                        targets.append(target_line(f"3D {variant} {t}: our peak memory",
                                                   s["peak_memory_mb"], "<=", 500, " MB"))
                for kind in runs:
                    for r in runs[kind]:
                        r.pop("activations", None)
                result["runs"] = runs
    data["targets"] = targets
    header = ["case", "variant", "ours", "Moco solve() s", "Moco process s", "Moco it",
              "ours cold e2e s", "ours warm e2e s", "ours solve-only s", "ratio vs cold",
              "ratio vs warm", "ratio vs solve-only", "ours converged", "ours it",
              "ours peak MB (tree PSS)", "act. RMS median", "act. RMS max", "act. max abs diff"]
    md = [f"# MocoInverse vs ours ({info['date']})", "",
          machine_line(info) + " "
          "(other work may have shared the machine). Ratios: Moco `solve()` wall over ours. "
          "Ours end to end = the whole process (Python start, imports, reading the files, "
          "muscle analysis (2D: OpenSim in a subprocess (cold) or from the cache (warm); 3D: "
          "the function-based paths evaluated in-process, cold and warm alike), filtering, "
          "static-optimization guess, NLP build, IPOPT, writing the results folder). "
          + bytecode_sentence(info) +
          "Solve-only = NLP build + guess + IPOPT. Only converged runs are timed (Moco's: "
          "`success`); runs that did not converge are counted in the sections below. Our "
          "timed runs reuse the per-machine cache of compiled derivative kernels "
          "(`MRS_COMPILED_DIR`, built once per formulation and curve set); `first_use_s` is "
          "one run with a fresh one as well, as on a new machine. Peak memory: the largest sum "
          "of PSS over our command's process tree (the forked leg solvers and any OpenSim "
          "worker included), from one extra untimed cold run sampled every 20 ms. Activation "
          "agreement over the main muscles (3D: 32 of 80; 2D: all 18), against this run's Moco "
          "solution.", "",
          "Where the two problems differ (so objectives are not comparable): Moco stops at "
          "IPOPT tolerances 1e-3 (ours 1e-6, the paper's, unless a transcription says "
          "@moco-tolerance); Moco solves the whole body as one NLP (3D: every free coordinate, "
          "with residual and upper-body actuators in its cost), ours the chosen leg DOFs (3D: "
          "10, as two independent NLPs, one per leg); Moco computes the inverse dynamics from "
          "the kinematics and the ground reaction forces (3D: coordinates.sto; 2D: the "
          "unfiltered RRA kinematics), ours reads the shared inverse-dynamics file (3D: "
          "id_walk.sto with coordinates_assembled.sto, unfiltered; 2D: the 60 Hz IK and ID with "
          "the 6 Hz filter), so 2D agreement includes the inputs' differences; Moco uses "
          "Hermite-Simpson collocation with a limited-memory Hessian and finite differences, "
          "ours trapezoidal or Radau collocation with the exact Hessian.", "",
          md_table(header, rows), "", "## Targets", "", targets_md(targets), ""]
    for key, result in data["results"].items():
        md += [f"## {key}", "", md_table(["quantity", "value"], [
            [k, v if not isinstance(v, dict) else ", ".join(f"{a}: {fmt(b)}" for a, b in
                                                             v.items() if a != "rms_by_muscle")]
            for k, v in result.items() if k not in ("runs",) + tuple(transcriptions)]), ""]
        for t in transcriptions:
            if t in result:
                md += [f"### {key} ours {t}", "", md_table(["quantity", "value"], [
                    [k, v if not isinstance(v, dict) else ", ".join(
                        f"{a}: {fmt(b)}" for a, b in v.items() if a != "rms_by_muscle")]
                    for k, v in result[t].items()]), ""]
    write_results(stem, "\n".join(md), data)
    print("targets:")
    print_targets(targets)
    return 0


def _partial(stem: str, data: dict, runs: dict, key: str) -> None:
    """Everything so far (results/<stem>_partial.json), in case a long run is stopped."""
    import json

    from _common import RESULTS, _json_default

    slim = {k: [{a: b for a, b in r.items() if a != "activations"} for r in v]
            for k, v in runs.items()}
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = dict(data, partial_runs={key: slim})
    (RESULTS / f"{stem}_partial.json").write_text(json.dumps(out, default=_json_default))


def summarize(case, variant, spec, runs, transcriptions) -> dict:
    ok_moco = [r for r in runs["moco"] if r.get("ok") and r.get("success")]
    out = {}
    if not ok_moco:
        print(f"[{case}/{variant}] no MocoInverse run succeeded: nothing to compare", flush=True)
        return {"moco_failed": True, "moco_solve_s": None, "moco_process_s": None,
                "moco_iterations": None,
                "moco_runs_failed": len(runs["moco"])}
    moco = min(ok_moco, key=lambda r: r["solve_wall_s"])
    out.update({
        "moco_solve_s": moco["solve_wall_s"], "moco_process_s": moco["process_wall_s"],
        "moco_solver_duration_s": moco["solver_duration_s"],
        "moco_iterations": moco["iterations"], "moco_objective": moco["objective"],
        "moco_success": moco["success"], "moco_peak_memory_mb": moco["maxrss_self_mb"],
        "moco_all_solve_s": [r["solve_wall_s"] for r in ok_moco],
        "moco_runs_failed": len(runs["moco"]) - len(ok_moco),
    })
    ref = reference_solution(case, variant)
    if ref is not None:
        out["this_moco_vs_shared_reference"] = agreement(moco["activations"], ref, spec["main"])
    for t in transcriptions:
        def converged(kind, t=t):
            return [r for r in runs.get(f"{t}/{kind}", []) if r.get("ok") and r.get("converged")]

        cold, warm = converged("cold"), converged("warm")
        failed = sum(1 for kind in ("cold", "warm") for r in runs.get(f"{t}/{kind}", [])
                     if not (r.get("ok") and r.get("converged")))
        if not cold:
            print(f"[{case}/{variant}] {t}: no cold run of ours converged: not timed",
                  flush=True)
            out[t] = {"converged": False, "runs_not_converged": failed,
                      "cold_process_s": None, "warm_process_s": None, "solve_only_s": None,
                      "ratio_solve_vs_cold": None, "ratio_solve_vs_warm": None,
                      "ratio_solve_vs_solve_only": None, "iterations": None,
                      "peak_memory_mb": None, "agreement": {}}
            continue
        memory = [r for r in runs.get(f"{t}/memory", []) if r.get("tree_peak_pss_mb")
                  and r.get("ok") and r.get("converged")]  # a failed run's peak flatters
        first_use = [r for r in runs.get(f"{t}/first_use", []) if r.get("ok")
                     and r.get("converged")]
        best_cold = min(r["process_wall_s"] for r in cold)
        best_warm = min(r["process_wall_s"] for r in warm) if warm else None
        solve_only = min(r["solve_only_s"] for r in cold + warm)
        first = cold[0]
        s = {
            "cold_process_s": best_cold, "warm_process_s": best_warm, "solve_only_s": solve_only,
            "all_cold_process_s": [r["process_wall_s"] for r in cold],
            "all_warm_process_s": [r["process_wall_s"] for r in warm],
            "ipopt_wall_s": min(r["ipopt_wall_s"] for r in cold + warm),
            "build_s": min(r["build_s"] for r in cold + warm),
            "static_optimization_guess_s": first.get("static_optimization_guess_s"),
            "muscle_analysis_and_rest_cold_s": best_cold - best_warm if warm else None,
            "ratio_solve_vs_cold": moco["solve_wall_s"] / best_cold,
            "ratio_solve_vs_warm": moco["solve_wall_s"] / best_warm if warm else None,
            "ratio_solve_vs_solve_only": moco["solve_wall_s"] / solve_only,
            "ratio_process_vs_cold": moco["process_wall_s"] / best_cold,
            "converged": failed == 0, "runs_not_converged": failed,
            "first_use_s": first_use[0]["process_wall_s"] if first_use else None,
            "iterations": first["iterations"], "objective": first["objective"],
            "nlp_variables": first["nlp_variables"], "mesh_intervals": first["mesh_intervals"],
            "muscles": first["n_muscles"], "geometry_source": first.get("geometry_source"),
            "max_reserve_torque_Nm": first["max_reserve_torque_Nm"],
            "max_moment_error_Nm": first["max_moment_error_Nm"],
            "peak_memory_mb": (max(r["tree_peak_pss_mb"] for r in memory) if memory
                               else None),
            "peak_memory_rss_summed_mb": (max(r["tree_peak_rss_sum_mb"] for r in memory)
                                          if memory else None),
            "maxrss_main_process_mb": max(r["maxrss_self_mb"] for r in cold + warm),
            "maxrss_largest_child_mb": max(r["maxrss_children_mb"] for r in cold),
            "agreement": agreement(first["activations"], moco["activations"], spec["main"]),
        }
        if ref is not None:
            s["agreement_vs_shared_reference"] = agreement(first["activations"], ref,
                                                           spec["main"])
        transcription, moco_tolerance = split_label(t)
        strict = [r for r in runs.get(f"{transcription}/cold", []) if r.get("ok")]
        if moco_tolerance and strict:
            # what stopping at 1e-3 changes: against ours at the package's tolerance
            s["agreement_vs_package_tolerance"] = agreement(
                first["activations"], strict[0]["activations"], spec["main"])
            s["objective_vs_package_tolerance"] = first["objective"] / strict[0]["objective"] - 1
        out[t] = s
        a = s["agreement"]
        print(f"[{case}/{variant}] {t}: Moco {moco['solve_wall_s']:.1f} s / ours cold "
              f"{best_cold:.2f} s = {s['ratio_solve_vs_cold']:.1f}x (warm "
              f"{fmt(s['ratio_solve_vs_warm'])}x, solve-only "
              f"{s['ratio_solve_vs_solve_only']:.1f}x); activations RMS median "
              f"{a.get('rms_median', float('nan')):.3f} max "
              f"{a.get('rms_max', float('nan')):.3f}, max |diff| "
              f"{a.get('max_abs_difference', float('nan')):.3f}; memory "
              f"{fmt(s['peak_memory_mb'])} MB", flush=True)
    return out


if __name__ == "__main__":
    sys.exit(main())
