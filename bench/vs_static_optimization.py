"""Our static optimization against OpenSim's (AnalyzeTool + StaticOptimization), every frame.

    python bench/vs_static_optimization.py               # 3D and 2D, one repeat
    python bench/vs_static_optimization.py --case 3d --repeats 2

Cases (as the shared docs/peers.md):
* 3D ``rajagopal_walking_3d``, 0.48-1.61 s, 1131 frames (1 kHz), 80 muscles, 10 leg DOFs,
  function-based paths.
* 2D ``gait10dof18musc_walking``, 0.6-1.9 s, 1321 frames (the RRA kinematics' time stamps),
  18 muscles, 6 leg DOFs.

OpenSim side (its own process, ``_opensim_worker.py``): the model processed as for the rigid
MocoInverse run (external loads, mtp welded for 3D, residuals, rigid DGF muscles, passive force
ignored, active width x1.5, function-based paths for 3D, 1 N m reserves; 2D with the lumbar
actuator), then AnalyzeTool + StaticOptimization at every frame of the kinematics
(3D: coordinates_assembled.sto, 2D: the RRA kinematics with its repeated last row dropped, in a
temporary file). Timed: ``tool.run()``; the process wall (import, model processing) is also shown.

Our side (its own processes, ``_ours_worker.py``), with matched settings (OpenSim curves,
passive force ignored, width x1.5, reserves 1 N m with weight 1), from the user's files (3D:
coordinates_assembled.sto + id_walk.sto and the function-based paths, which the package
evaluates itself, without OpenSim, so cold and warm are the same work; 2D: the 60 Hz IK + ID,
muscle analysis by OpenSim in a subprocess): the command
``mrs solve CONFIG --static-optimization`` (every data sample of the window: 3D the same 1131
frames as OpenSim, 2D the 60 Hz samples), timed from process start to exit with a cold
muscle-analysis cache (fresh MRS_CACHE_DIR) and a warm one; then, in Python, ``load_trial`` +
``solve_static_optimization`` at OpenSim's frame times (warm cache): the SO call alone, and the
activations compared with OpenSim's.

Runs alternate (OpenSim, ours cold, ours warm, OpenSim, ...). Target: 3D >= 50x faster, end
to end (OpenSim's ``tool.run()`` over our command's process, cold and warm).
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
    OURS_WORKER,
    PEER_WORKER,
    REFERENCE,
    bytecode_sentence,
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

MATCHED = MATCHED_MUSCLE_MODEL
REF_SO = {"3d": "walk3d_SO_dgf_step1_StaticOptimization_activation.sto",
          "2d": "walk2d_SO_dgf_step1_StaticOptimization_activation.sto"}


def dedup_kinematics(src: Path, folder: Path) -> Path:
    """A copy of a .sto/.mot (in a temporary folder) without rows repeating a time stamp."""
    lines = src.read_text(encoding="utf-8").splitlines(keepends=True)
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    header, rows = lines[: end + 2], lines[end + 2:]
    kept, last = [], None
    for row in rows:
        if not row.strip():
            continue
        t = float(row.split()[0])
        if last is not None and t <= last:
            continue
        kept.append(row)
        last = t
    header = [f"nRows={len(kept)}\n" if h.startswith("nRows=") else h for h in header]
    out = folder / src.name
    out.write_text("".join(header + kept), encoding="utf-8")
    return out


def cases(tmp: Path) -> dict:
    r = DATA / "rajagopal_walking_3d"
    g = DATA / "gait10dof18musc_walking"
    rra = dedup_kinematics(g / "subject_adjusted_Kinematics_q.sto", tmp)
    return {
        "3d": {
            "peer": {"mode": "static_optimization", "name": "walk3d_so",
                     "model": str(r / "subject_walk_scaled.osim"),
                     "external_loads": str(r / "grf_walk.xml"),
                     "weld_joints": ["mtp_r", "mtp_l"],
                     "function_based_paths":
                         str(r / "subject_walk_scaled_FunctionBasedPathSet.xml"),
                     "kinematics": str(r / "coordinates_assembled.sto"), "t0": 0.48, "t1": 1.61},
            "ours_config": rajagopal_config(),
            "times": "trial",
        },
        "2d": {
            "peer": {"mode": "static_optimization", "name": "walk2d_so",
                     "model": str(g / "subject01.osim"),
                     "external_loads": str(g / "subject01_walk_grf.xml"),
                     "lumbar_actuator": "lumbar_extension",
                     "kinematics": str(rra), "t0": 0.6, "t1": 1.9},
            "ours_config": simple_config(coordinates=list(GAIT10_COORDS_BOTH)),
            "times": f"file:{rra}",
        },
    }


def compare_activations(ours: dict, theirs: dict) -> dict:
    """RMS and peak differences over the muscles both have, at our frame times."""
    t_o = np.asarray(ours["time"])
    t_p = np.asarray(theirs["time"])
    rms, peak = {}, {}
    for name, values in ours["columns"].items():
        if name not in theirs["columns"]:
            continue
        p = np.interp(t_o, t_p, np.asarray(theirs["columns"][name]))
        o = np.asarray(values)
        rms[name] = float(np.sqrt(np.mean((o - p) ** 2)))
        peak[name] = float(o.max() - p.max())
    if not rms:
        return {"muscles": 0}
    r = np.array(list(rms.values()))
    pk = np.abs(np.array(list(peak.values())))
    return {"muscles": len(rms), "rms_median": float(np.median(r)), "rms_max": float(r.max()),
            "rms_max_muscle": max(rms, key=rms.get), "peak_abs_median": float(np.median(pk)),
            "peak_abs_max": float(pk.max()), "peak_abs_max_muscle": max(peak, key=lambda k:
                                                                         abs(peak[k]))}


def reference_activations(case: str) -> dict | None:
    from muscle_redundancy.io.storage import read_storage

    path = REFERENCE / "opensim_static_optimization" / REF_SO[case]
    if not path.is_file():
        return None
    table = read_storage(path)
    return {"time": table.time_s.tolist(),
            "columns": {label: table.column(label).tolist() for label in table.labels}}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", choices=["3d", "2d", "all"], default="all")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--tag", default="", help="suffix of the results files")
    args = parser.parse_args(argv)
    # one file per case run, so a later run of the other case keeps this one
    stem = "_".join(["vs_static_optimization"] + [v for v in (args.case, args.tag)
                                                  if v and v != "all"])
    info = machine_info()
    print(f"vs_static_optimization.py {info['date']}, load {info['loadavg_at_start']}")
    data = {"machine": info, "cases": {}}
    targets = []
    md = [f"# Our static optimization vs OpenSim Static Optimization ({info['date']})", "",
          machine_line(info) + " "
          "(other work may have shared the machine). Runs alternate OpenSim / ours. Only "
          "converged runs of ours are timed. The target compares processes end to end "
          "(OpenSim's tool.run() includes its own analysis set-up; ours, from the user's files "
          "to written results); the SO call alone is shown beside. "
          + bytecode_sentence(info) +
          "2D: OpenSim solves every "
          "frame of the RRA kinematics (1 kHz), our command every sample of the 60 Hz IK in "
          "the window, so the 2D process ratios compare different frame counts; the SO call "
          "is timed at OpenSim's frames.", ""]
    with tempfile.TemporaryDirectory(prefix="mrs-bench-so-") as tmp:
        tmp = Path(tmp)
        all_cases = cases(tmp)
        for case in (["3d", "2d"] if args.case == "all" else [args.case]):
            spec = all_cases[case]
            runs = {"peer": [], "ours_cold": [], "ours_warm": [], "ours_call": []}
            for rep in range(args.repeats):
                print(f"[{case}] repeat {rep + 1}: OpenSim Static Optimization ...", flush=True)
                peer = run_json_subprocess(PEER_WORKER, spec["peer"], python=python_for_opensim())
                runs["peer"].append(peer)
                print(f"  OpenSim: ok={peer.get('ok')} run "
                      f"{peer.get('run_wall_s', float('nan')):.2f} s, process "
                      f"{peer['process_wall_s']:.2f} s, frames {peer.get('frames')}",
                      flush=True)
                print_failure(peer)
                cache = tmp / f"cache_{case}_{rep}"
                env = {"MRS_CACHE_DIR": str(cache)}
                # the user's command, end to end: mrs solve CONFIG --static-optimization
                config_path = tmp / f"config_{case}.json"
                config_path.write_text(json.dumps(dict(spec["ours_config"], settings=MATCHED)),
                                       encoding="utf-8")
                output = tmp / f"out_{case}"
                for kind in ("ours_cold", "ours_warm"):
                    ours = run_mrs_command(["solve", str(config_path), "--static-optimization",
                                            "--output", str(output), "--overwrite"], output, env)
                    if ours.get("ok"):
                        ours["frames"] = len(ours.pop("activations")["time"])
                    runs[kind].append(ours)
                    print(f"  ours mrs solve --static-optimization ({kind[5:]} cache): ok="
                          f"{ours.get('ok')} process {ours['process_wall_s']:.2f} s, frames "
                          f"{ours.get('frames')}, peak memory "
                          f"{ours.get('maxrss_self_mb', float('nan')):.0f} MB", flush=True)
                    print_failure(ours)
                # the SO call alone, at OpenSim's frames (warm cache), for the time and agreement
                job = {"mode": "static_optimization", "config": spec["ours_config"],
                       "times": spec["times"], "settings": MATCHED}
                ours = run_json_subprocess(OURS_WORKER, job, env=env)
                runs["ours_call"].append(ours)
                print(f"  ours SO call at OpenSim's frames: ok={ours.get('ok')} SO "
                      f"{ours.get('so_call_s', float('nan')):.3f} s, load_trial "
                      f"{ours.get('load_trial_s', float('nan')):.2f} s, process "
                      f"{ours['process_wall_s']:.2f} s, frames {ours.get('frames')}", flush=True)
                print_failure(ours)
            # only runs that succeeded and converged are timed
            ok_peer = [r for r in runs["peer"] if r.get("ok")]
            ok_cold = [r for r in runs["ours_cold"] if r.get("ok") and r.get("converged")]
            ok_warm = [r for r in runs["ours_warm"] if r.get("ok") and r.get("converged")]
            ok_call = [r for r in runs["ours_call"] if r.get("ok") and r.get("converged")]
            summary = {}
            if ok_peer and ok_cold and ok_warm and ok_call:
                peer_run = min(r["run_wall_s"] for r in ok_peer)
                peer_proc = min(r["process_wall_s"] for r in ok_peer)
                so_call = min(r["so_call_s"] for r in ok_call)
                cold = min(r["process_wall_s"] for r in ok_cold)
                warm = min(r["process_wall_s"] for r in ok_warm)
                summary = {
                    "frames_opensim": ok_peer[0].get("frames"),
                    "frames_ours": ok_call[0]["frames"],
                    "frames_ours_command": ok_cold[0]["frames"],
                    "muscles_ours": ok_call[0]["n_muscles"],
                    "opensim_run_s": peer_run, "opensim_process_s": peer_proc,
                    "ours_so_call_s": so_call, "ours_process_cold_s": cold,
                    "ours_process_warm_s": warm,
                    "ours_call_process_warm_s": min(r["process_wall_s"] for r in ok_call),
                    "ours_load_trial_warm_s": min(r["load_trial_s"] for r in ok_call),
                    "ratio_run_vs_so_call": peer_run / so_call,
                    "ratio_process_vs_process_warm": peer_proc / warm,
                    "ratio_process_vs_process_cold": peer_proc / cold,
                    "ratio_run_vs_process_cold": peer_run / cold,
                    "ours_runs_not_converged": sum(
                        1 for kind in ("ours_cold", "ours_warm", "ours_call")
                        for r in runs[kind] if not (r.get("ok") and r.get("converged"))),
                    "ours_iterations": ok_call[0]["iterations"],
                    "ours_max_abs_reserve_Nm": ok_call[0]["max_abs_reserve_Nm"],
                    "ours_peak_memory_mb": max(r["maxrss_self_mb"]
                                               for r in ok_cold + ok_warm + ok_call),
                    "agreement_vs_this_opensim_run": compare_activations(
                        ok_call[0]["activations"], ok_peer[0]["activations"]),
                }
                ref = reference_activations(case)
                if ref is not None:
                    summary["this_opensim_run_vs_shared_reference"] = compare_activations(
                        ok_peer[0]["activations"], ref)
                    summary["ours_vs_shared_reference"] = compare_activations(
                        ok_call[0]["activations"], ref)
                print(f"[{case}] OpenSim run {peer_run:.2f} s / our SO call {so_call:.3f} s = "
                      f"{summary['ratio_run_vs_so_call']:.0f}x; OpenSim process {peer_proc:.2f}"
                      f" s / our process warm {warm:.2f} s = "
                      f"{summary['ratio_process_vs_process_warm']:.1f}x, cold {cold:.2f} s = "
                      f"{summary['ratio_process_vs_process_cold']:.1f}x")
                agree = summary["agreement_vs_this_opensim_run"]
                print(f"  activations ours vs OpenSim ({agree.get('muscles')} muscles): RMS "
                      f"median {agree.get('rms_median', float('nan')):.3f}, max "
                      f"{agree.get('rms_max', float('nan')):.3f} ({agree.get('rms_max_muscle')})"
                      f"; |peak diff| max {agree.get('peak_abs_max', float('nan')):.3f}")
                if case == "3d":  # end to end, as the targets are
                    targets.append(target_line("3D SO speed-up, processes end to end (ours "
                                               "warm cache)",
                                               summary["ratio_process_vs_process_warm"], ">=",
                                               50, "x"))
                    targets.append(target_line("3D SO speed-up, processes end to end (ours "
                                               "cold cache)",
                                               summary["ratio_process_vs_process_cold"], ">=",
                                               50, "x"))
            for kind in runs:
                for r in runs[kind]:
                    r.pop("activations", None)
            data["cases"][case] = {"runs": runs, "summary": summary}
            if summary:
                a = summary["agreement_vs_this_opensim_run"]
                ref_check = summary.get("this_opensim_run_vs_shared_reference", {})
                md += [f"## {case.upper()}", "", md_table(
                    ["quantity", "value"],
                    [["frames (OpenSim / our SO call / our command)",
                      f"{summary['frames_opensim']} / {summary['frames_ours']} / "
                      f"{summary['frames_ours_command']}"],
                     ["muscles (ours)", summary["muscles_ours"]],
                     ["OpenSim tool.run() s", summary["opensim_run_s"]],
                     ["OpenSim process s (import, model processing, run)",
                      summary["opensim_process_s"]],
                     ["ours: SO call s", summary["ours_so_call_s"]],
                     ["ours: mrs solve --static-optimization process s, warm cache",
                      summary["ours_process_warm_s"]],
                     ["ours: the same, cold cache (" + (
                         "the function-based paths evaluated in-process: the same work as "
                         "warm)" if case == "3d" else "OpenSim muscle analysis inside)"),
                      summary["ours_process_cold_s"]],
                     ["ours: SO-call process s (Python, warm cache) / its load_trial s",
                      f"{summary['ours_call_process_warm_s']:.2f} / "
                      f"{summary['ours_load_trial_warm_s']:.2f}"],
                     ["ratio tool.run() / SO call", summary["ratio_run_vs_so_call"]],
                     ["ratio process / process (warm)", summary["ratio_process_vs_process_warm"]],
                     ["ratio process / process (cold)", summary["ratio_process_vs_process_cold"]],
                     ["ours runs not converged (not timed), IPOPT iterations",
                      f"{summary['ours_runs_not_converged']}, {summary['ours_iterations']}"],
                     ["ours peak memory MB (the main process)", summary["ours_peak_memory_mb"]],
                     ["activation RMS ours vs OpenSim: median / max (muscle)",
                      f"{a.get('rms_median', float('nan')):.3f} / "
                      f"{a.get('rms_max', float('nan')):.3f} ({a.get('rms_max_muscle')})"],
                     ["abs peak-activation difference: median / max (muscle)",
                      f"{a.get('peak_abs_median', float('nan')):.3f} / "
                      f"{a.get('peak_abs_max', float('nan')):.3f} "
                      f"({a.get('peak_abs_max_muscle')})"],
                     ["check: this OpenSim run vs shared reference, RMS max",
                      ref_check.get("rms_max")],
                     ]), ""]
            else:
                md += [f"## {case.upper()}", "", "A run failed or did not converge; see the "
                       "JSON.", ""]
                if case == "3d":
                    line = target_line("3D SO speed-up, processes end to end (no complete set "
                                       "of converged runs)", None, ">=", 50, "x")
                    line["met"] = False
                    targets.append(line)
    data["targets"] = targets
    md += ["## Targets", "", targets_md(targets) if targets else
           "None for this case (the issue's target is the 3D case's)."]
    write_results(stem, "\n".join(md), data)
    print("targets:")
    print_targets(targets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
