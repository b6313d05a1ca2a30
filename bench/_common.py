"""Shared helpers of the benchmark scripts (not a package module; imported by bench/*.py).

Nothing here imports opensim (or casadi): the scripts that solve with our package may import
casadi, and every OpenSim run goes through :func:`run_json_subprocess` on a worker script.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"
SHARED = Path(os.environ.get("MRS_SHARED", str(ROOT.parent / "shared"))).resolve()
DATA = SHARED / "data"
REFERENCE = SHARED / "reference"

# --------------------------------------------------------------------------- trial configurations
SIMPLE_COORDS = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
COMPLEX_COORDS = ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r",
                  "ankle_angle_r"]
RAJAGOPAL_COORDS = [f"{c}_{s}" for s in ("r", "l") for c in
                    ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")]
GAIT10_COORDS_BOTH = [f"{c}_{s}" for s in ("r", "l") for c in
                      ("hip_flexion", "knee_angle", "ankle_angle")]
#: gait2392's semimem_r reaches 0.37 optimal lengths with a slack tendon (README): the authors'
#: v2.1 bounds, without which F1-F4 are infeasible on this MuscleAnalysis.
COMPLEX_FIBER_BOUNDS = {"lower": 0.2, "upper": 1.8}


def simple_config(cache_dir: str | None = None, **extra) -> dict:
    """gait10dof18musc, right leg (3 DOFs, 9 muscles), geometry computed by OpenSim."""
    d = DATA / "gait10dof18musc_walking"
    cfg = {
        "name": "gait10dof18musc_walking",
        "model": str(d / "subject01.osim"),
        "motion": str(d / "subject01_walk_IK.mot"),
        "moments": str(d / "subject01_walk_ID.sto"),
        "coordinates": list(SIMPLE_COORDS),
        "window_s": [0.6, 1.9],
    }
    if cache_dir:
        cfg["cache_dir"] = str(cache_dir)
    cfg.update(extra)
    return cfg


def complex_config(**extra) -> dict:
    """gait2392, right leg (5 DOFs, 43 muscles), precomputed MuscleAnalysis folder."""
    d = DATA / "gait2392_walking"
    cfg = {
        "name": "gait2392_walking",
        "model": str(d / "subject1.osim"),
        "motion": str(d / "Walking_IK.mot"),
        "moments": str(d / "Walking_ID.sto"),
        "muscle_analysis": str(d / "muscle_analysis"),
        "coordinates": list(COMPLEX_COORDS),
        "window_s": [0.516, 1.95],
    }
    cfg.update(extra)
    return cfg


def rajagopal_config(cache_dir: str | None = None, **extra) -> dict:
    """Rajagopal 3D walking, both legs (10 DOFs, 80 muscles), function-based paths, unfiltered."""
    d = DATA / "rajagopal_walking_3d"
    cfg = {
        "name": "rajagopal_walking_3d",
        "model": str(d / "subject_walk_scaled.osim"),
        "motion": str(d / "coordinates_assembled.sto"),
        "moments": str(d / "id_walk.sto"),
        "function_based_paths": str(d / "subject_walk_scaled_FunctionBasedPathSet.xml"),
        "coordinates": list(RAJAGOPAL_COORDS),
        "window_s": [0.48, 1.61],
        "filter": {"enabled": False},
    }
    if cache_dir:
        cfg["cache_dir"] = str(cache_dir)
    cfg.update(extra)
    return cfg


OURS_WORKER = BENCH / "_ours_worker.py"
PEER_WORKER = BENCH / "_opensim_worker.py"
#: our settings matched to the peers' muscle model and cost (see README: matched settings)
MATCHED_MUSCLE_MODEL = dict(curve_set="opensim", ignore_passive_fiber_force=True,
                            active_force_width_scale=1.5, reserve_scale_Nm=1.0,
                            reserve_weight=1.0, reserve_control_limit=1000.0)

# --------------------------------------------------------------------------- measuring
def byte_compile_package() -> str:
    """Byte-compile our package's modules (``__pycache__`` beside them), as ``pip install``
    does, so that the timed commands do not compile them from source on every start: a
    process started with PYTHONDONTWRITEBYTECODE (this sandbox sets it) never writes them, and
    compiling them took 0.07-0.13 s of importing the package. Returns {"folder", "compiled"}
    (False if any module failed), for the results."""
    import compileall
    import importlib.util

    spec = importlib.util.find_spec("muscle_redundancy")
    if spec is None or not spec.submodule_search_locations:
        return {"folder": None, "compiled": False}
    folder = list(spec.submodule_search_locations)[0]
    return {"folder": folder, "compiled": bool(compileall.compile_dir(folder, quiet=1))}


def machine_info() -> dict:
    """The machine, the code and the load at the start of a benchmark (and our package
    byte-compiled: :func:`byte_compile_package`)."""
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {
        "git": git_state(),
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "host": platform.node(),
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
        "python": sys.version.split()[0],
        "loadavg_at_start": load,
        "package_bytecode": byte_compile_package(),
    }


def machine_line(info: dict) -> str:
    """The start of a results file's machine sentence, from ``machine_info()``."""
    return (f"Machine: {info['cpus']} CPUs ({info.get('cpu_model', 'unknown')}), load average "
            f"at start {info['loadavg_at_start']}")


def bytecode_sentence(info: dict) -> str:
    """Whether our timed commands started from byte-compiled modules (``machine_info()``)."""
    if (info.get("package_bytecode") or {}).get("compiled"):
        return "Our package's modules were byte-compiled beforehand, as pip install does. "
    return "Our package's modules were NOT byte-compiled beforehand (each command compiled them). "


def cpu_model() -> str:
    """The processor's name as the system reports it (Linux: /proc/cpuinfo's model name, family
    and model), so that figures from different machines of one kind can be told apart."""
    fields = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                key, _, value = line.partition(":")
                key = key.strip()
                if not key and fields:
                    break  # the first processor is enough
                if key in ("model name", "cpu family", "model"):
                    fields.setdefault(key, value.strip())
    except OSError:
        pass
    if "model name" in fields:
        return (f"{fields['model name']} (family {fields.get('cpu family', '?')}, "
                f"model {fields.get('model', '?')})")
    return platform.processor() or platform.machine() or "unknown"


def git_state() -> dict:
    """The commit and the uncommitted changes under src/ (the package is installed editable,
    and others may edit it while a benchmark runs)."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                                  timeout=30).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    return {"head": git("rev-parse", "--short", "HEAD"),
            "src_changes": git("status", "--porcelain", "--", "src")}


def loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def python_for_opensim() -> str:
    return os.environ.get("MRS_OPENSIM_PYTHON") or sys.executable


class TreeMemory:
    """Peak memory of a process and all its descendants (forked solver children, the OpenSim
    worker), sampled from ``/proc`` every ``interval_s`` in a thread of this process (Linux;
    elsewhere nothing is measured). Per sample, the sum over the tree of each process's PSS
    (proportional set size: pages shared by forked processes are split between them, so the
    sum is the memory the tree holds) and of its RSS (shared pages counted once per process:
    an upper bound). The peak between samples can be missed; the worker's own ``ru_maxrss``
    stays beside it."""

    def __init__(self, pid: int, interval_s: float = 0.05) -> None:
        import threading

        self.pid, self.interval_s = pid, interval_s
        self.peak_pss_kb = self.peak_rss_kb = 0
        self.peak_processes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        if Path("/proc/self/smaps_rollup").is_file():
            self._thread.start()

    def _tree(self) -> list[int]:
        parents: dict[int, list[int]] = {}
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/stat", encoding="utf-8") as handle:
                    ppid = int(handle.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(entry.name))
        tree, todo = [], [self.pid]
        while todo:
            pid = todo.pop()
            tree.append(pid)
            todo += parents.get(pid, [])
        return tree

    def _sample(self) -> None:
        pss = rss = n = 0
        for pid in self._tree():
            try:
                with open(f"/proc/{pid}/smaps_rollup", encoding="utf-8") as handle:
                    for line in handle:
                        if line.startswith("Pss:"):
                            pss += int(line.split()[1])
                        elif line.startswith("Rss:"):
                            rss += int(line.split()[1])
                n += 1
            except (OSError, ValueError):
                continue
        if pss > self.peak_pss_kb:
            self.peak_pss_kb, self.peak_processes = pss, n
        self.peak_rss_kb = max(self.peak_rss_kb, rss)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._sample()

    def stop(self) -> dict:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if not self.peak_pss_kb:
            return {}
        return {"tree_peak_pss_mb": self.peak_pss_kb / 1024.0,
                "tree_peak_rss_sum_mb": self.peak_rss_kb / 1024.0,
                "tree_processes_at_peak": self.peak_processes}


def run_json_subprocess(script: str | Path, job: dict, env: dict | None = None,
                        python: str | None = None, timeout: float | None = None,
                        tree_memory: bool = False) -> dict:
    """Run ``python script job.json out.json`` in a fresh temporary working folder.

    Returns the worker's JSON plus ``process_wall_s`` (parent-measured, includes interpreter
    start and imports), ``returncode``, ``loadavg`` (1-minute, after the run), with
    ``tree_memory`` the peak memory of the worker's process tree (:class:`TreeMemory`:
    ``tree_peak_pss_mb``, ``tree_peak_rss_sum_mb``; sampling costs about 8 ms of CPU every
    20 ms, so such a run is for memory, not for time) and ``stderr_tail`` on failure
    (``print_failure`` shows it).
    OpenSim writes ``opensim.log`` into its working folder, which is why the folder is
    temporary.
    """
    with tempfile.TemporaryDirectory(prefix="mrs-bench-") as tmp:
        job_path = Path(tmp) / "job.json"
        out_path = Path(tmp) / "out.json"
        job_path.write_text(json.dumps(job), encoding="utf-8")
        full_env = dict(os.environ)
        full_env.update(env or {})
        started = time.perf_counter()
        proc = subprocess.Popen([python or sys.executable, str(script), str(job_path),
                                 str(out_path)], cwd=tmp, env=full_env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        memory = TreeMemory(proc.pid, interval_s=0.02) if tree_memory else None
        try:
            _, stderr = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            if memory:
                memory.stop()
            raise
        wall = time.perf_counter() - started
        measured = memory.stop() if memory else {}
        if out_path.is_file():
            result = json.loads(out_path.read_text(encoding="utf-8"))
        else:
            result = {"ok": False}
        result["process_wall_s"] = wall
        result["returncode"] = proc.returncode
        result["loadavg"] = loadavg()
        result.update(measured)
        if proc.returncode != 0 or not result.get("ok", False):
            result["stderr_tail"] = (stderr or "")[-3000:]
        return result


def results_folder_report(folder: str | Path) -> dict:
    """What ``_ours_worker``'s solve_config mode reports, read from a results folder that
    ``mrs solve`` wrote (summary.json, activations.sto); for the "cli" mode."""
    from muscle_redundancy.io.storage import read_storage

    folder = Path(folder)
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    acts = read_storage(folder / "activations.sto")
    parts = summary.get("independent_parts")
    wall, build = summary["wall_time_s"], summary["build_time_s"]
    return {
        "converged": summary["converged"], "status": summary["status"],
        "iterations": summary["iterations"], "objective": summary["objective"],
        "ipopt_wall_s": wall, "build_s": build,
        # a trial solved in parts: wall_time_s is the elapsed time of all parts, builds included
        "solve_only_s": wall if parts else wall + build,
        "static_optimization_guess_s": summary.get("static_optimization_time_s"),
        "max_reserve_torque_Nm": summary.get("max_reserve_torque_Nm"),
        "max_moment_error_Nm": summary.get("max_moment_error_Nm"),
        "nlp_variables": summary.get("nlp_variables"),
        "mesh_intervals": summary.get("mesh_intervals"),
        "n_muscles": len(summary.get("muscles", [])),
        "geometry_source": summary.get("geometry_source"),
        "import_s": None,
        "activations": {"time": acts.time_s.tolist(),
                        "columns": {label: acts.column(label).tolist() for label in acts.labels}},
    }


def run_mrs_command(args: list[str], output: str | Path, env: dict | None = None,
                    tree_memory: bool = False) -> dict:
    """``mrs ARGS`` in a fresh process, as the console script runs it (``_ours_worker`` "cli"
    mode), timed from process start to exit; then what its results folder ``output`` says
    (``results_folder_report``). Exit 1 (not converged) still has a folder to read."""
    result = run_json_subprocess(OURS_WORKER, {"mode": "cli", "args": list(args)}, env=env,
                                 tree_memory=tree_memory)
    summary = Path(output) / "summary.json"
    if result.get("ok") and result.get("returncode") in (0, 1) and summary.is_file():
        result.update(results_folder_report(output))
    else:
        result["ok"] = False
    return result


def print_failure(result: dict) -> None:
    """The end of a failed run's stderr (nothing for a run that went well)."""
    if not result.get("ok"):
        print(result.get("stderr_tail", ""), flush=True)


def rms_between(t_a, x_a, t_b, x_b, start=None, end=None) -> float:
    """RMS difference of two (n, M) trajectories, both interpolated onto common times (the union
    of their times inside the overlap, or inside [start, end])."""
    t_a, t_b = np.asarray(t_a, float), np.asarray(t_b, float)
    lo = max(t_a[0], t_b[0]) if start is None else start
    hi = min(t_a[-1], t_b[-1]) if end is None else end
    times = np.union1d(t_a, t_b)
    times = times[(times >= lo - 1e-9) & (times <= hi + 1e-9)]
    xa = np.column_stack([np.interp(times, t_a, np.asarray(x_a)[:, j])
                          for j in range(np.shape(x_a)[1])])
    xb = np.column_stack([np.interp(times, t_b, np.asarray(x_b)[:, j])
                          for j in range(np.shape(x_b)[1])])
    return float(np.sqrt(np.mean((xa - xb) ** 2)))


def slope_loglog(x, y) -> float:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(x, y, 1)[0])


# --------------------------------------------------------------------------- writing results
def fmt(value, digits=3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not np.isfinite(v):
            return str(v)
        if v == 0:
            return "0"
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 1:
            return f"{v:.2f}"
        if abs(v) < 1e-3:
            return f"{v:.2e}"
        return f"{v:.{digits}g}"
    return str(value)


def md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(fmt(c) for c in row) + " |")
    return "\n".join(lines)


def target_line(name: str, value: float | None, op: str, threshold: float, unit: str = "") -> dict:
    met = None
    if value is not None and np.isfinite(value):
        met = bool(value >= threshold) if op == ">=" else bool(value <= threshold)
    return {"target": name, "value": value, "op": op, "threshold": threshold, "unit": unit,
            "met": met}


def targets_md(targets: list[dict]) -> str:
    rows = [[t["target"], fmt(t["value"]) + t["unit"], f"{t['op']} {t['threshold']}{t['unit']}",
             {True: "**met**", False: "**NOT met**", None: "not measured"}[t["met"]]]
            for t in targets]
    return md_table(["target", "measured", "required", "status"], rows)


def print_targets(targets: list[dict]) -> None:
    for t in targets:
        status = {True: "MET", False: "NOT MET", None: "not measured"}[t["met"]]
        print(f"  target {t['target']}: {fmt(t['value'])}{t['unit']} "
              f"(required {t['op']} {t['threshold']}{t['unit']}): {status}")


def write_results(stem: str, markdown: str, data: dict) -> tuple[Path, Path]:
    RESULTS.mkdir(parents=True, exist_ok=True)
    md_path, json_path = RESULTS / f"{stem}.md", RESULTS / f"{stem}.json"
    md_path.write_text(markdown.rstrip() + "\n", encoding="utf-8")
    json_path.write_text(json.dumps(data, indent=1, default=_json_default) + "\n",
                         encoding="utf-8")
    print(f"wrote {md_path} and {json_path}")
    return md_path, json_path


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    return str(obj)
