"""Muscle analysis from OpenSim files: lMT and moment arms along a motion, as a MuscleGeometry.

OpenSim runs in a separate process because the ``opensim`` and ``casadi`` wheels cannot be
imported into one process; nothing here imports opensim. The worker script
(``muscle_redundancy/io/opensim_worker.py``, also runnable as ``python -m
muscle_redundancy.io.opensim_worker``) is started by its file path, so it imports none of the
package's ``__init__`` modules (which may import casadi) and works with an interpreter that does
not have this package installed. The interpreter is ``$MRS_OPENSIM_PYTHON`` if set, else
``sys.executable``.

Results are cached on disk (``$MRS_CACHE_DIR``, else ``~/.cache/muscle-redundancy/muscle-analysis``,
or the ``cache_dir`` argument), keyed by a sha256 of the *contents* of the model, motion and
function-based-path files plus the coordinate list, muscle list, time window, stride and the
worker version, so editing a file invalidates the entry while moving it does not.

A worker can be started before the request is known (``PrestartedWorker``): importing OpenSim
and loading a model take about 0.6 s, which then pass while the caller reads its other inputs.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import weakref
from pathlib import Path

import numpy as np

from muscle_redundancy.io.opensim_worker import WORKER_INPUT_ERROR_STATUS
from muscle_redundancy.io.osim_model import (
    OPENSIM4_VERSION,
    OsimModelError,
    document_version,
    opensim3_model_inlined,
)
from muscle_redundancy.io.temporary_files import create_temporary_file
from muscle_redundancy.parallelism import available_cpus, in_daemonic_process
from muscle_redundancy.problem.muscle_geometry import MuscleGeometry

#: Bump when the worker's numbers change; part of the cache key.
#: (Kept equal to ``opensim_worker.WORKER_VERSION``; not imported to keep this module light.)
WORKER_VERSION = "mrs-opensim-worker-3"

_INSTALL_HINT = (
    'install it with `pip install "muscle-redundancy[opensim]"` (or `pip install opensim`), '
    "or set MRS_OPENSIM_PYTHON to a Python interpreter that has opensim"
)


class MuscleAnalysisError(RuntimeError):
    """The muscle analysis failed; the message includes the worker's stderr. ``input_error``:
    the worker refused the inputs themselves (a motion file, the model's coordinates: its exit
    status 2), rather than OpenSim failing on them."""

    def __init__(self, message: str, input_error: bool = False) -> None:
        super().__init__(message)
        self.input_error = input_error

    def __reduce__(self):
        return (type(self), (str(self), self.input_error))


def opensim_python() -> str:
    """The Python interpreter that runs the OpenSim worker."""
    return os.environ.get("MRS_OPENSIM_PYTHON") or sys.executable


@functools.lru_cache(maxsize=8)
def _opensim_available(python: str) -> bool:
    try:
        proc = subprocess.run(
            [python, "-c", "import opensim"],
            capture_output=True,
            timeout=120,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0


def opensim_available() -> bool:
    """Whether ``import opensim`` works in the worker interpreter (checked in a subprocess)."""
    return _opensim_available(opensim_python())


def default_cache_dir() -> Path:
    env = os.environ.get("MRS_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "muscle-redundancy" / "muscle-analysis"


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: an object an .osim model reads from a file of its own (``<ForceSet file="forces.xml"/>``,
#: either quote)
_INCLUDED_FILE = re.compile(rb"""<[A-Za-z_][\w.:-]*\s[^>]*?\bfile\s*=\s*(?:"([^"]+)"|'([^']+)')""")


def included_files(model: Path) -> dict[str, Path]:
    """The files that ``model`` reads objects from (``file="..."`` attributes, relative to its
    folder as OpenSim reads them, those of the included files too) and that exist, by the
    name the model or an included file gives: their contents are the model's too."""
    found: dict[str, Path] = {}
    pending = [model]
    while pending:
        with open(pending.pop(), "rb") as f:
            text = f.read()
        for match in _INCLUDED_FILE.finditer(text):
            name = os.fsdecode(match.group(1) or match.group(2)).strip()
            path = model.parent / name
            if name and name not in found and path.is_file():
                found[name] = path
                pending.append(path)
    return found


def opensim_gets_inlined_copy(model: Path, included: dict | None = None) -> bool:
    """Whether the muscle analysis hands OpenSim an inlined copy of ``model`` instead of the file
    (an older model than OpenSim 4's format that reads objects from other files; see
    ``_model_for_opensim``). ``included``: its ``included_files`` when known."""
    if not (included_files(model) if included is None else included):
        return False
    version = document_version(model)
    return version is not None and version < OPENSIM4_VERSION


def _model_for_opensim(model: Path, folder: Path) -> Path:
    """The model file to hand OpenSim: ``model`` itself, or for an OpenSim 3 model that reads
    objects from files of its own, a copy of it in ``folder`` with those objects inlined
    (OpenSim 4's update of such a model drops them; see ``osim_model.opensim3_model_inlined``).
    The user's files are left as they are. A missing, malformed or mixed-version included file
    raises MuscleAnalysisError (an input error)."""
    try:
        inlined = opensim3_model_inlined(model)
    except OsimModelError as error:
        raise MuscleAnalysisError(str(error), input_error=True) from None
    if inlined is None:
        return model
    copy = folder / model.name
    copy.write_bytes(inlined)
    return copy


def _inlined_note(model: Path, opensim_model: Path | None) -> str:
    """What OpenSim read instead of ``model``, for a failure's message; empty if the model."""
    if opensim_model is None or opensim_model == model:
        return ""
    try:
        names = ", ".join(included_files(model))
    except OSError:  # gone meanwhile: the failure is still the worker's
        names = "named in it"
    return (
        f"\n(OpenSim read a copy of this OpenSim 3 model with the objects it reads from other "
        f"files ({names}) inlined, since OpenSim 4 drops those of an OpenSim 3 model.)"
    )


def _cache_key(
    model: Path,
    motion: Path,
    fbp: Path | None,
    coordinates: list[str],
    muscles: list[str] | None,
    window: tuple[float, float] | None,
    stride: int,
    in_degrees: bool | None = None,
) -> str:
    payload = {
        "worker": WORKER_VERSION,
        "model": _file_digest(model),
        "motion": _file_digest(motion),
        "function_based_paths": _file_digest(fbp) if fbp is not None else None,
        "coordinates": coordinates,
        "muscles": muscles,
        "window": [repr(float(w)) for w in window] if window is not None else None,
        "stride": stride,
        **({"in_degrees": in_degrees} if in_degrees is not None else {}),
    }
    included = included_files(model)
    if included:  # a model without any keeps the key it had
        payload["model_includes"] = {name: _file_digest(p) for name, p in included.items()}
        if opensim_gets_inlined_copy(model, included):
            # OpenSim gets it inlined now, not with its includes dropped
            payload["opensim3_inlined"] = True
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


WORKER_SCRIPT = Path(__file__).resolve().with_name("opensim_worker.py")


def _geometry_from_npz(path: Path) -> MuscleGeometry:
    with np.load(path, allow_pickle=False) as d:
        return MuscleGeometry(
            time_s=np.asarray(d["time"], dtype=float),
            muscle_names=tuple(str(x) for x in d["muscle_names"]),
            coordinate_names=tuple(str(x) for x in d["coordinate_names"]),
            lengths_m=np.asarray(d["lengths"], dtype=float),
            moment_arms_m=np.asarray(d["moment_arms"], dtype=float),
        )


def _worker_command(
    model: Path,
    motion: Path,
    fbp: Path | None,
    coordinates: list[str],
    muscles: list[str] | None,
    window: tuple[float, float] | None,
    stride: int,
    in_degrees: bool | None,
) -> list[str]:
    """The OpenSim worker's command line, without its ``--output`` and ``--part``."""
    cmd = [opensim_python(), str(WORKER_SCRIPT), "--model", str(model), "--motion", str(motion)]
    for c in coordinates:
        cmd += ["--coordinate", c]
    for m in muscles or []:
        cmd += ["--muscle", m]
    if fbp is not None:
        cmd += ["--function-based-paths", str(fbp)]
    if window is not None:
        cmd += [f"--t0={window[0]!r}", f"--t1={window[1]!r}"]
    if stride != 1:
        cmd += ["--stride", str(stride)]
    if in_degrees is not None:
        cmd += ["--in-degrees", "yes" if in_degrees else "no"]
    return cmd


class PrestartedWorker:
    """An OpenSim worker started before its request is known: it imports opensim and loads the
    model while the caller reads its other inputs (about 0.6 s for the Rajagopal model with
    function-based paths), then waits for its request on stdin.

    Hand it to ``start_muscle_analysis(prestarted=...)``: the first worker of the analysis is
    then this one when the model and function-based paths are the same; otherwise (another
    model, a cached result, an error) it is stopped. ``discard()`` stops it too, and so does
    dropping it. A worker that cannot start (no interpreter) is not an error here: the analysis
    then starts its own worker and reports the problem.
    """

    def __init__(self, model_path, function_based_paths=None) -> None:
        self.model = Path(model_path).expanduser().resolve()
        self.function_based_paths = (
            Path(function_based_paths).expanduser().resolve() if function_based_paths else None
        )
        command = [
            opensim_python(),
            str(WORKER_SCRIPT),
            "--await-request",
            "--model",
            str(self.model),
        ]
        if self.function_based_paths is not None:
            command += ["--function-based-paths", str(self.function_based_paths)]
        try:
            self._process: subprocess.Popen | None = subprocess.Popen(
                command,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        except OSError:
            self._process = None
        running = [(self._process, None)] if self._process is not None else []
        self._finalizer = weakref.finalize(self, _stop, running)

    @property
    def waiting(self) -> bool:
        """Whether the worker is still there for a request (not taken, stopped or exited)."""
        return self._process is not None and self._process.poll() is None

    def take(self, model: Path, function_based_paths: Path | None, arguments: list[str]):
        """The worker process with ``arguments`` (its command line after the script) sent as its
        request, or None (and the worker stopped) if it loaded another model or is gone. This
        object still stops the process until ``release()``: call it once the process is in the
        caller's own list of workers to stop."""
        process, self._process = self._process, None
        if process is None:
            return None
        if (model, function_based_paths) == (self.model, self.function_based_paths):
            try:
                process.stdin.write(json.dumps(arguments) + "\n")
                process.stdin.flush()
            except (OSError, ValueError):  # it exited (e.g. killed): start another
                pass
            else:
                return process
        self._finalizer()
        return None

    def release(self) -> None:
        """Hand the taken process over: this object no longer stops it."""
        self._finalizer.detach()

    def discard(self) -> None:
        """Stop the worker if it was not taken (nothing happens otherwise)."""
        self._process = None
        self._finalizer()


def _start_workers(
    command: list[str],
    output: Path,
    processes: int,
    prestarted: PrestartedWorker | None = None,
    model_and_paths: tuple[Path, Path | None] | None = None,
) -> list[tuple[subprocess.Popen, Path]]:
    """Start the OpenSim worker ``command``; with ``processes`` > 1, that many at once, each on
    a contiguous chunk of the frames (joined into ``output`` by ``_finish_workers``). The first
    is ``prestarted`` when that worker loaded the command's model and function-based paths
    (``model_and_paths``; see ``PrestartedWorker.take``)."""
    outputs = (
        [output]
        if processes <= 1
        else [output.with_name(f"{output.stem}.part{i}.npz") for i in range(processes)]
    )
    running = []
    try:
        for i, out in enumerate(outputs):
            cmd = [*command, "--output", str(out)]
            if len(outputs) > 1:
                cmd += ["--part", f"{i + 1}/{len(outputs)}"]
            proc = None
            if i == 0 and prestarted is not None and model_and_paths is not None:
                proc = prestarted.take(*model_and_paths, cmd[2:])
            if proc is not None:
                running.append((proc, out))
                prestarted.release()  # stopped with the others from now on
                continue
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            running.append((proc, out))
    except OSError as exc:
        _stop(running)
        raise MuscleAnalysisError(
            f"cannot start the OpenSim worker with Python {opensim_python()!r} ({exc}); "
            f"{_INSTALL_HINT}"
        ) from exc
    except BaseException:  # e.g. KeyboardInterrupt between two starts
        _stop(running)
        raise
    return running


def _stop(running: list[tuple[subprocess.Popen, Path]]) -> None:
    """Kill the workers still running and reap them (finished ones are left as they are)."""
    for proc, _ in running:
        if proc.returncode is None:
            proc.kill()
            with contextlib.suppress(OSError, ValueError):
                proc.communicate()


def _finish_workers(
    running: list[tuple[subprocess.Popen, Path]],
    output: Path,
    model: Path,
    motion: Path,
    opensim_model: Path | None = None,
) -> None:
    """Wait for the workers, raise with their stderr if one failed, join the chunks
    (``opensim_model``: the file OpenSim read, when not ``model``: see ``_model_for_opensim``)."""
    python = opensim_python()
    finished = [(proc, *proc.communicate()) for proc, _ in running]
    for proc, stdout, stderr in finished:
        if proc.returncode == 0:
            continue
        stderr = stderr.strip()
        if "cannot import opensim" in stderr or "No module named 'opensim'" in stderr:
            raise MuscleAnalysisError(
                f"opensim is not importable in {python}: {_INSTALL_HINT}.\nworker stderr:\n{stderr}"
            )
        lacking = re.search(r"No module named '([^']+)'", stderr)
        if lacking:  # the worker needs NumPy beside opensim
            raise MuscleAnalysisError(
                f"the OpenSim worker's Python {python} has no module {lacking.group(1)!r}, which "
                f"it needs beside opensim: install it there (`{python} -m pip install "
                f"{lacking.group(1).split('.')[0]}`), or set MRS_OPENSIM_PYTHON to a Python that "
                "has opensim and numpy (`pip install opensim` brings numpy)"
            )
        raise MuscleAnalysisError(
            f"muscle analysis of {motion} with model {model} failed "
            f"(worker exit status {proc.returncode}):\n{stderr or stdout.strip()}"
            f"{_inlined_note(model, opensim_model)}",
            input_error=(proc.returncode == WORKER_INPUT_ERROR_STATUS
                         and stderr.startswith("muscle analysis failed:")),
        )
    outputs = [out for _, out in running]
    for out in outputs:
        if not out.is_file():
            raise MuscleAnalysisError(f"the OpenSim worker wrote no result file {out}")
    if len(outputs) > 1:
        _join_parts(outputs, output)


_PER_FRAME = ("time", "lengths", "moment_arms")
_COUNTS = ("n_assembled_frames", "n_finite_difference")


def _join_parts(parts: list[Path], output: Path) -> None:
    """One result file from the workers' chunks (frames in order; counts added up)."""
    loaded = []
    for part in parts:
        with np.load(part, allow_pickle=False) as d:
            loaded.append({key: d[key] for key in d.files})
    joined = dict(loaded[0])
    for key in _PER_FRAME:
        joined[key] = np.concatenate([d[key] for d in loaded], axis=0)
    for key in _COUNTS:
        if key in joined:
            joined[key] = np.array(sum(int(d[key]) for d in loaded))
    np.savez(output, **joined)


def analysis_processes() -> int:
    """Workers to run at once for one muscle analysis: one per available CPU (at most 4; one
    inside a daemonic process such as a Dask worker, where the CPUs already run trials)."""
    if in_daemonic_process():
        return 1
    return max(1, min(4, available_cpus()))


def start_muscle_analysis(
    model_path,
    motion_path,
    coordinates,
    muscles=None,
    function_based_paths=None,
    time_window_s=None,
    cache_dir=None,
    *,
    stride: int = 1,
    use_cache: bool = True,
    motion_in_degrees: bool | None = None,
    processes: int | str = "auto",
    prestarted: PrestartedWorker | None = None,
) -> PendingMuscleAnalysis:
    """Start the muscle analysis of ``compute_muscle_geometry`` and return at once (the OpenSim
    workers run meanwhile); ``.result()`` waits for the geometry. A cached result is ready
    immediately. Checks the arguments and raises as ``compute_muscle_geometry`` does.

    Parameters
    ----------
    model_path: the .osim model.
    motion_path: a .mot/.sto coordinates file (degrees or radians per its ``inDegrees`` header;
        plain coordinate names or full-path ``/jointset/.../<coordinate>/value`` labels). Model
        coordinates absent from the motion keep their default values; columns that are not model
        coordinates are ignored; dependent coordinates of coupler constraints (e.g. the patella
        ``knee_angle_r_beta``) are recomputed from their coupler, whatever the file says.
    coordinates: the chosen coordinates (all must be columns of the motion).
    muscles: muscle names, default all enabled muscles of the model (in model order).
    function_based_paths: optional FunctionBasedPathSet .xml replacing the muscle paths
        (as Moco's ``ModOpReplacePathsWithFunctionBasedPaths``).
    time_window_s: optional (t0, t1): only frames with t0 <= t <= t1.
    cache_dir: cache folder (default ``$MRS_CACHE_DIR`` or ``~/.cache/muscle-redundancy/...``).
    stride: use every ``stride``-th frame of the window, and its last frame.
    use_cache: read/write the disk cache.
    motion_in_degrees: override the motion's ``inDegrees`` header (None: the header). A file
        without an ``inDegrees`` line whose rotational values exceed 2 pi is refused, since
        reading degrees as radians gives wrong lengths silently.
    processes: OpenSim workers run at once, each on a contiguous chunk of the frames (the
        joined result equals one worker's, tested bit for bit on gait2392, gait10dof18musc and
        Rajagopal with and without function-based paths; for models whose frames need a full
        assembly (closed-loop constraints), each chunk's first assembly starts from the
        default pose instead of the previous frame, so results may differ within the assembly
        tolerance); 'auto': ``analysis_processes()``.

    Raises
    ------
    FileNotFoundError: a file does not exist.
    MuscleAnalysisError: the worker failed (message includes its stderr), e.g. a chosen
        coordinate missing from the motion, an unknown muscle, or opensim not installed.
    """
    try:
        model = Path(model_path).expanduser().resolve()
        motion = Path(motion_path).expanduser().resolve()
        fbp = Path(function_based_paths).expanduser().resolve() if function_based_paths else None
        for kind, p in (("model", model), ("motion", motion), ("function-based path", fbp)):
            if p is not None and not p.is_file():
                raise FileNotFoundError(f"{kind} file not found: {p}")
        if isinstance(coordinates, str):
            coordinates = [coordinates]
        coords = [str(c) for c in coordinates]
        if not coords:
            raise ValueError("choose at least one coordinate")
        if len(set(coords)) != len(coords):
            raise ValueError(f"repeated coordinate names in {coords}")
        if isinstance(muscles, str):
            muscles = [muscles]
        mus = [str(m) for m in muscles] if muscles is not None else None
        window = None
        if time_window_s is not None:
            t0, t1 = (float(t) for t in time_window_s)
            if not t1 >= t0:
                raise ValueError(f"time window {time_window_s} has end before start")
            window = (t0, t1)
        stride = int(stride)
        if stride < 1:
            raise ValueError("stride must be >= 1")

        cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
        cached = None
        if use_cache:
            key = _cache_key(model, motion, fbp, coords, mus, window, stride, motion_in_degrees)
            cached = cache / f"{key}.npz"
        if cached is not None and cached.is_file():
            try:
                return PendingMuscleAnalysis(geometry=_geometry_from_npz(cached))
            except Exception:  # a corrupt entry: recompute
                pass
        if processes == "auto":
            processes = analysis_processes()
        tmp = Path(tempfile.mkdtemp(prefix="mrs-muscle-analysis-"))
        output = tmp / "result.npz"
        try:
            opensim_model = _model_for_opensim(model, tmp)
            command = _worker_command(
                opensim_model, motion, fbp, coords, mus, window, stride, motion_in_degrees
            )
            running = _start_workers(
                command, output, int(processes), prestarted, (opensim_model, fbp)
            )
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return PendingMuscleAnalysis(
            running=running,
            output=output,
            folder=tmp,
            cache_file=cached,
            model=model,
            motion=motion,
            opensim_model=opensim_model,
        )
    finally:
        if prestarted is not None:
            prestarted.discard()  # not taken: cached, another model, or an error


def compute_muscle_geometry(*args, **kwargs) -> MuscleGeometry:
    """Muscle-tendon lengths and moment arms of ``muscles`` about ``coordinates`` along a motion.

    Same arguments as ``start_muscle_analysis``; waits for the result.
    """
    return start_muscle_analysis(*args, **kwargs).result()


class PendingMuscleAnalysis:
    """A muscle analysis running in OpenSim worker processes, or an already known geometry
    (from the cache or a MuscleAnalysis folder).

    ``result()`` waits, checks, stores the result in the cache and returns the geometry (a
    failure is raised again by later calls); ``cancel()`` stops the workers (e.g. when other
    input turned out wrong meanwhile). An interrupted ``result()``, and a pending analysis
    dropped without either call, stop the workers and remove the scratch folder too.
    """

    def __init__(
        self,
        geometry: MuscleGeometry | None = None,
        running: list | None = None,
        output: Path | None = None,
        folder: Path | None = None,
        cache_file: Path | None = None,
        model: Path | None = None,
        motion: Path | None = None,
        opensim_model: Path | None = None,
    ) -> None:
        self._geometry = geometry
        self._error: BaseException | None = None
        self._running = running or []
        self._output, self._folder, self._cache_file = output, folder, cache_file
        self._model, self._motion, self._opensim_model = model, motion, opensim_model
        # a pending analysis dropped without result() or cancel(): stop and clean up
        self._finalizer = weakref.finalize(self, _abandon, self._running, folder)

    @property
    def ready(self) -> bool:
        """Whether the geometry was known at once (no OpenSim worker was started)."""
        return not self._running

    def result(self) -> MuscleGeometry:
        if self._geometry is not None:
            return self._geometry
        if self._error is not None:
            raise self._error
        try:
            _finish_workers(
                self._running, self._output, self._model, self._motion, self._opensim_model
            )
            geometry = _geometry_from_npz(self._output)
            if self._cache_file is not None:
                _store(self._output, self._cache_file)
        except BaseException as error:
            self._error = error
            raise
        finally:
            self._finalizer()  # stops workers still running (interrupted), removes the folder
        self._geometry = geometry
        return geometry

    def cancel(self) -> None:
        if self._geometry is None:
            self._finalizer()


def _abandon(running: list, folder: Path | None) -> None:
    _stop(running)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


def _store(result: Path, cached: Path) -> None:
    """Copy a result into the cache atomically (a read-only cache is not an error)."""
    part = None
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        fd, part = create_temporary_file(cached.parent, ".part-", ".npz")
        os.close(fd)
        shutil.copyfile(result, part)
        os.replace(part, cached)
    except OSError:
        if part is not None:
            with contextlib.suppress(OSError):
                os.remove(part)
