"""The OpenSim worker started before its request (``PrestartedWorker``, ``--await-request``):
the same geometry as a worker started with the request, stopped when it is not needed, and
the same errors.

OpenSim runs in subprocesses only (opensim and casadi cannot share a process).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from muscle_redundancy.io import muscle_analysis as ma
from muscle_redundancy.io.muscle_analysis import (
    MuscleAnalysisError,
    PrestartedWorker,
    compute_muscle_geometry,
    start_muscle_analysis,
)
from test_muscle_analysis_opensim import GAIT10_COORDS, GAIT10_MUSCLES

pytestmark = pytest.mark.opensim


@pytest.fixture()
def osim_python(opensim_required) -> str:
    return ma.opensim_python()


@pytest.fixture()
def gait10(shared_dir: Path) -> Path:
    return shared_dir / "data" / "gait10dof18musc_walking"


def _analysis(folder: Path, model: Path | None = None, **kwargs):
    return start_muscle_analysis(
        model or folder / "subject01.osim",
        folder / "subject01_walk_IK.mot",
        GAIT10_COORDS,
        GAIT10_MUSCLES,
        time_window_s=(0.3, 0.6),
        use_cache=False,
        processes=1,
        **kwargs,
    )


def _stopped(worker: PrestartedWorker, process: subprocess.Popen) -> bool:
    return not worker.waiting and process.poll() is not None


def test_prestarted_worker_gives_the_geometry_of_a_fresh_worker(osim_python, gait10):
    fresh = _analysis(gait10).result()
    worker = PrestartedWorker(gait10 / "subject01.osim")
    assert worker.waiting
    process = worker._process
    pending = _analysis(gait10, prestarted=worker)
    assert [proc for proc, _ in pending._running] == [process]
    assert not worker.waiting  # taken
    prestarted = pending.result()
    assert process.returncode == 0
    np.testing.assert_array_equal(prestarted.time_s, fresh.time_s)
    np.testing.assert_array_equal(prestarted.lengths_m, fresh.lengths_m)
    np.testing.assert_array_equal(prestarted.moment_arms_m, fresh.moment_arms_m)
    assert prestarted.muscle_names == fresh.muscle_names
    assert prestarted.coordinate_names == fresh.coordinate_names


def test_worker_for_another_model_is_stopped_and_a_new_one_used(osim_python, gait10, tmp_path):
    other = tmp_path / "copy_of_subject01.osim"
    shutil.copy(gait10 / "subject01.osim", other)
    worker = PrestartedWorker(other)
    process = worker._process
    pending = _analysis(gait10, prestarted=worker)
    assert _stopped(worker, process)
    assert pending._running[0][0] is not process
    geometry = pending.result()
    assert list(geometry.muscle_names) == GAIT10_MUSCLES


def test_cached_result_stops_the_prestarted_worker(osim_python, gait10, tmp_path):
    args = (gait10 / "subject01.osim", gait10 / "subject01_walk_IK.mot", GAIT10_COORDS)
    compute_muscle_geometry(*args, GAIT10_MUSCLES[:2], cache_dir=tmp_path, processes=1)
    worker = PrestartedWorker(gait10 / "subject01.osim")
    process = worker._process
    pending = start_muscle_analysis(
        *args, GAIT10_MUSCLES[:2], cache_dir=tmp_path, processes=1, prestarted=worker
    )
    assert pending.ready
    assert _stopped(worker, process)


def test_bad_argument_stops_the_prestarted_worker(osim_python, gait10):
    worker = PrestartedWorker(gait10 / "subject01.osim")
    process = worker._process
    with pytest.raises(ValueError, match="repeated coordinate"):
        start_muscle_analysis(
            gait10 / "subject01.osim",
            gait10 / "subject01_walk_IK.mot",
            ["knee_angle_r", "knee_angle_r"],
            prestarted=worker,
        )
    assert _stopped(worker, process)


def test_discarded_or_dropped_worker_is_stopped(osim_python, gait10):
    worker = PrestartedWorker(gait10 / "subject01.osim")
    process = worker._process
    worker.discard()
    assert _stopped(worker, process)
    worker.discard()  # twice is harmless
    dropped = PrestartedWorker(gait10 / "subject01.osim")
    process = dropped._process
    del dropped
    assert process.poll() is not None


def test_worker_without_a_request_exits_at_once(osim_python, gait10):
    """End of input before a request (the caller no longer needs it): exit 0, no output."""
    proc = subprocess.run(
        [osim_python, str(ma.WORKER_SCRIPT), "--await-request", "--model", str(gait10 / "x.osim")],
        input="",
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""


def test_bad_request_is_refused(osim_python, gait10):
    proc = subprocess.run(
        [osim_python, str(ma.WORKER_SCRIPT), "--await-request", "--model", str(gait10 / "x.osim")],
        input=json.dumps({"motion": "m.mot"}) + "\n",
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "bad request on stdin" in proc.stderr


def test_model_that_fails_to_load_reports_the_same_error(osim_python, gait10, tmp_path):
    broken = tmp_path / "broken.osim"
    broken.write_text("<OpenSimDocument Version='40000'><Model name='m'><BodySet>")
    with pytest.raises(MuscleAnalysisError) as fresh:
        _analysis(gait10, model=broken).result()
    worker = PrestartedWorker(broken)
    with pytest.raises(MuscleAnalysisError) as prestarted:
        _analysis(gait10, model=broken, prestarted=worker).result()
    assert "OpenSim could not load model" in str(fresh.value)
    assert str(prestarted.value) == str(fresh.value)


def test_missing_interpreter_falls_back_to_the_usual_error(gait10, monkeypatch):
    monkeypatch.setenv("MRS_OPENSIM_PYTHON", "/nonexistent/python")
    worker = PrestartedWorker(gait10 / "subject01.osim")
    assert not worker.waiting
    with pytest.raises(MuscleAnalysisError, match="cannot start the OpenSim worker"):
        _analysis(gait10, prestarted=worker)


def test_load_trial_stops_an_unused_worker(shared_dir, tmp_path):
    """A MuscleAnalysis folder needs no OpenSim, and an input error stops OpenSim: either way
    the worker handed to load_trial is discarded (here a stand-in that records it)."""
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import TrialInputError, load_trial, prestart_muscle_analysis

    class Recorder:
        discarded = 0

        def discard(self):
            self.discarded += 1

    folder = shared_dir / "data" / "gait2392_walking"
    base = {
        "model": str(folder / "subject1.osim"),
        "motion": str(folder / "Walking_IK.mot"),
        "moments": str(folder / "Walking_ID.sto"),
        "muscle_analysis": str(folder / "muscle_analysis"),
        "coordinates": ["knee_angle_r"],
        "window_s": [0.6, 1.0],
    }
    config = TrialConfig.from_dict(base)
    assert prestart_muscle_analysis(config) is None  # a folder: no OpenSim needed
    worker = Recorder()
    load_trial(config, opensim_worker=worker)
    assert worker.discarded == 1
    bad = TrialConfig.from_dict(dict(base, coordinates=["no_such_coordinate"]))
    worker = Recorder()
    with pytest.raises(TrialInputError, match="no_such_coordinate"):
        load_trial(bad, opensim_worker=worker)
    assert worker.discarded == 1


def test_load_trial_hands_the_worker_the_analysis(osim_python, gait10, tmp_path):
    """The worker from prestart_muscle_analysis is the one that runs the analysis (it exits
    normally after its request; a stopped one would have been killed)."""
    from muscle_redundancy.io.config import TrialConfig
    from muscle_redundancy.workflow import load_trial, prestart_muscle_analysis

    config = TrialConfig.from_dict(
        {
            "model": str(gait10 / "subject01.osim"),
            "motion": str(gait10 / "subject01_walk_IK.mot"),
            "moments": str(gait10 / "subject01_walk_ID.sto"),
            "coordinates": GAIT10_COORDS,
            "window_s": [0.6, 1.0],
            "cache_dir": str(tmp_path / "cache"),
        }
    )
    worker = prestart_muscle_analysis(config)
    process = worker._process
    trial = load_trial(config, opensim_worker=worker)
    assert process.returncode == 0
    assert not worker.waiting
    assert set(trial.muscle_names) <= set(GAIT10_MUSCLES)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1  # its result was cached


def test_request_for_another_model_loads_that_model(osim_python, gait10, tmp_path):
    """The worker side: a request naming another model than the one loaded ahead runs with
    that model (loaded as usual)."""
    output = tmp_path / "out.npz"
    request = [
        "--model", str(gait10 / "subject01.osim"),
        "--motion", str(gait10 / "subject01_walk_IK.mot"),
        "--coordinate", "knee_angle_r",
        "--muscle", "vasti_r",
        "--t0=0.6", "--t1=0.7",
        "--output", str(output),
    ]  # fmt: skip
    copy = tmp_path / "copy.osim"
    shutil.copy(gait10 / "subject01.osim", copy)
    proc = subprocess.run(
        [osim_python, str(ma.WORKER_SCRIPT), "--await-request", "--model", str(copy)],
        input=json.dumps(request) + "\n",
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    with np.load(output) as result:
        assert list(result["muscle_names"]) == ["vasti_r"]
        assert np.all(result["moment_arms"][:, 0, 0] != 0)
