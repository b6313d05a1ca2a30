"""gait10dof18musc walking, right leg, end to end with the muscle analysis computed by OpenSim
(in a subprocess, cached): 9 right-leg muscles selected automatically, a solve converges."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.workflow import load_trial, solve_config

pytestmark = [pytest.mark.slow, pytest.mark.opensim]

RIGHT = {
    "hamstrings_r",
    "bifemsh_r",
    "glut_max_r",
    "iliopsoas_r",
    "rect_fem_r",
    "vasti_r",
    "gastroc_r",
    "soleus_r",
    "tib_ant_r",
}


@pytest.fixture(scope="module")
def cfg(shared_dir: Path, tmp_path_factory, opensim_required) -> TrialConfig:
    d = shared_dir / "data" / "gait10dof18musc_walking"
    folder = tmp_path_factory.mktemp("gait10dof")
    path = folder / "walk2d.toml"
    path.write_text(
        f"name = 'gait10dof_walk'\nmodel = '{d / 'subject01.osim'}'\n"
        f"motion = '{d / 'subject01_walk_IK.mot'}'\nmoments = '{d / 'subject01_walk_ID.sto'}'\n"
        f"cache_dir = '{folder / 'cache'}'\n"
        "coordinates = ['hip_flexion_r', 'knee_angle_r', 'ankle_angle_r']\n"
        "window_s = [0.6, 1.9]\n[settings]\nformulation = 'F3'\n"
    )
    return TrialConfig.from_toml(path)


def test_nine_right_muscles_selected(cfg):
    trial = load_trial(cfg)
    assert set(trial.muscle_names) == RIGHT
    assert trial.window_s == (0.6, 1.9)
    assert "OpenSim" in trial.metadata["geometry_source"]
    assert np.isfinite(trial.geometry.moment_arms_m).all()


def test_solve_converges(cfg, tmp_path):
    started = time.perf_counter()
    solution = solve_config(cfg, output=tmp_path / "out")
    total = time.perf_counter() - started
    print(
        f"\ngait10dof F3 radau: {solution.iterations} iterations, IPOPT "
        f"{solution.wall_time_s:.1f} s, build {solution.build_time_s:.1f} s, total "
        f"{total:.1f} s, objective "
        f"{solution.objective:.5g}, largest reserve {solution.max_reserve_torque_Nm:.3f} N m"
    )
    assert solution.converged, solution.status
    assert solution.max_moment_error_Nm < 1e-3
    assert (tmp_path / "out" / "config.json").is_file()
    peaks = solution.activations.max()
    assert peaks["soleus_r"] > 0.1 and peaks["vasti_r"] > 0.05
