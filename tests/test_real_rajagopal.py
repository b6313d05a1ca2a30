"""Rajagopal 3D walking (80 muscles, both legs, function-based paths) against MocoInverse.

Settings chosen to match the MocoInverse reference runs (see shared docs/peers.md): OpenSim's
DeGrooteFregly2016 curves, passive fiber force ignored, active force-length width x1.5, mesh
interval 0.02 s, no padding, cost sum(e^2) + sum(eT^2) on 1 N m reserves (reserve_scale_Nm=1,
reserve_weight=1), inputs unfiltered (Moco uses the kinematics as given); for the compliant
(F3, all muscles) run extra_control_weight=1 on uF^2, i.e. 0.01 (dF~T/dt)^2 since
dF~T/dt = 10 uF, like MocoInverse's 0.01 weight on the tendon-force derivatives. Differences that
remain: Moco enforces the full multibody dynamics (our ID moments come from id_walk.sto),
Hermite-Simpson vs our trapezoidal transcription, and its limited-memory Hessian with tolerance
1e-3, and the initial state: MocoInverse constrains a(t0) = e(t0), while here (as in the paper)
the initial state is free, so with no padding the rigid-tendon solution starts with activations
up to 1 at t0 that decay within ~50 ms (activation there costs nothing). The comparison is
therefore printed over the whole window and over the window without its first 50 ms
(the paper's "initial states affect about 50 ms"), and asserted on the latter.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.io.storage import read_storage
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solve import solve
from muscle_redundancy.workflow import load_trial

pytestmark = [pytest.mark.slow]

SIDES = ("r", "l")
COORDS = [
    f"{c}_{s}"
    for s in SIDES
    for c in ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")
]
MAIN = [
    f"{m}_{s}"
    for s in SIDES
    for m in (
        "soleus",
        "gasmed",
        "gaslat",
        "tibant",
        "vaslat",
        "vasmed",
        "vasint",
        "recfem",
        "bflh",
        "semimem",
        "glmax1",
        "glmax2",
        "glmed1",
        "glmed2",
        "iliacus",
        "psoas",
    )
]
MOCO = {
    "rigid": "walk3d_rigid_fbp_mesh0.02_solution.sto",
    "F3": "walk3d_compliant_all_fbp_mesh0.02_solution.sto",
}
SETTINGS = dict(
    curve_set="opensim",
    ignore_passive_fiber_force=True,
    active_force_width_scale=1.5,
    mesh_interval_s=0.02,
    padding_samples=0,
    reserve_scale_Nm=1.0,
    reserve_weight=1.0,
    reserve_control_limit=1000.0,  # Moco's reserves are unbounded
    transcription="trapezoidal",
)


def _config(shared_dir: Path, folder: Path, extra: str = "") -> TrialConfig:
    d = shared_dir / "data" / "rajagopal_walking_3d"
    path = folder / "walk3d.toml"
    path.write_text(
        f"name = 'rajagopal_walk3d'\nmodel = '{d / 'subject_walk_scaled.osim'}'\n"
        f"motion = '{d / 'coordinates_assembled.sto'}'\nmoments = '{d / 'id_walk.sto'}'\n"
        f"function_based_paths = '{d / 'subject_walk_scaled_FunctionBasedPathSet.xml'}'\n"
        f"coordinates = {COORDS}\nwindow_s = [0.48, 1.61]\ncache_dir = '{folder / 'cache'}'\n"
        f"{extra}[filter]\nenabled = false\n"
    )
    return TrialConfig.from_toml(path)


def _load(config: TrialConfig):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_trial(config)


@pytest.fixture(scope="module")
def trial(shared_dir: Path, tmp_path_factory):
    """The trial as users get it: its polynomial function-based paths evaluated here."""
    return _load(_config(shared_dir, tmp_path_factory.mktemp("rajagopal")))


def test_all_80_muscles_span_the_leg_coordinates(trial):
    assert len(trial.muscles) == 80
    assert trial.metadata["geometry_source"].startswith("function-based paths")
    assert trial.metadata["muscle_analysis_posed"]["every_kth_frame"] == 1


def _common_frames(a, b):
    return np.intersect1d(np.round(a.time_s, 9), np.round(b.time_s, 9), return_indices=True)


def test_function_based_paths_evaluated_here_equal_opensims(
    trial, shared_dir, tmp_path, opensim_required
):
    """OpenSim's muscle analysis of the same paths, posing every frame, gives the lengths and
    moment arms evaluated here to rounding, for all 80 muscles about the 10 coordinates."""
    opensim = _load(
        _config(
            shared_dir,
            tmp_path,
            "function_based_paths_evaluation = 'opensim'\nmuscle_analysis_max_rate_hz = false\n",
        )
    )
    assert opensim.metadata["geometry_source"].startswith("muscle analysis (OpenSim)")
    assert trial.muscle_names == opensim.muscle_names
    ours, theirs = trial.geometry, opensim.geometry
    np.testing.assert_allclose(ours.time_s, theirs.time_s, rtol=0, atol=1e-12)
    assert np.abs(ours.lengths_m - theirs.lengths_m).max() < 1e-12
    assert np.abs(ours.moment_arms_m - theirs.moment_arms_m).max() < 1e-12
    assert np.abs(ours.moment_arms_m).max() > 0.05  # the comparison is not of zeros


def test_strided_windowed_analysis_equals_posing_every_frame(
    trial, shared_dir, tmp_path, opensim_required
):
    """OpenSim's default analysis of this 1 kHz motion poses every 5th frame of the window (plus
    a margin) and splines the rest: within a micrometre of the paths at every frame (evaluated
    here). (Unfiltered, so neither covers the frames far outside the window.)"""
    strided = _load(_config(shared_dir, tmp_path, "function_based_paths_evaluation = 'opensim'\n"))
    assert strided.metadata["muscle_analysis_posed"]["every_kth_frame"] == 5
    assert trial.muscle_names == strided.muscle_names
    assert trial.window_s == strided.window_s
    splined, exact = strided.geometry, trial.geometry
    assert np.diff(splined.time_s).max() == pytest.approx(0.001, abs=1e-9)  # every frame
    for geometry in (splined, exact):  # both cover the window, not the whole 0.45-1.799 s file
        assert geometry.time_s[0] <= trial.window_s[0] and geometry.time_s[-1] >= trial.window_s[1]
        assert geometry.time_s[-1] < 1.75
    both, in_splined, in_exact = _common_frames(splined, exact)
    assert len(both) == len(exact.time_s)
    assert np.abs(splined.lengths_m[in_splined] - exact.lengths_m[in_exact]).max() < 5e-7
    assert np.abs(splined.moment_arms_m[in_splined] - exact.moment_arms_m[in_exact]).max() < 5e-7


EDGE_S = 0.05


def compare(solution, reference_path: Path, skip_s: float = 0.0) -> dict:
    ref = read_storage(reference_path)
    keep = ref.time_s >= ref.time_s[0] + skip_s - 1e-9
    t = ref.time_s[keep]
    ours_t = solution.activations.index.to_numpy()
    out = {}
    for muscle in MAIN:
        theirs = ref.column(f"/forceset/{muscle}/activation")[keep]
        ours = np.interp(t, ours_t, solution.activations[muscle].to_numpy())
        out[muscle] = (
            float(np.sqrt(np.mean((ours - theirs) ** 2))),
            float(ours.max() - theirs.max()),
            float(theirs.max()),
        )
    return out


@pytest.mark.parametrize("formulation", ["rigid", "F3"])
def test_agrees_with_mocoinverse(trial, shared_dir, formulation):
    extra = {"extra_control_weight": 1.0} if formulation != "rigid" else {}
    settings = Settings(formulation=formulation, **SETTINGS, **extra)
    started = time.perf_counter()
    solution = solve(trial, settings, raise_on_failure=False)
    total = time.perf_counter() - started
    assert solution.converged, solution.status
    reference = shared_dir / "reference" / "mocoinverse" / MOCO[formulation]
    print(
        f"\nRajagopal {formulation} trapezoidal: {solution.iterations} iterations, IPOPT "
        f"{solution.wall_time_s:.1f} s, total {total:.1f} s, objective "
        f"{solution.objective:.4f}, largest reserve {solution.max_reserve_torque_Nm:.2f} N m"
    )
    for skip in (0.0, EDGE_S):
        result = compare(solution, reference, skip)
        rms = np.array([v[0] for v in result.values()])
        peak = np.array([v[1] for v in result.values()])
        print(
            f"activation vs MocoInverse ({MOCO[formulation]}), {len(MAIN)} main muscles, "
            f"first {skip * 1000:.0f} ms left out: RMS median {np.median(rms):.3f}, max "
            f"{rms.max():.3f}; |peak difference| median {np.median(np.abs(peak)):.3f}, max "
            f"{np.abs(peak).max():.3f}"
        )
    for muscle, (r, p, ref_peak) in result.items():
        print(f"  {muscle:10s} RMS {r:.3f}  peak ours-Moco {p:+.3f} (Moco {ref_peak:.3f})")
    # asserted without the first 50 ms (free initial state here, a(t0) = e(t0) in Moco)
    assert np.median(rms) < 0.03
    assert rms.max() < 0.06
    assert np.abs(peak).max() < 0.15


def test_a_short_window_the_corrector_cycles_on_is_solved_without_it(trial):
    """The left leg, F3 trapezoidal with the package defaults on 0.6-1.0 s: with IPOPT's affine
    corrector the iterates cycle at the optimum (period 3, constraint violation 6e-4 to 2e-3)
    until the iteration limit; without it IPOPT converged in 69 iterations (2026-12-18,
    bench/README.md, sixteenth session; 56 with F3's barrier floor, seventeenth).
    solver.corrector auto solves again without it; the stall guard stops the cycling solve
    after 50 iterations without a decade's fall in its constraint violation (52 iterations,
    2026-12-18), not at the limit of 2000."""
    import dataclasses

    left = next(p for p in trial.independent_parts() if "knee_angle_l" in p.coordinate_names)
    window = dataclasses.replace(left, window_s=(0.6, 1.0))
    solution = solve(window, Settings(formulation="F3", transcription="trapezoidal"),
                     raise_on_failure=False)
    assert solution.converged, solution.status
    assert solution.info["corrector"] == "none"
    note = solution.info["corrector_retry"]
    stopped_after = int(note.split("was stopped after ")[1].split(" iterations")[0])
    assert 50 <= stopped_after < 100, note
    assert "its constraint violation had not fallen below" in note
    assert f"iterations ({solution.iterations} in all)" in note
