"""gait2392 walking, right leg, 5 DOFs, end to end from the shared OpenSim files (model, IK, ID,
precomputed MuscleAnalysis folder), as in De Groote et al. (2016).

* 43 muscles are selected automatically for hip_flexion_r, hip_adduction_r, hip_rotation_r,
  knee_angle_r and ankle_angle_r.
* Window 0.516-1.95 s as in the authors' example: the MuscleAnalysis starts at 0.51667 s (a
  60 Hz sample), so the start is clipped to it (within half a sample; a note says so). Padding
  is cut short at both ends, where the data end.
* Fiber-length bounds [0.2, 1.8] (the authors' v2.1 solver) instead of the paper's [0.4, 1.6]:
  with a slack tendon semimem_r's fiber reaches 0.37 optimal lengths in this MuscleAnalysis
  (1.21-1.64 s), so the paper's bounds contradict each other there, and a compliant-tendon
  problem with them is refused before the solve.
* F3 and F4 from both initial guesses (static optimization and arbitrary) with the
  TRAPEZOIDAL transcription (100 intervals), because Radau is slower here. Measured on 2 cores
  (2026-12-15, default uF weight): F3/SO 34 IPOPT iterations, 1.9 s; F3/arbitrary 27, 1.7 s;
  F4/SO 36, 2.4 s; F4/arbitrary 35, 2.0 s (2026-12-18, with F3's floor on the barrier
  decrease: F3/SO 30, F3/arbitrary 25; with F3's affine corrector from the hot start too:
  F3/SO 25). One Radau solve (degree 3; F3 from static optimization, 20 iterations; 26
  without the corrector, 37 with IPOPT's default sigma_min too, 57 with IPOPT's default
  barrier globalization too, 8.8 s then) checks that the transcriptions agree.
* The package's default weight 1e-3 on uF^2 against the paper's cost (weight 0), F3 from the
  arbitrary guess: the excitations differ by 6e-4 RMS and the cost by 0.05 %, while our
  optimum of the paper's cost has fiber velocities up to 2.9 vMmax (nearly inactive muscles)
  and took 49 IPOPT iterations against 27.
* The largest reserve torque is at hip_flexion_r at the last sample, 1.95 s, where the window
  meets the end of the data and cannot be padded (trapezoidal 1.11 N m, Radau 3.03 N m;
  0.79 N m with 50 ms at each end left out).
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solve import solve
from muscle_redundancy.workflow import fiber_length_warnings, load_trial

pytestmark = pytest.mark.slow

COORDS = ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r"]
CASES = [(f, g) for f in ("F3", "F4") for g in ("static-optimization", "arbitrary")]
BOUNDS = {"lower": 0.2, "upper": 1.8}


@pytest.fixture(scope="module")
def trial(shared_dir: Path, tmp_path_factory):
    d = shared_dir / "data" / "gait2392_walking"
    path = tmp_path_factory.mktemp("gait2392") / "gait2392.toml"
    path.write_text(
        f"name = 'gait2392_walking'\nmodel = '{d / 'subject1.osim'}'\n"
        f"motion = '{d / 'Walking_IK.mot'}'\nmoments = '{d / 'Walking_ID.sto'}'\n"
        f"muscle_analysis = '{d / 'muscle_analysis'}'\ncoordinates = {COORDS}\n"
        "window_s = [0.516, 1.95]\n"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_trial(TrialConfig.from_toml(path))


_solutions: dict = {}


def solved(trial, formulation, guess, transcription="trapezoidal", **changes):
    key = (formulation, guess, transcription, repr(sorted(changes.items())))
    if key not in _solutions:
        settings = Settings(
            formulation=formulation,
            initial_guess=guess,
            transcription=transcription,
            fiber_length_bounds=BOUNDS,
            **changes,
        )
        started = time.perf_counter()
        solution = solve(trial, settings, raise_on_failure=False)
        total = time.perf_counter() - started
        print(
            f"\ngait2392 {formulation} {transcription} from {guess}: {solution.status}, "
            f"{solution.iterations} iterations, IPOPT {solution.wall_time_s:.1f} s, total "
            f"{total:.1f} s, objective {solution.objective:.6g}, largest reserve torque "
            f"{solution.max_reserve_torque_Nm:.3f} N m"
        )
        _solutions[key] = solution
    return _solutions[key]


def test_43_muscles_selected_and_window_clipped(trial):
    assert len(trial.muscles) == 43
    assert all(name.endswith("_r") for name in trial.muscle_names)
    assert trial.window_s == pytest.approx((0.51666667, 1.95))
    assert any("clipped" in note for note in trial.metadata["notes"])
    assert trial.padded_window_s(5)[0] == pytest.approx((0.51666667, 1.95))


def test_paper_fiber_bounds_are_refused_before_the_solve(trial, shared_dir, tmp_path):
    import dataclasses

    from muscle_redundancy.io.config import TrialInputError
    from muscle_redundancy.workflow import solve_config

    notes = fiber_length_warnings(trial, Settings())
    assert len(notes) == 1 and notes[0].startswith("muscle 'semimem_r': at 1.4")
    assert not fiber_length_warnings(trial, Settings(fiber_length_bounds=BOUNDS))
    assert not fiber_length_warnings(trial, Settings(formulation="rigid"))  # no fiber bounds
    # only the (padded) window counts: the short fiber is outside 0.6-1.2 s
    assert not fiber_length_warnings(dataclasses.replace(trial, window_s=(0.6, 1.2)), Settings())
    d = shared_dir / "data" / "gait2392_walking"
    config = TrialConfig.from_dict(
        {
            "model": str(d / "subject1.osim"),
            "motion": str(d / "Walking_IK.mot"),
            "moments": str(d / "Walking_ID.sto"),
            "muscle_analysis": str(d / "muscle_analysis"),
            "coordinates": COORDS,
            "window_s": [0.516, 1.95],
        }
    )
    with pytest.raises(TrialInputError, match="bounds cannot both hold") as caught:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the window's start is clipped (said elsewhere)
            solve_config(config, output=tmp_path / "out")
    assert "'semimem_r'" in str(caught.value) and "fiber_length_bounds.lower" in str(caught.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("formulation,guess", CASES)
def test_converges(trial, formulation, guess):
    solution = solved(trial, formulation, guess)
    assert solution.converged, solution.status
    assert solution.max_moment_error_Nm < 1e-3
    assert len(solution.activations.columns) == 43


def test_formulations_and_guesses_agree(trial):
    solutions = {case: solved(trial, *case) for case in CASES}
    objectives = np.array([s.objective for s in solutions.values()])
    spread = (objectives.max() - objectives.min()) / objectives.min()
    reference = solutions[("F3", "static-optimization")]
    rms = {
        case: float(
            np.sqrt(np.mean((s.excitations.to_numpy() - reference.excitations.to_numpy()) ** 2))
        )
        for case, s in solutions.items()
    }
    largest = max(s.max_reserve_torque_Nm for s in solutions.values())
    reserves = reference.reserve_torques_Nm.abs()
    worst = reserves.max().idxmax()
    worst = f"{worst} at {reserves[worst].idxmax():.4g} s"
    print(
        f"\nobjectives {dict(zip(CASES, objectives.round(6), strict=True))}; relative spread "
        f"{spread:.2e}; excitation RMS vs F3/SO {rms}; largest reserve torque {largest:.3f} N m"
        f" ({worst})"
    )
    assert all(s.converged for s in solutions.values())
    assert spread < 0.01
    assert max(rms.values()) < 0.02


def test_radau_agrees_with_trapezoidal(trial):
    radau = solved(trial, "F3", "static-optimization", "radau")
    trapezoidal = solved(trial, "F3", "static-optimization")
    assert radau.converged, radau.status
    assert abs(radau.objective - trapezoidal.objective) / trapezoidal.objective < 0.01


def test_radau_hot_start_keeps_the_adaptive_barrier_and_the_optimum(trial):
    """F3's default barrier globalization (never-monotone-mode) against IPOPT's default
    (obj-constr-filter), Radau from the static-optimization guess, both with IPOPT's default
    sigma_min (1e-6; F3's own floor is the next test's) and no corrector (the test after).
    Measured (2026-12-17): 37 against 57 iterations, objectives 1.5428577 / 1.5428611. With
    IPOPT's default the barrier
    parameter falls to 1e-8.5 by iteration 20 while the dual infeasibility is still 0.35, the
    line search takes short steps, the monotone mode restarts from mu = 1e-2.7 at iteration 22
    and the solve starts over (bench/README.md, eighth session)."""
    default = solved(
        trial,
        "F3",
        "static-optimization",
        "radau",
        solver={"barrier_min_centering": 1e-6, "corrector": "none"},
    )
    ipopt_default = solved(
        trial,
        "F3",
        "static-optimization",
        "radau",
        solver={
            "barrier_globalization": "obj-constr-filter",
            "barrier_min_centering": 1e-6,
            "corrector": "none",
        },
    )
    assert default.converged and ipopt_default.converged, (default.status, ipopt_default.status)
    assert default.settings["solver"]["barrier_globalization"] == "auto"
    assert default.info["barrier_globalization"] == "never-monotone-mode"
    assert ipopt_default.info["barrier_globalization"] == "obj-constr-filter"
    assert default.iterations < ipopt_default.iterations
    assert abs(default.objective - ipopt_default.objective) / ipopt_default.objective < 1e-4
    difference = default.excitations.to_numpy() - ipopt_default.excitations.to_numpy()
    assert float(np.sqrt(np.mean(difference**2))) < 3e-3


def test_radau_hot_start_with_a_floor_on_the_barrier_decrease(trial):
    """F3's default floor on IPOPT's centering parameter (``barrier_min_centering`` auto:
    sigma_min 1e-4) against IPOPT's default 1e-6, Radau from the static-optimization guess,
    both without the corrector (the next test's). Measured (2026-12-18): 26 against 37
    iterations, objectives 1.5428611 / 1.5428577 (bench/README.md, ninth session): with 1e-6
    the quality function may take the barrier parameter down by six orders of magnitude in one
    step while the iterate is far from the optimum, and the line search then creeps."""
    default = solved(trial, "F3", "static-optimization", "radau", solver={"corrector": "none"})
    ipopt_default = solved(
        trial,
        "F3",
        "static-optimization",
        "radau",
        solver={"barrier_min_centering": 1e-6, "corrector": "none"},
    )
    assert default.converged and ipopt_default.converged, (default.status, ipopt_default.status)
    assert default.settings["solver"]["barrier_min_centering"] == "auto"
    assert default.info["barrier_min_centering"] == 1e-4
    assert ipopt_default.info["barrier_min_centering"] == 1e-6
    assert default.iterations < ipopt_default.iterations
    assert abs(default.objective - ipopt_default.objective) / ipopt_default.objective < 1e-4
    difference = default.excitations.to_numpy() - ipopt_default.excitations.to_numpy()
    assert float(np.sqrt(np.mean(difference**2))) < 3e-3


def test_radau_hot_start_with_the_affine_corrector(trial):
    """F3's default corrector from the static-optimization guess (``corrector`` auto: IPOPT's
    corrector_type affine, a second-order correction of each step towards zero
    complementarity) against none, Radau. Measured (2026-12-18, sixteenth session): 20 against
    26 iterations, objectives 1.5428610 / 1.5428611, excitations 1.2e-5 RMS apart (largest
    2.4e-4): the same optimum, within IPOPT's tolerance, in fewer steps."""
    default = solved(trial, "F3", "static-optimization", "radau")
    without = solved(trial, "F3", "static-optimization", "radau", solver={"corrector": "none"})
    assert default.converged and without.converged, (default.status, without.status)
    assert default.settings["solver"]["corrector"] == "auto"
    assert default.info["corrector"] == "affine" and without.info["corrector"] == "none"
    assert default.iterations < without.iterations
    assert abs(default.objective - without.objective) / without.objective < 1e-4
    difference = default.excitations.to_numpy() - without.excitations.to_numpy()
    assert float(np.sqrt(np.mean(difference**2))) < 1e-3
    assert float(np.abs(difference).max()) < 1e-2


@pytest.mark.parametrize("formulation", ["F3", "F4"])
def test_default_uF_weight_regularizes_without_moving_the_answer(trial, formulation):
    """The default weight 1e-3 on uF^2 (F3) or uv^2 (F4) against the paper's cost (0), from the
    arbitrary guess. Measured (2026-12-15): F3 excitations 6.4e-4 RMS apart, cost +0.05 %, 27
    against 49 iterations, largest |v~M| 1.04 against 2.87 (nearly inactive muscles, uF barely
    determined without the weight); F4 1.05e-3 RMS, +0.02 %, 35 against 48 iterations."""
    regularized = solved(trial, formulation, "arbitrary")
    paper = solved(trial, formulation, "arbitrary", extra_control_weight=0.0)
    assert regularized.settings["extra_control_weight"] == 1e-3
    assert regularized.converged and paper.converged, (regularized.status, paper.status)
    difference = regularized.excitations.to_numpy() - paper.excitations.to_numpy()
    rms = float(np.sqrt(np.mean(difference**2)))
    fastest = {
        name: float(s.fiber_velocities_normalized.abs().to_numpy().max())
        for name, s in (("regularized", regularized), ("paper", paper))
    }
    print(
        f"\n{formulation} uF/uv weight 1e-3 vs 0: excitation RMS difference {rms:.2e}, objectives "
        f"{regularized.objective:.6f} / {paper.objective:.6f}, iterations "
        f"{regularized.iterations} / {paper.iterations}, largest |v~M| {fastest}"
    )
    assert rms < 3e-3
    assert abs(regularized.objective - paper.objective) / paper.objective < 1e-3
    assert regularized.iterations < paper.iterations
    if formulation == "F3":  # F4 bounds v~M = uv to [-1, 1] either way
        assert fastest["regularized"] < 1.2
        assert fastest["paper"] > fastest["regularized"]
