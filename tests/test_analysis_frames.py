"""Which motion frames the OpenSim muscle analysis poses (workflow.analysis_frames), and the
thread count of the linear algebra inside IPOPT. No OpenSim needed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.io.preprocessing import TrialInputError
from muscle_redundancy.parallelism import set_linear_algebra_threads
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.workflow import ANALYSIS_MARGIN_FRAMES, analysis_frames


def config(**changes) -> TrialConfig:
    base = {"model": "m.osim", "motion": "ik.mot", "moments": "id.sto", "coordinates": ["q"]}
    return TrialConfig.from_dict({**base, **changes})


def frames(rate_hz: float, start: float = 0.0, end: float = 2.0) -> np.ndarray:
    return np.arange(int(round((end - start) * rate_hz)) + 1) / rate_hz + start


@pytest.mark.parametrize(
    ("rate_hz", "cap_hz", "stride"),
    [(1000, 200, 5), (1000, 250, 4), (600, 200, 3), (250, 200, 1), (100, 200, 1), (60, 200, 1),
     (1000, None, 1), (120, 60, 2)],
)
def test_stride_keeps_at_least_the_capped_rate(rate_hz, cap_hz, stride):
    _, got = analysis_frames(config(muscle_analysis_max_rate_hz=cap_hz), frames(rate_hz))
    assert got == stride
    if cap_hz is not None:
        assert rate_hz / got >= min(rate_hz, cap_hz) - 1e-9  # never coarser than the cap


@pytest.mark.parametrize(("padding_min_s", "padding"), [(0.0, 5), (0.05, 50)])
def test_unfiltered_analysis_covers_the_padded_window_and_a_margin(padding_min_s, padding):
    # the padding in data samples (5, or 50 ms of them at 1 kHz), then posed frames beyond
    cfg = config(window_s=[0.5, 1.5], filter={"enabled": False},
                 settings={"padding_samples": 5, "padding_min_s": padding_min_s})
    window, stride = analysis_frames(cfg, frames(1000))
    assert stride == 5
    margin = padding * 0.001 + ANALYSIS_MARGIN_FRAMES * 0.001 * stride
    assert window == pytest.approx((0.5 - margin, 1.5 + margin))


def test_window_clipped_to_the_data_and_none_without_a_window():
    cfg = config(window_s=[0.01, 1.99], filter={"enabled": False})
    assert analysis_frames(cfg, frames(100)) == ((0.0, 2.0), 1)
    assert analysis_frames(config(filter={"enabled": False}), frames(100)) == (None, 1)


def test_filtered_or_outside_windows_analyse_the_whole_record():
    # filtering a part of the record differs from filtering all of it near the part's ends
    assert analysis_frames(config(window_s=[0.5, 1.5]), frames(100))[0] is None
    only_lengths = {"moment_arms_hz": False}
    assert analysis_frames(config(window_s=[0.5, 1.5], filter=only_lengths), frames(100))[0] is None
    only_moments = {"lengths_hz": False, "moment_arms_hz": False}  # moments: their own file
    assert analysis_frames(config(window_s=[0.5, 1.5], filter=only_moments), frames(100))[0]
    # a window reaching outside the motion: the window checks report on the whole file
    outside = config(window_s=[0.5, 2.5], filter={"enabled": False})
    assert analysis_frames(outside, frames(100))[0] is None


def test_short_motions_keep_at_least_ten_posed_frames():
    assert analysis_frames(config(), frames(1000, 0.0, 0.010))[1] == 1  # 11 frames: all
    assert analysis_frames(config(), frames(1000, 0.0, 0.030))[1] == 3  # 31 frames: 11
    assert analysis_frames(config(), frames(1000, 0.0, 0.100))[1] == 5


def test_repeated_time_stamps_do_not_change_the_stride():
    doubled = np.repeat(frames(1000), 2)  # every stamp twice (the worker keeps the first)
    assert analysis_frames(config(), doubled)[1] == 5


def test_window_inside_the_motion_but_not_the_moments_poses_the_whole_record():
    cfg = config(window_s=[1.0, 2.0], filter={"enabled": False})
    motion, moments = frames(100, 0.0, 3.0), frames(100, 0.0, 1.5)
    assert analysis_frames(cfg, motion, moments)[0] is None  # the window check reports it
    assert analysis_frames(cfg, motion, frames(100, 0.0, 3.0))[0] is not None


def test_cap_must_be_positive():
    with pytest.raises(TrialInputError, match="'muscle_analysis_max_rate_hz'.*greater than 0"):
        config(muscle_analysis_max_rate_hz=0)


def test_linear_algebra_threads_setting_and_effect():
    assert Settings().solver.linear_algebra_threads == 1
    with pytest.raises(ValidationError, match="linear_algebra_threads"):
        Settings(solver={"linear_algebra_threads": 0})
    try:
        assert set_linear_algebra_threads(2) in (2, None)
        assert set_linear_algebra_threads(1) in (1, None)
    finally:
        set_linear_algebra_threads(1)


@pytest.mark.parametrize("every_frame", [False, "off", None])
def test_false_or_off_poses_every_frame(every_frame):
    cfg = config(muscle_analysis_max_rate_hz=every_frame)
    assert cfg.muscle_analysis_max_rate_hz is None
    assert analysis_frames(cfg, frames(1000))[1] == 1


CHECK_ONE_OPENBLAS = """
import casadi as ca
from muscle_redundancy.parallelism import set_linear_algebra_threads
x = ca.SX.sym("x")
ca.nlpsol("s", "ipopt", {"x": x, "f": (x - 1) ** 2},
          {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})(x0=0)
print(set_linear_algebra_threads(3))
maps = open("/proc/self/maps").read().splitlines()
print(sorted({line.split()[-1] for line in maps if "casadi-tp-openblas" in line}))
"""


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux /proc")
def test_threads_set_on_the_openblas_mumps_already_uses():
    """IPOPT (and so MUMPS's OpenBLAS) loaded first, as in a session that solved before: the
    setting reaches that copy, and no second copy of the library is mapped."""
    run = subprocess.run([sys.executable, "-c", CHECK_ONE_OPENBLAS], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    threads, maps = run.stdout.strip().splitlines()
    assert threads == "3"
    assert len(eval(maps)) == 1, maps  # one file mapped: the soname IPOPT links


def test_nan_geometry_of_a_strided_analysis_is_reported_before_the_splines():
    from muscle_redundancy.io.muscle_analysis import PendingMuscleAnalysis
    from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
    from muscle_redundancy.workflow import _finish_geometry

    posed = frames(1000)[::5]
    lengths = np.full((len(posed), 1), 0.3)
    lengths[7, 0] = np.nan
    geometry = MuscleGeometry(posed, ("soleus_r",), ("q",), lengths,
                              np.full((len(posed), 1, 1), 0.05))
    with pytest.raises(TrialInputError, match=r"'soleus_r' is NaN or infinite at time 0.035 s"):
        _finish_geometry(PendingMuscleAnalysis(geometry=geometry), "analysis", frames(1000))
