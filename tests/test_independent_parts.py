"""A trial whose muscles form independent groups (two legs) is solved part by part."""

from __future__ import annotations

import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_example, two_leg_trial
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solve import solve


@pytest.fixture(scope="module")
def trials():
    one = make_example().trial
    return one, two_leg_trial(one)


def test_parts_are_the_legs(trials):
    one, two = trials
    assert one.independent_parts() == [one]
    parts = two.independent_parts()
    assert [p.coordinate_names for p in parts] == [
        ("hip_flexion_r", "knee_angle_r", "ankle_angle_r"),
        ("hip_flexion_l", "knee_angle_l", "ankle_angle_l"),
    ]
    assert all(name.endswith("_r") for name in parts[0].muscle_names)
    assert all(name.endswith("_l") for name in parts[1].muscle_names)
    np.testing.assert_array_equal(parts[1].moments_Nm, np.asarray(two.moments_Nm)[:, 3:])


def test_a_small_arm_across_the_parts_joins_them(trials):
    """A muscle with any arm about the other leg's coordinates links the legs: split, that arm
    would be dropped from the other leg's moment equation (a 9e-5 m arm at 1000 N is 0.09 N m,
    of the order of the reserves)."""
    from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
    from muscle_redundancy.problem.trial import Trial

    _, two = trials
    g = two.geometry
    arms = np.array(g.moment_arms_m)
    muscle = two.muscle_names.index(next(n for n in two.muscle_names if n.endswith("_r")))
    arms[:, muscle, two.coordinate_names.index("hip_flexion_l")] = 9e-5
    geometry = MuscleGeometry(g.time_s, g.muscle_names, g.coordinate_names, g.lengths_m, arms)
    linked = Trial(two.muscles, geometry, two.moments_Nm, two.window_s, two.name, two.metadata)
    assert linked.independent_parts() == [linked]
    assert len(linked.independent_parts(threshold_m=1e-4)) == 2  # what an explicit one ignores


@pytest.mark.parametrize("workers", [1, 2, "auto"])
def test_split_solution_equals_the_whole(trials, workers):
    _, two = trials
    settings = Settings(transcription="trapezoidal", mesh_intervals=50)
    whole = solve(two, settings.with_changes(split_independent_parts=False))
    split = solve(two, settings.with_changes(parallel_workers=workers))
    assert len(split.info["independent_parts"]) == 2
    assert list(split.activations.columns) == list(two.muscle_names)
    assert list(split.reserve_torques_Nm.columns) == list(two.coordinate_names)
    assert split.max_moment_error_Nm < 1e-6
    assert abs(split.objective - whole.objective) / whole.objective < 0.01
    difference = split.excitations.to_numpy() - whole.excitations.to_numpy()
    assert np.sqrt(np.mean(difference**2)) < 0.02


def test_number_of_workers(monkeypatch):
    from muscle_redundancy.parallelism import available_cpus
    from muscle_redundancy.solving import independent_parts
    from muscle_redundancy.solving.independent_parts import number_of_workers

    monkeypatch.setattr(independent_parts, "fork_is_safe", lambda: True)

    assert number_of_workers(1, 2) == 1
    assert number_of_workers(8, 2) == 2  # never more processes than parts
    assert number_of_workers("auto", 2) == min(2, available_cpus())
    assert number_of_workers("auto", 1) == 1
    assert Settings().parallel_workers == "auto"
    for bad in (0, 65, True, 2.5):
        with pytest.raises(ValueError, match="parallel_workers"):
            Settings(parallel_workers=bad)
    assert Settings(parallel_workers="3").parallel_workers == 3  # from the command line


def _warning_part(trial, settings):
    import warnings

    warnings.warn(f"part {trial} warned", UserWarning, stacklevel=1)
    return f"solved {trial}"


def test_warnings_of_parts_solved_in_processes_reach_the_caller(monkeypatch):
    from muscle_redundancy.solving import independent_parts

    monkeypatch.setattr(independent_parts, "_solve_part", _warning_part)
    monkeypatch.setattr(independent_parts, "fork_is_safe", lambda: True)
    with pytest.warns(UserWarning) as caught:
        results = independent_parts.solve_parts(["a", "b"], Settings(), workers=2)
    assert results == ["solved a", "solved b"]
    # (Python >= 3.12 may add its DeprecationWarning about forking this threaded test process)
    mine = sorted(str(w.message) for w in caught if issubclass(w.category, UserWarning))
    assert mine == ["part a warned", "part b warned"]


def test_auto_workers_stay_in_process_when_forking_is_unsafe():
    import threading

    from muscle_redundancy.solving.independent_parts import number_of_workers

    release = threading.Event()
    helper = threading.Thread(target=release.wait)
    helper.start()  # a threaded caller (Jupyter, a server): fork would copy one thread only
    try:
        assert number_of_workers("auto", 2) == 1
        assert number_of_workers(2, 2) == 2  # an explicit number is the user's choice
    finally:
        release.set()
        helper.join()


def test_unsplit_legs_are_separate_blocks_of_the_kkt_system(trials):
    """Solved as one NLP, the two legs still share no nonzero of the KKT matrix: a muscle enters
    only the moment rows of the coordinates it crosses (its moment arm is nonzero at some
    node), so MUMPS factorizes two independent blocks instead of coupling every muscle."""
    from scipy.sparse import coo_matrix, csgraph

    from muscle_redundancy.transcription.derivatives import derivative_options
    from muscle_redundancy.transcription.nlp import build_nlp

    _, two = trials
    settings = Settings(transcription="trapezoidal", mesh_intervals=20)
    problem = build_nlp(two, settings.with_changes(split_independent_parts=False))
    options = derivative_options(problem)
    jacobian = options["jac_g"].sparsity_out(1)
    hessian = options["hess_lag"].sparsity_out(0)
    n_w, n_g = jacobian.size2(), jacobian.size1()
    j_rows, j_cols = (np.array(v) for v in jacobian.get_triplet())
    h_rows, h_cols = (np.array(v) for v in hessian.get_triplet())
    rows, cols = np.r_[h_rows, j_rows + n_w], np.r_[h_cols, j_cols]
    kkt = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_w + n_g, n_w + n_g))
    n_blocks, _ = csgraph.connected_components(kkt + kkt.T, directed=False)
    assert n_blocks == 2

    # the moment rows hold the crossing muscles' tendon forces and the reserve, nothing else
    model, grid = problem.model, problem.grid
    crossing = np.any(problem.node_inputs.moment_arms_m != 0, axis=0)  # (M, K)
    assert 0 < crossing.sum() < crossing.size
    n_defect_rows = model.n_states * grid.state_matrix.shape[0]
    first_moment_row = n_defect_rows + model.n_extra * grid.n_collocated
    in_moment_rows = (j_rows >= first_moment_row) & (
        j_rows < first_moment_row + model.n_coordinates * grid.n_collocated
    )
    assert in_moment_rows.sum() == grid.n_collocated * (crossing.sum() + model.n_coordinates)
