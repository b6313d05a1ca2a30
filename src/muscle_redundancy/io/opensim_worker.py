"""Muscle analysis inside an OpenSim process: muscle-tendon lengths and moment arms along a motion.

Run as ``python -m muscle_redundancy.io.opensim_worker --model M --motion Q --coordinate C ...
--output OUT.npz``. Or start it early as ``... opensim_worker --await-request --model M
[--function-based-paths F]``: it imports OpenSim and loads the model at once, then reads one
request from stdin, a JSON list of the arguments above, and runs it with the loaded model (see
``_await_request``; the caller reads its other inputs meanwhile). This module is deliberately
self-contained (stdlib, numpy, opensim only): the ``opensim`` and ``casadi`` wheels cannot live
in one process, and the rest of the package imports casadi. Importing ``muscle_redundancy.io``
does not import anything heavy, so ``-m`` is safe.

How a frame is posed
--------------------
For every frame, every *independent* model coordinate found in the motion is set with
``Coordinate.setValue(state, value, enforceConstraints=False)`` (degrees converted to radians for
rotational coordinates only, when the header says ``inDegrees=yes``). Coordinates absent from the
motion keep their default values; locked coordinates keep their locked value.

Kinematic constraints are then honoured. A coordinate that is the *dependent* coordinate of an
enforced ``CoordinateCouplerConstraint`` (e.g. the patella ``knee_angle_r_beta`` of the Rajagopal
model) never takes its value from the file: it is evaluated from the coupler function of its
independent coordinates (in dependency order, so chained couplers work). This is exactly what a
full ``Model.assemble(state)`` converges to (the assembler tracks only non-dependent coordinates
as goals, so with only couplers it reproduces the independent values and fixes the dependent
ones), but about 100 times cheaper (direct evaluation vs. ~12 ms per assembly on Rajagopal).
After realizing Position, the position-constraint errors (``State.getQErr``) are checked; if any
constraint is still violated (other constraint types, e.g. closed loops, or a coupler with a
scale factor), the worker falls back to ``Model.assemble(state)`` for that frame.

How moment arms are computed
----------------------------
The moment arm of a path about coordinate q is d = -dL/dq, the derivative taken along the
constraint manifold (a knee moment arm includes the patella motion that the knee drives). This is
what OpenSim's ``MomentArmSolver`` (used by ``Muscle.computeMomentArm`` and ``MuscleAnalysis``)
computes, one (muscle, coordinate) pair at a time, at ~0.4 ms per call (80 muscles x 10
coordinates x 1131 frames would take about 6 minutes). Instead, by the chain rule
dL/dt = (dL/dq) qdot: with all speeds zero except q's (speed 1) and the coupled dependent speeds
set from the coupler-function derivatives, one ``realize(Velocity)`` gives every path's
moment arm as minus its lengthening speed (``AbstractGeometryPath.getLengtheningSpeed``, exact for
wrapping paths, moving path points and function-based paths). The velocity-constraint errors
(``State.getUErr``) are checked; if the speed vector does not satisfy the constraints, the moment
arms for that coordinate are obtained by central finite differences of assembled lengths instead.
Only muscles that can span a coordinate are evaluated (spanning is detected numerically at a few
frames: a muscle whose lengthening speed is exactly zero for a unit speed of q at all probe frames
does not cross q's joint, and gets a zero moment arm).

Measured agreement with OpenSim's own ``Muscle.computeMomentArm`` (MomentArmSolver): about 1e-9 m
on gait10dof18musc, gait2392 and 78 of the 80 Rajagopal muscles. The exception is the Rajagopal
``gaslat_r/l`` (two wrap objects on different bodies), where the two OpenSim-internal methods
(path forces vs. path speeds) differ by up to 1.6 mm; there neither equals -dL/dq from finite
differences of the length (which is 2x smaller), because the sequential wrap solution is not a
stationary path. For multi-wrap adductors and gluteus maximus, too, finite differences of the
length differ from both by up to ~0.5 mm; this worker follows OpenSim's moment-arm definition.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time as _time

import numpy as np

WORKER_VERSION = "mrs-opensim-worker-3"

#: Position / velocity constraint error above which the fallbacks are used.
_CONSTRAINT_TOL = 1e-8
#: A lengthening speed below this (m/s per rad/s) at every probe frame means "does not span".
_SPAN_TOL = 1e-10


#: the worker's exit status when it refuses its inputs (a ``WorkerError``: the motion file, the
#: model's coordinates), as opposed to 1 for an OpenSim exception (not 2, which Python itself and
#: argparse use for a script or arguments they cannot take)
WORKER_INPUT_ERROR_STATUS = 3


class WorkerError(Exception):
    """An error with a message meant for the user (printed on stderr, exit status 2)."""


# --------------------------------------------------------------------------------------------
# Motion files
# --------------------------------------------------------------------------------------------


def read_motion(path: str) -> tuple[list[str], np.ndarray, bool]:
    """Read an OpenSim .mot/.sto file: (labels without time, data with time first, inDegrees).

    Handles version 1 and version 3 headers; ``inDegrees`` defaults to no when absent.
    """
    if not os.path.isfile(path):
        raise WorkerError(f"motion file not found: {path}")
    in_degrees = None  # not declared
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().splitlines()
    header_end = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower().startswith("indegrees"):
            in_degrees = means_yes(s.split("=", 1)[-1])
        if s.lower() == "endheader":
            header_end = i
            break
    if header_end is None:
        raise WorkerError(
            f"motion file {path} has no 'endheader' line; is it an OpenSim .mot/.sto?"
        )
    label_line = header_end + 1
    while label_line < len(lines) and not lines[label_line].strip():
        label_line += 1
    if label_line >= len(lines):
        raise WorkerError(f"motion file {path} has no column labels")
    labels = split_label_line(lines[label_line])
    rows = [ln for ln in lines[label_line + 1 :] if ln.strip()]
    try:
        data = np.array([[float(v) for v in ln.split()] for ln in rows], dtype=float)
    except ValueError as exc:
        raise WorkerError(f"motion file {path}: non-numeric data ({exc})") from exc
    if data.ndim != 2 or data.shape[0] == 0:
        raise WorkerError(f"motion file {path} has no data rows")
    if data.shape[1] != len(labels):
        raise WorkerError(
            f"motion file {path}: {len(labels)} column labels but {data.shape[1]} data columns"
        )
    if labels[0].lower() != "time":
        raise WorkerError(f"motion file {path}: first column is {labels[0]!r}, expected 'time'")
    return labels[1:], data, in_degrees


def split_label_line(line: str) -> list[str]:
    """The column labels of a storage file's label line, the one rule of this worker and of the
    package's reader (``storage.read_storage`` uses this function): a line with a tab is split
    at tabs, empty fields dropped (double tabs, a trailing tab), so a label may hold a space;
    a line without one is split at runs of spaces."""
    line = line.strip()
    if "\t" in line:
        return [label.strip() for label in line.split("\t") if label.strip()]
    return line.split()


def means_yes(text: str) -> bool:
    """A header flag's value (``inDegrees=yes``) read as true: yes, true or 1, any case."""
    return text.strip().lower() in ("yes", "true", "1")


def frames_in_window(times: np.ndarray, window: tuple[float, float] | None) -> np.ndarray:
    """Mask of the frames with t0 <= t <= t1, to 1e-9 relative (all frames for None)."""
    if window is None:
        return np.ones(len(times), dtype=bool)
    t0, t1 = window
    eps = 1e-9 * max(1.0, abs(t1))
    return (times >= t0 - eps) & (times <= t1 + eps)


def no_frames_in_window(motion_path, times: np.ndarray, window: tuple[float, float]) -> str:
    """The refusal of a time window that holds no frame of the motion."""
    return (
        f"no frames of {motion_path} (times {times[0]:g}..{times[-1]:g} s) lie in the time "
        f"window [{window[0]:g}, {window[1]:g}] s"
    )


#: a rotational coordinate of a motion read as radians that goes beyond this looks like degrees
ONE_TURN_RAD = 2 * math.pi


def largest_magnitude(values) -> float:
    """The largest |value| among the finite values (0 if there are none): a column's reach."""
    values = np.asarray(values, dtype=float)
    return float(np.max(np.abs(values[np.isfinite(values)]), initial=0.0))


def degrees_said_radians(motion_path, name: str, peak: float) -> str:
    """The refusal of a motion whose header says ``inDegrees=no`` while its rotational
    coordinate ``name`` reaches ``peak`` > 2 pi."""
    return (
        f"motion file {motion_path} says inDegrees=no (radians), but rotational coordinate "
        f"{name!r} reaches {peak:.1f}: that looks like degrees. Correct the file's header, or "
        "set motion_in_degrees = true in the configuration (false if these really are radians)"
    )


def degrees_without_declaration(motion_path, name: str, peak: float) -> str:
    """The refusal of a motion without an ``inDegrees`` line whose rotational coordinate
    ``name`` reaches ``peak`` > 2 pi (degrees read as radians give wrong lengths silently)."""
    return (
        f"motion file {motion_path} has no inDegrees line, and rotational coordinate "
        f"{name!r} reaches {peak:.1f}: that looks like degrees, not radians. Set "
        "motion_in_degrees = true (or false) in the configuration, or add 'inDegrees=yes' to "
        "the file's header"
    )


def coordinate_name_of_label(label: str) -> str | None:
    """Coordinate name for a column label: plain names, or full paths ending in ``/value``.

    Full-path columns of other state variables (``/speed``, muscle states, ...) give None.
    """
    if "/" not in label:
        return label
    parts = [p for p in label.split("/") if p]
    if len(parts) >= 2 and parts[-1] == "value":
        return parts[-2]
    return None


# --------------------------------------------------------------------------------------------
# The analysis
# --------------------------------------------------------------------------------------------


def _import_opensim():
    try:
        import opensim  # noqa: F401
    except Exception as exc:  # ImportError, or a broken shared library
        raise WorkerError(
            f"cannot import opensim in {sys.executable} ({exc}). Install it with "
            '`pip install "muscle-redundancy[opensim]"` (or `pip install opensim`), or set '
            "MRS_OPENSIM_PYTHON to a Python interpreter that has it."
        ) from exc
    import opensim as osim

    return osim


def _load_model(osim, model_path: str, function_based_paths: str | None):
    if not os.path.isfile(model_path):
        raise WorkerError(f"model file not found: {model_path}")
    # Geometry (.vtp) warnings and "updating model file" messages are noise here.
    osim.Logger.setLevelString("error")
    try:
        if function_based_paths:
            if not os.path.isfile(function_based_paths):
                raise WorkerError(f"function-based path file not found: {function_based_paths}")
            processor = osim.ModelProcessor(model_path)
            processor.append(osim.ModOpReplacePathsWithFunctionBasedPaths(function_based_paths))
            model = processor.process()
        else:
            model = osim.Model(model_path)
        state = model.initSystem()
    except WorkerError:
        raise
    except Exception as exc:
        raise WorkerError(f"OpenSim could not load model {model_path}: {exc}") from exc
    return model, state


def _coupler_order(osim, model):
    """Enforced coordinate couplers as (dependent, [independents], function), dependency-ordered."""
    couplers = []
    others = []
    cset = model.getConstraintSet()
    for i in range(cset.getSize()):
        con = cset.get(i)
        if not con.get_isEnforced():
            continue
        ccc = osim.CoordinateCouplerConstraint.safeDownCast(con)
        if ccc is None:
            others.append(con.getName())
            continue
        names = ccc.getIndependentCoordinateNames()
        indep = [names.get(k) for k in range(names.getSize())]
        couplers.append((ccc.getDependentCoordinateName(), indep, ccc.getFunction()))
    ordered, done = [], set()
    pending = list(couplers)
    dependents = {c[0] for c in couplers}
    while pending:
        progressed = False
        for c in list(pending):
            if all(x not in dependents or x in done for x in c[1]):
                ordered.append(c)
                done.add(c[0])
                pending.remove(c)
                progressed = True
        if not progressed:  # a cycle: leave it to the assembler
            ordered.extend(pending)
            break
    return ordered, others


def analyze(
    model_path: str,
    motion_path: str,
    coordinates: list[str],
    muscles: list[str] | None = None,
    function_based_paths: str | None = None,
    time_window: tuple[float, float] | None = None,
    stride: int = 1,
    in_degrees_override: bool | None = None,
    part: tuple[int, int] = (0, 1),
    preloaded: tuple | None = None,
) -> dict:
    """Lengths and moment arms for every (selected) frame; returns arrays for ``np.savez``.

    Selected: the frames inside ``time_window``, every ``stride``-th of them and the last.
    ``part = (i, n)``: only the i-th of n contiguous chunks of the selected frames (spanning is
    still probed on the whole selection, so the n parts put together equal one whole run).
    ``preloaded``: (osim, model, state, load seconds) of ``model_path`` and
    ``function_based_paths``, loaded before (``--await-request``); used once.
    """
    if preloaded is None:
        osim = _import_opensim()
        t_start = _time.perf_counter()
        model, state = _load_model(osim, model_path, function_based_paths)
        load_seconds = _time.perf_counter() - t_start
    else:
        osim, model, state, load_seconds = preloaded
    t_loaded = _time.perf_counter()

    cset = model.getCoordinateSet()
    model_coords = {cset.get(i).getName(): cset.get(i) for i in range(cset.getSize())}
    couplers, other_constraints = _coupler_order(osim, model)
    dependent_names = {c[0] for c in couplers}

    # ---- chosen coordinates
    if not coordinates:
        raise WorkerError("no coordinates chosen")
    for name in coordinates:
        if name not in model_coords:
            raise WorkerError(
                f"coordinate {name!r} is not in model {model_path}; the model has: "
                + ", ".join(model_coords)
            )
        if name in dependent_names:
            raise WorkerError(
                f"coordinate {name!r} of model {model_path} is the dependent coordinate of a "
                "coordinate coupler constraint; choose its independent coordinate instead"
            )
        if model_coords[name].getDefaultLocked():
            raise WorkerError(f"coordinate {name!r} is locked in model {model_path}")

    # ---- muscles
    mset = model.getMuscles()
    all_muscles = {mset.get(i).getName(): mset.get(i) for i in range(mset.getSize())}
    if muscles is None:
        muscles = [n for n, m in all_muscles.items() if m.get_appliesForce()]
    else:
        unknown = [n for n in muscles if n not in all_muscles]
        if unknown:
            raise WorkerError(
                f"muscle(s) {unknown} not in model {model_path}; the model has: "
                + ", ".join(all_muscles)
            )
    if not muscles:
        raise WorkerError(f"model {model_path} has no enabled muscles")
    paths = [all_muscles[n].getPath() for n in muscles]

    # ---- motion
    labels, data, declared_degrees = read_motion(motion_path)
    in_degrees = in_degrees_override if in_degrees_override is not None else bool(declared_degrees)
    times = data[:, 0]
    keep = np.ones(len(times), dtype=bool)
    keep[1:] = np.diff(times) > 0  # drop repeated time stamps (keep the first)
    if not np.all(np.diff(times[keep]) > 0):
        raise WorkerError(f"motion file {motion_path}: time column is not increasing")
    if time_window is not None:
        keep &= frames_in_window(times, time_window)
        if not keep.any():
            raise WorkerError(no_frames_in_window(motion_path, times, time_window))
    selected = np.flatnonzero(keep)
    if not len(selected):
        raise WorkerError(f"motion file {motion_path} has no frames")
    idx = selected[:: max(1, int(stride))]
    if idx[-1] != selected[-1]:
        idx = np.r_[idx, selected[-1]]  # the last frame always: no extrapolation at the end
    data = data[idx]
    times = data[:, 0]

    column_of: dict[str, int] = {}
    ignored = []
    for j, lab in enumerate(labels):
        cname = coordinate_name_of_label(lab)
        if cname is None or cname not in model_coords:
            ignored.append(lab)
        elif cname not in column_of:
            column_of[cname] = j + 1
    for name in coordinates:
        if name not in column_of:
            raise WorkerError(
                f"chosen coordinate {name!r} is not a column of motion file {motion_path}"
            )

    rotational = osim.Coordinate.Rotational
    set_list = []  # (coordinate, column, scale)
    defaulted = []
    for name, coord in model_coords.items():
        if name in dependent_names:
            continue
        if name not in column_of:
            defaulted.append(name)
            continue
        if coord.getDefaultLocked():
            defaulted.append(name)
            continue
        is_rotation = coord.getMotionType() == rotational
        if is_rotation and declared_degrees is None and in_degrees_override is None:
            peak = largest_magnitude(data[:, column_of[name]])
            if peak > ONE_TURN_RAD:
                raise WorkerError(degrees_without_declaration(motion_path, name, peak))
        scale = math.pi / 180.0 if (in_degrees and is_rotation) else 1.0
        set_list.append((coord, column_of[name], scale))
    values = np.array([data[:, col] * scale for (_, col, scale) in set_list], dtype=float).reshape(
        len(set_list), len(times)
    )

    coupler_items = [
        (model_coords[dep], [model_coords[x] for x in indep], fn, osim.Vector(len(indep), 0.0))
        for dep, indep, fn in couplers
    ]
    n_q, n_u = state.getNQ(), state.getNU()
    zero_u = osim.Vector(n_u, 0.0)

    def pose(k: int) -> bool:
        """Pose frame k; returns True if the assembler had to be used."""
        for i, (coord, _, _) in enumerate(set_list):
            coord.setValue(state, float(values[i, k]), False)
        for dep, indep, fn, x in coupler_items:
            for a, c in enumerate(indep):
                x.set(a, c.getValue(state))
            dep.setValue(state, fn.calcValue(x), False)
        model.realizePosition(state)
        if state.getNQErr() and _max_abs(state.getQErr()) > _CONSTRAINT_TOL:
            model.assemble(state)
            model.realizePosition(state)
            return True
        return False

    chosen = [model_coords[n] for n in coordinates]
    # dependent speed = sum_i df/dx_i * u_i for the couplers; derivative component vectors
    deriv_components = []
    for _, indep, _, _ in coupler_items:
        comps = []
        for a in range(len(indep)):
            v = osim.StdVectorInt()
            v.push_back(a)
            comps.append(v)
        deriv_components.append(comps)

    def set_unit_speed(coord) -> bool:
        """Speeds: q's = 1, couplers' dependents consistent, others 0. True if constraints hold."""
        state.setU(zero_u)
        coord.setSpeedValue(state, 1.0)
        for (dep, indep, fn, x), comps in zip(coupler_items, deriv_components, strict=True):
            for a, c in enumerate(indep):
                x.set(a, c.getValue(state))
            qd = 0.0
            for a, c in enumerate(indep):
                u = c.getSpeedValue(state)
                if u != 0.0:
                    qd += fn.calcDerivative(comps[a], x) * u
            dep.setSpeedValue(state, qd)
        model.realizeVelocity(state)
        return not (state.getNUErr() and _max_abs(state.getUErr()) > _CONSTRAINT_TOL)

    n_t, n_m, n_c = len(times), len(muscles), len(chosen)
    lengths = np.empty((n_t, n_m))
    moment_arms = np.zeros((n_t, n_m, n_c))
    n_assembled = 0
    n_fd = 0

    def fd_moment_arms(k: int, c: int, which: list[int]) -> np.ndarray:
        """Central finite differences of assembled lengths (fallback)."""
        coord = chosen[c]
        q0 = coord.getValue(state)
        h = 1e-6
        out = []
        for sign in (1.0, -1.0):
            pose(k)
            coord.setValue(state, q0 + sign * h, False)
            for dep, indep, fn, x in coupler_items:
                for a, cc in enumerate(indep):
                    x.set(a, cc.getValue(state))
                dep.setValue(state, fn.calcValue(x), False)
            model.realizePosition(state)
            model.assemble(state)
            model.realizePosition(state)
            out.append(np.array([paths[i].getLength(state) for i in which]))
        pose(k)
        return -(out[0] - out[1]) / (2 * h)

    # ---- which muscles can span which coordinate (probe a few frames)
    probe = sorted({0, n_t // 2, n_t - 1})
    spans = np.zeros((n_m, n_c), dtype=bool)
    everyone = list(range(n_m))
    for k in probe:
        pose(k)
        for c, coord in enumerate(chosen):
            if set_unit_speed(coord):
                v = np.array([paths[i].getLengtheningSpeed(state) for i in everyone])
            else:
                v = fd_moment_arms(k, c, everyone)
            spans[:, c] |= np.abs(v) > _SPAN_TOL
    spanning = [list(np.flatnonzero(spans[:, c])) for c in range(n_c)]

    # ---- all frames (of this part)
    index, count = part
    first, stop = n_t * index // count, n_t * (index + 1) // count
    for k in range(first, stop):
        if pose(k):
            n_assembled += 1
        lengths[k] = [p.getLength(state) for p in paths]
        for c, coord in enumerate(chosen):
            which = spanning[c]
            if not which:
                continue
            if set_unit_speed(coord):
                moment_arms[k, which, c] = [-paths[i].getLengtheningSpeed(state) for i in which]
            else:
                n_fd += 1
                moment_arms[k, which, c] = fd_moment_arms(k, c, which)
    t_done = _time.perf_counter()

    return {
        "time": times[first:stop],
        "lengths": lengths[first:stop],
        "moment_arms": moment_arms[first:stop],
        "muscle_names": np.array(muscles, dtype=str),
        "coordinate_names": np.array(coordinates, dtype=str),
        "spans": spans,
        "defaulted_coordinates": np.array(defaulted, dtype=str),
        "ignored_columns": np.array(ignored, dtype=str),
        "other_constraints": np.array(other_constraints, dtype=str),
        "in_degrees": np.array(bool(in_degrees)),
        "n_assembled_frames": np.array(n_assembled),
        "n_finite_difference": np.array(n_fd),
        "worker_version": np.array(WORKER_VERSION),
        "opensim_version": np.array(str(getattr(osim, "__version__", "?"))),
        "load_seconds": np.array(load_seconds),
        "analysis_seconds": np.array(t_done - t_loaded),
        "n_q": np.array(n_q),
    }


def _max_abs(vec) -> float:
    return max((abs(vec.get(i)) for i in range(vec.size())), default=0.0)


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m muscle_redundancy.io.opensim_worker",
        description="Muscle-tendon lengths and moment arms along a motion (runs OpenSim).",
    )
    p.add_argument("--model", required=True, help=".osim model file")
    p.add_argument("--motion", required=True, help=".mot/.sto coordinates file")
    p.add_argument(
        "--coordinate", action="append", required=True, help="chosen coordinate (repeat)"
    )
    p.add_argument("--muscle", action="append", help="muscle (repeat; default: all enabled)")
    p.add_argument("--function-based-paths", help="FunctionBasedPathSet .xml")
    p.add_argument("--t0", type=float, help="window start (s)")
    p.add_argument("--t1", type=float, help="window end (s)")
    p.add_argument("--stride", type=int, default=1, help="use every n-th frame (and the last)")
    p.add_argument(
        "--in-degrees", choices=["yes", "no"], help="override the motion header's inDegrees"
    )
    p.add_argument(
        "--part", default="1/1", help="I/N: only the I-th of N contiguous chunks of the frames"
    )
    p.add_argument("--output", required=True, help="output .npz")
    return p


def _await_request(argv: list[str]) -> int:
    """``--await-request --model M [--function-based-paths F]``: import OpenSim and load M now,
    then read one line from stdin, a JSON list of this worker's arguments (as without
    ``--await-request``), and run that request, with the loaded model when it names the same
    model and function-based paths. End of input before a request (the caller no longer needs
    the worker, or is gone): exit 0 as soon as the model is loaded (the caller usually kills it
    sooner). A failed import or load is reported for the request, as a worker started with the
    request would report it."""
    early = argparse.ArgumentParser(prog="opensim_worker --await-request")
    early.add_argument("--model", required=True)
    early.add_argument("--function-based-paths")
    ahead = early.parse_args(argv)
    loaded, load_error = None, None
    try:
        osim = _import_opensim()
        started = _time.perf_counter()
        model, state = _load_model(osim, ahead.model, ahead.function_based_paths)
        loaded = (osim, model, state, _time.perf_counter() - started)
    except Exception as exc:  # reported with the request (the same model fails the same way)
        load_error = exc
    line = sys.stdin.readline()
    if not line.strip():
        return 0
    try:
        request = json.loads(line)
        if not isinstance(request, list) or not all(isinstance(a, str) for a in request):
            raise ValueError("not a list of strings")
    except ValueError as exc:
        print(f"muscle analysis failed: bad request on stdin ({exc})", file=sys.stderr)
        return 2
    args = _parser().parse_args(request)
    if (args.model, args.function_based_paths) != (ahead.model, ahead.function_based_paths):
        return _run(args)  # another model than the one loaded: load it as usual
    return _run(args, loaded, load_error)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--await-request"]:
        return _await_request(argv[1:])
    return _run(_parser().parse_args(argv))


def _run(args: argparse.Namespace, preloaded=None, load_error: Exception | None = None) -> int:
    window = None
    if args.t0 is not None or args.t1 is not None:
        window = (
            args.t0 if args.t0 is not None else -math.inf,
            args.t1 if args.t1 is not None else math.inf,
        )
    try:
        index, count = (int(v) for v in args.part.split("/"))
        if not 1 <= index <= count:
            raise ValueError
    except ValueError:
        print(f"muscle analysis failed: --part {args.part!r} is not I/N", file=sys.stderr)
        return 2
    try:
        if load_error is not None:
            raise load_error
        result = analyze(
            args.model,
            args.motion,
            args.coordinate,
            args.muscle,
            args.function_based_paths,
            window,
            args.stride,
            None if args.in_degrees is None else args.in_degrees == "yes",
            (index - 1, count),
            preloaded,
        )
        tmp = args.output + ".part.npz"
        np.savez(tmp, **result)
        os.replace(tmp, args.output)
    except WorkerError as exc:
        print(f"muscle analysis failed: {exc}", file=sys.stderr)
        return WORKER_INPUT_ERROR_STATUS
    except Exception as exc:  # an OpenSim exception or a bug: say what happened
        print(f"muscle analysis failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
