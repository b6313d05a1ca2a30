"""compute_muscle_geometry against OpenSim's own MuscleAnalysis, the cache, and bad input.

OpenSim runs in subprocesses only (opensim and casadi cannot share a process).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from muscle_redundancy.io import muscle_analysis as ma
from muscle_redundancy.io.muscle_analysis import (
    MuscleAnalysisError,
    compute_muscle_geometry,
    opensim_available,
    start_muscle_analysis,
)

pytestmark = pytest.mark.opensim

GAIT10_MUSCLES = [
    "hamstrings_r",
    "bifemsh_r",
    "glut_max_r",
    "iliopsoas_r",
    "rect_fem_r",
    "vasti_r",
    "gastroc_r",
    "soleus_r",
    "tib_ant_r",
]
GAIT10_COORDS = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]


def _skip_or_fail(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def osim_python() -> str:
    if not opensim_available():
        _skip_or_fail(
            f"opensim cannot be imported by {ma.opensim_python()} "
            '(pip install "muscle-redundancy[opensim]", or set MRS_OPENSIM_PYTHON)'
        )
    return ma.opensim_python()


@pytest.fixture()
def data(shared_dir: Path) -> Path:
    return shared_dir / "data"


@pytest.fixture()
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


def read_sto(path: Path) -> tuple[list[str], np.ndarray]:
    """A small .sto reader: (labels without time, data with time in column 0)."""
    lines = path.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    labels = lines[end + 1].split()
    data = np.array([[float(v) for v in ln.split()] for ln in lines[end + 2 :] if ln.strip()])
    return labels[1:], data


def frames_at(t_all: np.ndarray, t_wanted: np.ndarray) -> np.ndarray:
    idx = np.array([int(np.argmin(np.abs(t_all - t))) for t in t_wanted])
    assert np.abs(t_all[idx] - t_wanted).max() < 1e-6
    return idx


def compare(geom, labels, table, coordinate=None) -> float:
    """Largest |ours - OpenSim| over the table's muscles that are in geom."""
    idx = frames_at(geom.time_s, table[:, 0])
    worst = 0.0
    n = 0
    for j, name in enumerate(labels):
        if name not in geom.muscle_names:
            continue
        i = geom.muscle_names.index(name)
        if coordinate is None:
            ours = geom.lengths_m[idx, i]
        else:
            ours = geom.moment_arms_m[idx, i, geom.coordinate_names.index(coordinate)]
        worst = max(worst, float(np.abs(ours - table[:, j + 1]).max()))
        n += 1
    assert n > 0
    return worst


MUSCLE_ANALYSIS_SCRIPT = textwrap.dedent(
    """
    import sys
    import opensim as osim

    model, motion, out, t0, t1, muscles, coords = sys.argv[1:8]
    osim.Logger.setLevelString("error")
    tool = osim.AnalyzeTool()
    tool.setName("ma")
    tool.setModelFilename(model)
    tool.setCoordinatesFileName(motion)
    tool.setLowpassCutoffFrequency(-1)
    tool.setInitialTime(float(t0))
    tool.setFinalTime(float(t1))
    tool.setResultsDir(out)
    analysis = osim.MuscleAnalysis()
    analysis.setName("MuscleAnalysis")
    analysis.setStartTime(float(t0))
    analysis.setEndTime(float(t1))
    names = osim.ArrayStr()
    for m in muscles.split(","):
        names.append(m)
    dofs = osim.ArrayStr()
    for c in coords.split(","):
        dofs.append(c)
    analysis.setMuscles(names)
    analysis.setCoordinates(dofs)
    analysis.setComputeMoments(True)  # also switches the moment-arm output on
    tool.getAnalysisSet().cloneAndAppend(analysis)
    tool.printToXML(out + "/setup.xml")
    osim.AnalyzeTool(out + "/setup.xml").run()
    """
)


def test_gait10dof_matches_opensim_muscle_analysis(osim_python, data, cache, tmp_path):
    folder = data / "gait10dof18musc_walking"
    model, motion = folder / "subject01.osim", folder / "subject01_walk_IK.mot"
    t0, t1 = 0.5, 1.0
    out = tmp_path / "ma"
    out.mkdir()
    script = tmp_path / "run_muscle_analysis.py"
    script.write_text(MUSCLE_ANALYSIS_SCRIPT)
    proc = subprocess.run(
        [osim_python, str(script), str(model), str(motion), str(out), str(t0), str(t1)]
        + [",".join(GAIT10_MUSCLES), ",".join(GAIT10_COORDS)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr

    geom = compute_muscle_geometry(
        model, motion, GAIT10_COORDS, GAIT10_MUSCLES, time_window_s=(t0, t1), cache_dir=cache
    )
    assert geom.muscle_names == tuple(GAIT10_MUSCLES)
    assert len(geom.time_s) == 31

    labels, table = read_sto(out / "ma_MuscleAnalysis_Length.sto")
    assert len(table) == 31
    assert compare(geom, labels, table) < 1e-6  # measured 5e-9 (the files' 8 decimals)
    for c in GAIT10_COORDS:
        labels, table = read_sto(out / f"ma_MuscleAnalysis_MomentArm_{c}.sto")
        assert compare(geom, labels, table, c) < 1e-6, c  # measured 5e-9


def test_gait2392_matches_precomputed_muscle_analysis(osim_python, data, cache):
    folder = data / "gait2392_walking"
    pre = folder / "muscle_analysis"
    muscles = [
        "glut_med1_r",
        "semimem_r",
        "bifemsh_r",
        "add_long_r",
        "rect_fem_r",
        "vas_int_r",
        "med_gas_r",
        "soleus_r",
        "tib_ant_r",
    ]
    coords = ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r"]
    geom = compute_muscle_geometry(
        folder / "subject1.osim",
        folder / "Walking_IK.mot",
        coords,
        muscles,
        time_window_s=(0.5, 1.0),
        cache_dir=cache,
    )
    labels, table = read_sto(pre / "Walking_IK_MuscleAnalysis_Length.sto")
    table = table[table[:, 0] <= 1.0 + 1e-9]
    assert len(table) == 30  # 0.5167 .. 1.0 s at 60 Hz
    # measured over all 92 muscles and the whole file: 3.8e-7 m (toe flexors/extensors)
    assert compare(geom, labels, table) < 1e-6
    for c in coords:
        labels, table = read_sto(pre / f"Walking_IK_MuscleAnalysis_MomentArm_{c}.sto")
        table = table[table[:, 0] <= 1.0 + 1e-9]
        assert compare(geom, labels, table, c) < 1e-6, c  # measured <= 7e-8 m


def test_opensim3_model_with_sets_in_files_of_their_own(osim_python, data, tmp_path):
    """gait2392 (OpenSim 3's format) with its BodySet and ForceSet in files of their own, which
    OpenSim 4.6 cannot load as they are: the analysis hands OpenSim the model inlined and gets
    the geometry of the original model, also when a worker was prestarted on the user's model
    (it fails to load that and is replaced); the user's files are left as they were."""
    from test_osim_model import _split_off

    folder = data / "gait2392_walking"
    split = _split_off(folder / "subject1.osim", tmp_path, ["BodySet", "ForceSet"])
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    muscles = ["semimem_r", "rect_fem_r", "med_gas_r", "soleus_r"]
    args = (folder / "Walking_IK.mot", coords, muscles)
    options = dict(time_window_s=(0.5, 0.7), use_cache=False, processes=1)
    original = compute_muscle_geometry(folder / "subject1.osim", *args, **options)
    prestarted = ma.PrestartedWorker(split)
    prestarted_pid = prestarted._process.pid
    pending = start_muscle_analysis(split, *args, prestarted=prestarted, **options)
    assert not prestarted.waiting
    assert [proc.pid for proc, _ in pending._running] != [prestarted_pid]  # another worker
    inlined = pending.result()
    assert original.lengths_m.shape == (13, 4)
    np.testing.assert_array_equal(inlined.lengths_m, original.lengths_m)
    np.testing.assert_array_equal(inlined.moment_arms_m, original.moment_arms_m)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before

    # the command does not prestart a worker on a file OpenSim is not given
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import prestart_muscle_analysis

    def config(model):
        return TrialConfig.from_dict({"model": str(model), "motion": str(args[0]),
                                      "moments": str(folder / "Walking_ID.sto"),
                                      "coordinates": coords})

    assert prestart_muscle_analysis(config(split)) is None
    worker = prestart_muscle_analysis(config(folder / "subject1.osim"))
    assert worker is not None and worker.waiting
    worker.discard()


RAJ_MUSCLES = ["recfem_r", "vasint_r", "vaslat_r", "vasmed_r", "bflh_r", "gasmed_r"]
RAJ_COORDS = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]


def test_rajagopal_full_path_labels_and_patella_assembly(osim_python, data, cache):
    folder = data / "rajagopal_walking_3d"
    model = folder / "subject_walk_scaled.osim"
    kwargs = dict(time_window_s=(0.5, 0.6), cache_dir=cache)
    raw = compute_muscle_geometry(
        model, folder / "coordinates.sto", RAJ_COORDS, RAJ_MUSCLES, **kwargs
    )
    asm = compute_muscle_geometry(
        model, folder / "coordinates_assembled.sto", RAJ_COORDS, RAJ_MUSCLES, **kwargs
    )
    assert len(raw.time_s) == len(asm.time_s) == 101
    np.testing.assert_allclose(raw.time_s, asm.time_s)
    # measured 2e-10: the patella values of coordinates.sto are replaced by the coupler's
    np.testing.assert_allclose(raw.lengths_m, asm.lengths_m, rtol=0, atol=1e-6)
    np.testing.assert_allclose(raw.moment_arms_m, asm.moment_arms_m, rtol=0, atol=1e-6)
    knee = asm.select(["recfem_r", "vasint_r", "vaslat_r", "vasmed_r"], ["knee_angle_r"])
    d = knee.moment_arms_m[:, :, 0]
    assert np.all(d < -0.02) and np.all(d > -0.08)  # knee extensors, flexion positive
    hip = asm.select(["vasint_r"], ["hip_flexion_r"]).moment_arms_m
    assert np.all(hip == 0.0)  # a vastus does not cross the hip


def test_rajagopal_function_based_paths(osim_python, data, cache):
    folder = data / "rajagopal_walking_3d"
    model = folder / "subject_walk_scaled.osim"
    motion = folder / "coordinates_assembled.sto"
    kwargs = dict(time_window_s=(0.5, 0.6), cache_dir=cache)
    wrap = compute_muscle_geometry(model, motion, RAJ_COORDS, RAJ_MUSCLES, **kwargs)
    fbp = compute_muscle_geometry(
        model,
        motion,
        RAJ_COORDS,
        RAJ_MUSCLES,
        function_based_paths=folder / "subject_walk_scaled_FunctionBasedPathSet.xml",
        **kwargs,
    )
    # the polynomials are a fit of the wrapping paths: close, not equal
    assert np.abs(fbp.lengths_m - wrap.lengths_m).max() < 0.01
    assert np.abs(fbp.moment_arms_m - wrap.moment_arms_m).max() < 0.005
    assert not np.array_equal(fbp.lengths_m, wrap.lengths_m)


@pytest.mark.parametrize("processes", [2, 3])
def test_workers_on_chunks_of_frames_equal_one_worker(osim_python, data, processes):
    """Several OpenSim workers at once, each on a contiguous chunk of the frames (spanning
    probed on the whole window), give exactly one worker's result, frames in order."""
    folder = data / "rajagopal_walking_3d"
    args = (folder / "subject_walk_scaled.osim", folder / "coordinates_assembled.sto", RAJ_COORDS)
    kwargs = dict(
        muscles=RAJ_MUSCLES,
        function_based_paths=folder / "subject_walk_scaled_FunctionBasedPathSet.xml",
        time_window_s=(0.5, 0.62),
        use_cache=False,
    )
    one = compute_muscle_geometry(*args, processes=1, **kwargs)
    several = compute_muscle_geometry(*args, processes=processes, **kwargs)
    assert len(one.time_s) > 2 * processes
    np.testing.assert_array_equal(several.time_s, one.time_s)
    np.testing.assert_array_equal(several.lengths_m, one.lengths_m)
    np.testing.assert_array_equal(several.moment_arms_m, one.moment_arms_m)
    assert several.muscle_names == one.muscle_names


def test_pending_analysis_returns_at_once_and_can_be_cancelled(osim_python, data, tmp_path):
    folder = data / "rajagopal_walking_3d"
    args = (folder / "subject_walk_scaled.osim", folder / "coordinates_assembled.sto", RAJ_COORDS)
    pending = start_muscle_analysis(*args, RAJ_MUSCLES, cache_dir=tmp_path, processes=2)
    assert not pending.ready
    workers = [proc for proc, _ in pending._running]
    scratch = pending._folder
    assert len(workers) == 2 and all(proc.poll() is None for proc in workers)  # still running
    pending.cancel()
    assert all(proc.poll() is not None for proc in workers)
    assert not scratch.exists()
    assert not list(tmp_path.glob("*.npz"))  # nothing half-done reached the cache


def test_interrupted_result_stops_the_workers(osim_python, data, tmp_path, monkeypatch):
    """An interrupt while waiting (Ctrl-C, a Jupyter interrupt) kills the OpenSim workers and
    removes the scratch folder; a later result() raises the same error again."""
    folder = data / "rajagopal_walking_3d"
    args = (folder / "subject_walk_scaled.osim", folder / "coordinates_assembled.sto", RAJ_COORDS)
    pending = start_muscle_analysis(*args, RAJ_MUSCLES, cache_dir=tmp_path, processes=2)
    workers = [proc for proc, _ in pending._running]
    scratch = pending._folder

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(ma, "_finish_workers", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pending.result()
    assert all(proc.poll() is not None for proc in workers)
    assert not scratch.exists()
    with pytest.raises(KeyboardInterrupt):
        pending.result()


def test_bad_moments_column_stops_the_running_analysis(osim_python, data, tmp_path, monkeypatch):
    """load_trial starts OpenSim before reading the other inputs; an error found meanwhile
    stops the workers and is reported as usual."""
    from muscle_redundancy.io.config import TrialConfig, TrialInputError
    from muscle_redundancy.io.muscle_analysis import PendingMuscleAnalysis
    from muscle_redundancy.workflow import load_trial

    cancelled = []
    original = PendingMuscleAnalysis.cancel

    def recording_cancel(self):
        cancelled.append(bool(self._running))
        original(self)

    monkeypatch.setattr(PendingMuscleAnalysis, "cancel", recording_cancel)
    folder = data / "gait10dof18musc_walking"
    moments = tmp_path / "id_without_knee.sto"
    text = (folder / "subject01_walk_ID.sto").read_text()
    moments.write_text(text.replace("knee_angle_r_moment", "knee_renamed_moment"))
    config = TrialConfig.from_dict(
        {
            "model": str(folder / "subject01.osim"),
            "motion": str(folder / "subject01_walk_IK.mot"),
            "moments": str(moments),
            "coordinates": GAIT10_COORDS,
            "cache_dir": str(tmp_path / "cache"),
        }
    )
    with pytest.raises(TrialInputError, match="knee_angle_r"):
        load_trial(config)
    assert cancelled == [True]


def test_cache_hit_does_not_start_opensim(osim_python, data, cache, tmp_path, monkeypatch):
    folder = data / "gait10dof18musc_walking"
    model = folder / "subject01.osim"
    motion = tmp_path / "copy_of_ik.mot"
    shutil.copy(folder / "subject01_walk_IK.mot", motion)
    args = (model, motion, GAIT10_COORDS, GAIT10_MUSCLES[:3])
    first = compute_muscle_geometry(*args, time_window_s=(0.2, 0.4), cache_dir=cache)
    assert len(list(cache.glob("*.npz"))) == 1

    def no_subprocess(*a, **k):
        raise AssertionError("OpenSim was started although the result is cached")

    monkeypatch.setattr(ma.subprocess, "Popen", no_subprocess)
    # the key is the file contents, not its name
    moved = tmp_path / "renamed.mot"
    motion.rename(moved)
    second = compute_muscle_geometry(
        model, moved, GAIT10_COORDS, GAIT10_MUSCLES[:3], time_window_s=(0.2, 0.4), cache_dir=cache
    )
    np.testing.assert_array_equal(first.lengths_m, second.lengths_m)
    np.testing.assert_array_equal(first.moment_arms_m, second.moment_arms_m)
    assert first.muscle_names == second.muscle_names

    # other contents, window or muscles: a miss, i.e. an attempt to run OpenSim
    with open(moved, "a") as f:
        f.write("\n")
    with pytest.raises(AssertionError, match="OpenSim was started"):
        compute_muscle_geometry(
            model,
            moved,
            GAIT10_COORDS,
            GAIT10_MUSCLES[:3],
            time_window_s=(0.2, 0.4),
            cache_dir=cache,
        )


def test_chosen_coordinate_missing_from_motion(osim_python, data, cache):
    # the Rajagopal model has hip_adduction_r, the 2D motion does not
    motion = data / "gait10dof18musc_walking" / "subject01_walk_IK.mot"
    with pytest.raises(MuscleAnalysisError) as err:
        compute_muscle_geometry(
            data / "rajagopal_walking_3d" / "subject_walk_scaled.osim",
            motion,
            ["hip_flexion_r", "hip_adduction_r"],
            ["recfem_r"],
            cache_dir=cache,
        )
    assert "hip_adduction_r" in str(err.value)
    assert "subject01_walk_IK.mot" in str(err.value)


def test_unknown_coordinate_and_muscle(osim_python, data, cache):
    folder = data / "gait10dof18musc_walking"
    model, motion = folder / "subject01.osim", folder / "subject01_walk_IK.mot"
    with pytest.raises(MuscleAnalysisError, match="subtalar_angle_r"):
        compute_muscle_geometry(model, motion, ["subtalar_angle_r"], cache_dir=cache)
    with pytest.raises(MuscleAnalysisError, match="no_such_muscle"):
        compute_muscle_geometry(
            model, motion, ["knee_angle_r"], ["no_such_muscle"], cache_dir=cache
        )


def test_missing_model_file(data, cache, tmp_path):
    motion = data / "gait10dof18musc_walking" / "subject01_walk_IK.mot"
    with pytest.raises(FileNotFoundError, match="missing.osim"):
        compute_muscle_geometry(
            tmp_path / "missing.osim", motion, ["knee_angle_r"], cache_dir=cache
        )


def test_opensim_available_with_a_bad_interpreter(monkeypatch):
    monkeypatch.setenv("MRS_OPENSIM_PYTHON", "/nonexistent/python")
    assert opensim_available() is False


def test_worker_version_matches():
    # the worker module imports opensim only inside analyze(), so importing it here is safe
    from muscle_redundancy.io import opensim_worker

    assert ma.WORKER_VERSION == opensim_worker.WORKER_VERSION


def test_motion_without_indegrees_line_in_degrees(shared_dir, tmp_path):
    """The ultrasound example's IK files have no inDegrees line though they are in degrees:
    refused with a message saying what to do, and read right with motion_in_degrees=True."""
    from muscle_redundancy.io.muscle_analysis import MuscleAnalysisError, compute_muscle_geometry

    d = shared_dir / "data" / "gait2392_ultrasound"
    kwargs = dict(
        coordinates=["ankle_angle_r"],
        muscles=["soleus_r"],
        time_window_s=(2.39, 2.6),
        cache_dir=tmp_path,
    )
    with pytest.raises(MuscleAnalysisError, match="motion_in_degrees"):
        compute_muscle_geometry(d / "model.osim", d / "trial_1_IK.mot", **kwargs)
    geometry = compute_muscle_geometry(
        d / "model.osim", d / "trial_1_IK.mot", motion_in_degrees=True, **kwargs
    )
    # soleus length of a scaled adult: tens of centimetres, moment arm a few centimetres
    assert 0.2 < geometry.lengths_m.min() < geometry.lengths_m.max() < 0.4
    assert -0.07 < geometry.moment_arms_m.min() < -0.02

