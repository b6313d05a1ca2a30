"""Batch throughput: the five gait2392_ultrasound strides solved by ``solve_many`` on a local
Dask cluster of 1 and of 2 workers; trials per minute and the speed-up.

    python bench/batch_throughput.py          # presets small and radau100, 1 and 2 workers
    python bench/batch_throughput.py --preset all_muscles --workers 1 2

Each stride: ankle and knee (ankle_angle_r, knee_angle_r), 0.4 s of stance (0.6-1.0 s after the
file's first sample), fiber-length bounds 0.2-1.8. Presets:

* ``small``: 7 muscles, trapezoidal, 40 mesh intervals (the test suite's setting; ~0.5 s solves,
  so the per-trial overhead shows);
* ``radau100``: 7 muscles, Radau (degree 3), 100 mesh intervals (~5 s solves);
* ``all_muscles``: the 23 muscles spanning the two joints, Radau, 50 intervals (~13 s solves).

The strides' IK files have no ``inDegrees`` header line although their angles are in degrees, so
the configurations say ``motion_in_degrees``. The OpenSim muscle geometry is cached in a
temporary folder (outside the project) and computed once before timing, so the timings are of
the batch (cluster start-up, shipping configurations, building and solving) and not of OpenSim.
The wall time of a run is from calling ``solve_many`` (which starts the cluster) to its return
(cluster closed). Writes ``bench/results/batch_throughput.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
RESULTS = BENCH / "results"
SHARED = Path(os.environ.get("MRS_SHARED", str(BENCH.parent.parent / "shared"))).resolve()
DATA = SHARED / "data" / "gait2392_ultrasound"
STRIDES = (1, 2, 3, 4, 5)
MUSCLES = [
    "med_gas_r",
    "lat_gas_r",
    "soleus_r",
    "tib_ant_r",
    "vas_lat_r",
    "bifemsh_r",
    "per_long_r",
]
PRESETS = {
    "small": {
        "muscles": MUSCLES,
        "settings": {"transcription": "trapezoidal", "mesh_intervals": 40},
    },
    "radau100": {"muscles": MUSCLES, "settings": {"transcription": "radau", "mesh_intervals": 100}},
    "all_muscles": {"muscles": None, "settings": {"transcription": "radau", "mesh_intervals": 50}},
}


def stride_motions() -> dict[int, tuple[Path, float]]:
    """The shared IK files: {stride: (path, first time)}."""
    from muscle_redundancy.io.storage import read_storage

    return {
        n: (DATA / f"trial_{n}_IK.mot", float(read_storage(DATA / f"trial_{n}_IK.mot").time_s[0]))
        for n in STRIDES
    }


def configs(preset: str, motions: dict, cache: Path) -> list[dict]:
    spec = PRESETS[preset]
    out = []
    for n, (motion, first) in motions.items():
        settings = {"fiber_length_bounds": {"lower": 0.2, "upper": 1.8}, **spec["settings"]}
        out.append(
            {
                "name": f"stride_{n}",
                "model": str(DATA / "model.osim"),
                "motion": str(motion),
                "moments": str(DATA / f"trial_{n}_ID.mot"),
                "cache_dir": str(cache),
                "motion_in_degrees": True,  # the files have no inDegrees line
                "coordinates": ["ankle_angle_r", "knee_angle_r"],
                "muscles": spec["muscles"],
                "window_s": [round(first + 0.6, 3), round(first + 1.0, 3)],
                "settings": settings,
            }
        )
    return out


def warm_cache(trials: list[dict]) -> float:
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import load_trial

    started = time.perf_counter()
    for cfg in trials:
        load_trial(TrialConfig.from_dict(cfg))
    return time.perf_counter() - started


def run(preset: str, workers: int, trials: list[dict], root: Path) -> dict:
    from muscle_redundancy.batch import solve_many

    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    summary = solve_many(
        trials,
        output_root=root / f"{preset}_{workers}w",
        workers=workers,
        force=True,
        progress=False,
    )
    wall = time.perf_counter() - started
    load_after = os.getloadavg()[0]
    rows = summary.rows
    busy = sum(r["wall_time_s"] or 0.0 for r in rows)
    return {
        "preset": preset,
        "workers": workers,
        "trials": len(rows),
        "converged": summary.n_converged,
        "failed": summary.n_failed,
        "wall_s": wall,
        "trials_per_minute": 60.0 * len(rows) / wall,
        "trial_wall_s_sum": busy,
        "trial_wall_s": {r["trial"]: r["wall_time_s"] for r in rows},
        "iterations": {r["trial"]: r["iterations"] for r in rows},
        "statuses": {r["trial"]: r["status"] for r in rows},
        "load_average_1min": [load_before, load_after],
    }


def best_runs(runs: list[dict]) -> list[dict]:
    """Per (preset, workers): the fastest repeat, with the speed-up over 1 worker's fastest."""
    best: dict = {}
    for r in runs:
        key = (r["preset"], r["workers"])
        if key not in best or r["wall_s"] < best[key]["wall_s"]:
            best[key] = dict(
                r, repeats=[x["wall_s"] for x in runs if (x["preset"], x["workers"]) == key]
            )
    out = list(best.values())
    for r in out:
        one = best.get((r["preset"], 1)) or min(
            (x for x in out if x["preset"] == r["preset"]), key=lambda x: x["workers"]
        )
        r["speed_up"] = one["wall_s"] / r["wall_s"]
    return out


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = [
        "# Batch throughput (solve_many on a local Dask cluster)",
        "",
        f"{result['date']}; {m['cpu_count']} CPUs, {m['platform']}, Python {m['python']}, "
        f"dask {m['dask']}. Five gait2392_ultrasound strides (ankle + knee, 0.4 s of stance); "
        "OpenSim muscle geometry cached before timing "
        f"({result['geometry_warmup_s']:.1f} s to compute it). Wall time includes starting and "
        f"closing the cluster; best of {result['repeat']} interleaved repeats. 1-minute load "
        f"average before the runs {result['load_average_start']:.1f} (other processes on the "
        "machine slow the runs down).",
        "",
        "| preset | workers | converged | wall (s), best | repeats (s) | trials/min | "
        "sum of trial walls (s) | load avg | speed-up |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["best"]:
        repeats = ", ".join(f"{w:.1f}" for w in r["repeats"])
        load = "-".join(f"{v:.1f}" for v in r["load_average_1min"])
        lines.append(
            f"| {r['preset']} | {r['workers']} | {r['converged']}/{r['trials']} | "
            f"{r['wall_s']:.1f} | {repeats} | {r['trials_per_minute']:.1f} | "
            f"{r['trial_wall_s_sum']:.1f} | {load} | {r['speed_up']:.2f} |"
        )
    lines += [
        "",
        "Speed-up: the best wall time with 1 worker divided by the best with N "
        "workers. Sum of trial walls: the time the workers spent in the trials (loading, "
        "building, solving, writing); near the wall time times the workers when they are "
        "busy all along.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--preset", nargs="+", default=["small", "radau100"], choices=sorted(PRESETS)
    )
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeat", type=int, default=2, help="interleaved repeats (best kept)")
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"shared data not found: {DATA} (set MRS_SHARED)", file=sys.stderr)
        return 2

    import dask

    with tempfile.TemporaryDirectory(prefix="mrs-bench-batch-") as tmp:
        tmp = Path(tmp)
        motions = stride_motions()
        cache = tmp / "cache"
        warm = warm_cache(configs(args.preset[0], motions, cache))
        load_start = os.getloadavg()[0]
        runs = []
        for preset in args.preset:
            trials = configs(preset, motions, cache)
            for repeat in range(args.repeat):
                for workers in args.workers:
                    r = run(preset, workers, trials, tmp / "results")
                    r["repeat"] = repeat
                    runs.append(r)
                    print(
                        f"{preset:12s} {workers} worker(s): {r['converged']}/{r['trials']} "
                        f"converged, wall {r['wall_s']:.1f} s, "
                        f"{r['trials_per_minute']:.1f} trials/min (load average "
                        f"{r['load_average_1min'][0]:.1f})",
                        flush=True,
                    )
    result = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "dask": dask.__version__,
        },
        "geometry_warmup_s": warm,
        "repeat": args.repeat,
        "load_average_start": load_start,
        "best": best_runs(runs),
        "runs": runs,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "batch_throughput.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "batch_throughput.md").write_text(markdown(result))
    print(markdown(result))
    print(f"written to {RESULTS / 'batch_throughput.md'} and .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
