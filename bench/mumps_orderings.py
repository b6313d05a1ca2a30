"""MUMPS pivot orders on the paper's complex case: MUMPS's own choice, METIS, and a nested
dissection in time given to MUMPS by this script.

    python bench/mumps_orderings.py                # trapezoidal 50-400, Radau 50-200, copies
    python bench/mumps_orderings.py --quick        # trapezoidal 100 and 200 only
    python bench/mumps_orderings.py --with-3d      # also the 3D walking legs (needs OpenSim)

Why: the time per IPOPT iteration grows faster than the mesh (``growth.py``) and most of it is
MUMPS's factorization, while the KKT system is a chain in time whose factorization can cost
linear time. Does a pivot order that follows the chain pay?

The order ("time-nested"): the KKT unknowns (variables, then constraint multipliers, as IPOPT
assembles them: no fixed variables, no inequalities here) each get a time position (a
variable its node; a constraint the mean position of its variables) and a muscle (or none:
reserves, moment rows). The time range is split in two at the cut with the smallest vertex
separator (the unknowns on one side that touch the other side: for these schemes, one node's
states or one interval's defect rows), recursively, down to leaves of at most ``--leaf``
time positions. A leaf is eliminated muscle by muscle (each muscle's unknowns in time order),
then its shared unknowns; each separator after the two halves it separates.

How it reaches MUMPS: IPOPT's MUMPS interface cannot pass a pivot order
(``mumps_pivot_order=1`` wants PERM_IN, which IPOPT never sets: MUMPS error -22). So this
script compiles a small C library (a benchmark tool, not part of the package) that defines
``dmumps_c``: when an order is armed for a matrix of that dimension it sets ICNTL(7) = 1 and
PERM_IN, then calls MUMPS's own ``dmumps_c`` from casadi's ``libcoinmumps``; it keeps MUMPS's
flop counts (RINFOG(1) estimated by the analysis, RINFOG(3) of the last factorization) and
the ordering MUMPS used (INFOG(7)). CasADi loads its IPOPT plugin with RTLD_DEEPBIND, which
would bind IPOPT to MUMPS's symbol directly; so the script loads the plugin first itself,
after the library, without RTLD_DEEPBIND. That changes how every symbol of the plugin binds
(one reason this stays a measurement, not a package feature).

Every solve: F3, the package's default settings (static-optimization hot start), fiber-length
bounds [0.2, 1.8]. The order does not change the problem: iterations and objectives should
match between orders up to round-off. Needs Linux (glibc), a C compiler and casadi's MUMPS header.
This process never imports opensim (``--with-3d`` runs the muscle analysis in a subprocess).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    COMPLEX_FIBER_BOUNDS,
    fmt,
    machine_info,
    machine_line,
    md_table,
    slope_loglog,
    write_results,
)

SHIM_SOURCE = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "dmumps_c.h"

typedef void (*mumps_entry)(DMUMPS_STRUC_C *);
static mumps_entry mumps_own = 0;
static char mumps_path[4096] = "";
static MUMPS_INT *armed = 0;
static int armed_n = 0;
/* 0 estimated flops, 1 ordering used, 2 n, 3 our order used, 4 INFO(1) of the analysis,
   5 flops of the last factorization, 6 factorizations */
static double counters[7];

void bench_set_mumps_library(const char *path) {
    strncpy(mumps_path, path, sizeof(mumps_path) - 1);
}
void bench_arm_order(int n, const int *positions) {
    free(armed); armed = 0; armed_n = 0;
    if (n > 0 && positions) {
        armed = malloc(sizeof(MUMPS_INT) * (size_t)n);
        for (int i = 0; i < n; ++i) armed[i] = positions[i];
        armed_n = n;
    }
}
void bench_reset(void) { memset(counters, 0, sizeof(counters)); }
const double *bench_counters(void) { return counters; }

void dmumps_c(DMUMPS_STRUC_C *id) {
    if (!mumps_own) {
        void *handle = dlopen(mumps_path, RTLD_LAZY | RTLD_NOLOAD);
        if (!handle) handle = dlopen(mumps_path, RTLD_LAZY);
        if (handle) mumps_own = (mumps_entry)dlsym(handle, "dmumps_c");
        if (!mumps_own) { fprintf(stderr, "no dmumps_c in %s\n", mumps_path); abort(); }
    }
    int job = id->job, analysis = (job == 1 || job == 4 || job == 6), ours = 0;
    if (analysis && armed && id->n == armed_n) { id->icntl[6] = 1; id->perm_in = armed; ours = 1; }
    mumps_own(id);
    if (analysis) {
        counters[0] = id->rinfog[0]; counters[1] = id->infog[6]; counters[2] = id->n;
        counters[3] = ours; counters[4] = id->infog[0];
    }
    if (job == 2 || job == 4 || job == 5 || job == 6) {
        counters[5] = id->rinfog[2]; counters[6] += 1;
    }
}
"""

ORDERINGS_USED = {0: "AMD", 1: "given", 2: "AMF", 3: "SCOTCH", 4: "PORD", 5: "METIS", 6: "QAMD"}


class Interposer:
    """The compiled ``dmumps_c`` in front of casadi's MUMPS (see the module docstring)."""

    def __init__(self) -> None:
        import casadi as ca

        from muscle_redundancy.transcription.compiled import c_compiler

        folder = Path(ca.__file__).parent
        header = folder / "include" / "coin-or" / "mumps" / "dmumps_c.h"
        plugin = sorted(folder.glob("libcasadi_nlpsol_ipopt.so*"))
        mumps = folder / "libcoinmumps.so.3"
        if not header.is_file() or not plugin or not mumps.is_file():
            raise RuntimeError(f"casadi's MUMPS header, IPOPT plugin or MUMPS library is not in "
                               f"{folder}")
        if any("libipopt" in line for line in open("/proc/self/maps")):
            raise RuntimeError("IPOPT is already loaded in this process: run this script alone")
        self._folder = tempfile.mkdtemp(prefix="mrs-bench-mumps-")
        source = Path(self._folder) / "interposer.c"
        source.write_text(SHIM_SOURCE)
        library = Path(self._folder) / "libinterposer.so"
        compiler = c_compiler()
        if compiler is None:
            raise RuntimeError("no C compiler found ($CC, cc or gcc)")
        subprocess.run([*compiler, "-O2", "-shared", "-fPIC", f"-I{header.parent}", str(source),
                        "-o", str(library), "-ldl"], check=True, capture_output=True)
        self.lib = ctypes.CDLL(str(library), mode=os.RTLD_GLOBAL | os.RTLD_NOW)
        self.lib.bench_set_mumps_library(str(mumps).encode())
        self.lib.bench_counters.restype = ctypes.POINTER(ctypes.c_double)
        self.lib.bench_arm_order.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_int)]
        ctypes.CDLL(str(plugin[0]), mode=os.RTLD_LAZY)  # before casadi loads it (deep-bound)

    def arm(self, positions: np.ndarray | None) -> None:
        if positions is None:
            self.lib.bench_arm_order(0, None)
        else:
            self._positions = np.ascontiguousarray(positions, dtype=np.int32)
            self.lib.bench_arm_order(len(self._positions),
                                     self._positions.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        self.lib.bench_reset()

    def counters(self) -> dict:
        c = self.lib.bench_counters()
        return {"estimated_flops": c[0], "ordering_used": ORDERINGS_USED.get(int(c[1]), c[1]),
                "kkt_dimension": int(c[2]), "given_order_used": bool(c[3]),
                "factorization_flops": c[5], "factorizations": int(c[6])}


def kkt_labels(nlp):
    """(time position, muscle or -1, Jacobian edges in KKT numbering) of every KKT unknown:
    the NLP's variables, then its constraints (the layout of ``transcription.nlp``)."""
    import casadi as ca

    grid, model = nlp.grid, nlp.model
    M = model.n_muscles
    nx = nlp.nlp["x"].shape[0]
    # each variable's index, in the NLP's layout (unpack returns floats)
    states, controls = (np.rint(v).astype(np.intp) for v in nlp.unpack(np.arange(nx)))
    position = np.empty(nx)
    muscle = np.empty(nx, dtype=int)
    rows_x, nodes = np.indices(states.shape)
    position[states] = nodes
    muscle[states] = rows_x % M
    rows_u, collocated = np.indices(controls.shape)
    position[controls] = grid.collocated[collocated]
    muscle[controls] = np.where(rows_u < M + model.n_extra, rows_u % M, -1)
    jacobian = ca.jacobian(nlp.nlp["g"], nlp.nlp["x"]).sparsity()
    rows, cols = (np.asarray(v) for v in jacobian.get_triplet())
    ng = jacobian.size1()
    g_position = (np.bincount(rows, weights=position[cols], minlength=ng)
                  / np.maximum(np.bincount(rows, minlength=ng), 1))
    low = np.full(ng, np.iinfo(int).max)
    high = np.full(ng, np.iinfo(int).min)
    np.minimum.at(low, rows, muscle[cols])
    np.maximum.at(high, rows, muscle[cols])
    g_muscle = np.where((low == high) & (low >= 0), low, -1)
    return np.r_[position, g_position], np.r_[muscle, g_muscle], (rows + nx, cols)


def time_nested_positions(position, muscle, edges, leaf: float) -> np.ndarray:
    """MUMPS's PERM_IN (1-based pivot position of every unknown) of the time-nested order."""
    n = len(position)
    a, b = edges
    pieces = []

    def leaf_order(index):
        return index[np.lexsort((index, position[index], muscle[index], muscle[index] < 0))]

    def split(index):
        low, high = position[index].min(), position[index].max()
        if high - low <= leaf or len(index) < 50:
            pieces.append(leaf_order(index))
            return
        inside = np.zeros(n, bool)
        inside[index] = True
        middle, best = 0.5 * (low + high), None
        for cut in np.unique(np.round(np.linspace(middle - 2, middle + 2, 17) * 2) / 2):
            left, right = inside & (position < cut), inside & (position >= cut)
            crossing = (left[a] & right[b]) | (right[a] & left[b])
            ends = np.r_[a[crossing], b[crossing]]
            on_left, on_right = np.unique(ends[left[ends]]), np.unique(ends[right[ends]])
            separator = on_left if len(on_left) <= len(on_right) else on_right
            if best is None or len(separator) < len(best[0]):
                best = (separator, cut)
        separator, cut = best
        in_separator = np.zeros(n, bool)
        in_separator[separator] = True
        rest = index[~in_separator[index]]
        for half in (rest[position[rest] < cut], rest[position[rest] >= cut]):
            if len(half):
                split(half)
        pieces.append(separator[np.lexsort((separator, position[separator],
                                            muscle[separator]))])

    split(np.arange(n))
    order = np.concatenate(pieces)
    if len(order) != n or len(np.unique(order)) != n:
        raise AssertionError("the time-nested order is not a permutation")
    positions = np.empty(n, dtype=np.int32)
    positions[order] = np.arange(1, n + 1)
    return positions


def run(interposer, trial, transcription, intervals, ordering, leaf, label, settings=None):
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.solving.solve import prepare

    options = {"print_timing_statistics": "yes"}
    if ordering == "metis":
        options["mumps_pivot_order"] = 5
    if settings is None:
        settings = Settings(formulation="F3", transcription=transcription,
                            mesh_intervals=intervals, fiber_length_bounds=COMPLEX_FIBER_BOUNDS)
    settings = settings.model_copy(update={"solver": settings.solver.model_copy(
        update={"options": options})})
    prepared = prepare(trial, settings)
    order_s = 0.0
    if ordering == "time-nested":
        started = time.perf_counter()
        positions = time_nested_positions(*kkt_labels(prepared.nlp), leaf=leaf)
        order_s = time.perf_counter() - started
        interposer.arm(positions)
    else:
        interposer.arm(None)
    solution = prepared.solve(raise_on_failure=False)
    counters = interposer.counters()
    linear = [line for line in solution.ipopt_log.splitlines()
              if line.startswith("PDSystemSolverTotal")]
    row = {
        "case": label, "transcription": transcription,
        "mesh_intervals": solution.info.get("mesh_intervals", intervals),
        "ordering": ordering, "converged": solution.converged,
        "iterations": solution.iterations, "objective": solution.objective,
        "ipopt_wall_s": solution.wall_time_s,
        "per_iteration_s": solution.wall_time_s / max(solution.iterations, 1),
        "linear_system_s": float(linear[0].split("wall:")[1].strip(" )")) if linear else None,
        "order_computation_s": order_s, **counters,
    }
    print(f"  {label:14s} {transcription:11s} {row['mesh_intervals']:4d} intervals "
          f"{ordering:11s} ({counters['ordering_used']}): {row['iterations']:3d} it, objective "
          f"{row['objective']:.8g}, IPOPT {row['ipopt_wall_s']:.2f} s "
          f"({1e3 * row['per_iteration_s']:.0f} ms/it, linear systems "
          f"{fmt(row['linear_system_s'])} s), factorization {counters['factorization_flops']:.3g}"
          f" flops", flush=True)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="trapezoidal 100 and 200 only")
    parser.add_argument("--leaf", type=float, default=10.0,
                        help="time positions per leaf of the time-nested order")
    parser.add_argument("--with-3d", action="store_true",
                        help="also the 3D walking legs, all compliant, Radau (OpenSim)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="runs of each case and order, alternating (the best is shown)")
    parser.add_argument("--tag", default="", help="suffix of the results files")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    interposer = Interposer()
    from growth import duplicated, load_complex_trial

    info = machine_info()
    trial, _ = load_complex_trial()
    sweeps = ([("trapezoidal", [100, 200])] if args.quick else
              [("trapezoidal", [50, 100, 200, 400]), ("radau", [50, 100, 200])])
    orderings = ["mumps", "time-nested"] if args.quick else ["mumps", "metis", "time-nested"]
    runs = []

    def measure(*case, settings=None):
        for _ in range(max(args.repeats, 1)):
            for ordering in orderings:
                trial_, transcription, intervals, label = case
                runs.append(run(interposer, trial_, transcription, intervals, ordering,
                                args.leaf, label, settings=settings))

    for transcription, sizes in sweeps:
        for intervals in sizes:
            measure(trial, transcription, intervals, "gait2392")
    if not args.quick:
        measure(duplicated(trial, 2), "trapezoidal", 100, "gait2392 x2")
    if args.with_3d:
        import vs_mocoinverse
        from _common import rajagopal_config

        from muscle_redundancy.io.config import TrialConfig
        from muscle_redundancy.problem.settings import Settings
        from muscle_redundancy.workflow import load_trial

        walking = load_trial(TrialConfig.from_dict(rajagopal_config()))
        settings = Settings(**vs_mocoinverse.our_settings("compliant", "radau"))
        parts = walking.independent_parts()
        for leg, part in zip(("3D right leg", "3D left leg"), parts, strict=True):
            measure(part, "radau", None, leg, settings=settings)

    best = {}
    for r in runs:  # the fastest run of each case and order, with every run's time beside it
        key = (r["case"], r["transcription"], r["mesh_intervals"], r["ordering"])
        times = best.get(key, {}).get("all_ipopt_wall_s", []) + [r["ipopt_wall_s"]]
        if key not in best or r["ipopt_wall_s"] < best[key]["ipopt_wall_s"]:
            best[key] = dict(r)
        best[key]["all_ipopt_wall_s"] = times
    rows = list(best.values())

    slopes = {}
    for transcription, _ in sweeps:
        for ordering in orderings:
            sweep = [r for r in rows if r["case"] == "gait2392" and r["ordering"] == ordering
                     and r["transcription"] == transcription]
            if len(sweep) >= 2:
                x = [r["mesh_intervals"] for r in sweep]
                slopes[f"{transcription}/{ordering}"] = {
                    "total": slope_loglog(x, [r["ipopt_wall_s"] for r in sweep]),
                    "per_iteration": slope_loglog(x, [r["per_iteration_s"] for r in sweep]),
                    "factorization_flops": slope_loglog(
                        x, [r["factorization_flops"] for r in sweep]),
                }
    header = ["case", "transcription", "intervals", "ordering", "MUMPS used", "converged",
              "iterations", "objective", "IPOPT s (best)", "IPOPT s (all)", "ms/iteration",
              "linear systems s", "factorization flops", "estimated flops"]
    table = md_table(header, [[r["case"], r["transcription"], r["mesh_intervals"], r["ordering"],
                               r["ordering_used"], r["converged"], r["iterations"],
                               f"{r['objective']:.8g}", r["ipopt_wall_s"],
                               ", ".join(f"{t:.2f}" for t in r["all_ipopt_wall_s"]),
                               1e3 * r["per_iteration_s"], r["linear_system_s"],
                               f"{r['factorization_flops']:.3g}", f"{r['estimated_flops']:.3g}"]
                              for r in rows])
    slope_table = md_table(["sweep", "slope of IPOPT time", "slope per iteration",
                            "slope of factorization flops"],
                           [[k, v["total"], v["per_iteration"], v["factorization_flops"]]
                            for k, v in slopes.items()])
    markdown = (f"# MUMPS pivot orders ({info['date']})\n\n{machine_line(info)}\n"
                f"Time-nested leaves: {args.leaf:g} time positions. F3, package defaults, "
                f"static-optimization hot start. {args.repeats} runs of each case and order, "
                f"alternating; the fastest is shown.\n\n{table}\n\n## Log-log slopes against mesh "
                f"intervals\n\n{slope_table}\n")
    print(markdown)
    write_results("mumps_orderings" + (f"_{args.tag}" if args.tag else ""), markdown,
                  {"machine": info, "leaf": args.leaf, "rows": rows, "runs": runs,
                   "slopes": slopes})
    return 0


if __name__ == "__main__":
    sys.exit(main())
