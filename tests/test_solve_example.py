"""The built-in example solved by every formulation from both initial guesses (issue 2).

The example's moments come from a forward simulation of the same muscle model, so they are
producible by the muscles: every solve must match them with small reserves, and the four
formulations (which share one feasible set) must find the same optimum. They are solved with the
paper's cost (no uF / uv weight), so that F3 and F4 minimize the same cost as F1 and F2.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solution import SolverDidNotConverge
from muscle_redundancy.solving.solve import prepare, solve
from muscle_redundancy.solving.static_optimization import solve_static_optimization

FORMULATIONS = ("F1", "F2", "F3", "F4")
GUESSES = ("arbitrary", "static-optimization")


@pytest.fixture(scope="module")
def example():
    return make_example()


@pytest.fixture(scope="module")
def solutions(example):
    found = {}
    for formulation in FORMULATIONS:
        for guess in GUESSES:
            settings = Settings(
                formulation=formulation, initial_guess=guess, extra_control_weight=0.0
            )
            found[formulation, guess] = solve(example.trial, settings, raise_on_failure=False)
    return found


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("guess", GUESSES)
def test_every_formulation_converges_and_matches_the_moments(solutions, formulation, guess):
    solution = solutions[formulation, guess]
    assert solution.converged, solution.status
    assert solution.max_reserve_torque_Nm < 1.0
    assert solution.max_moment_error_Nm < 1e-4
    excitations = solution.excitations.to_numpy()
    assert excitations.min() >= -1e-8 and excitations.max() <= 1 + 1e-8


def test_formulations_and_guesses_agree(solutions):
    reference = solutions["F3", "static-optimization"]
    objectives = np.array([s.objective for s in solutions.values()])
    spread = (objectives.max() - objectives.min()) / objectives.min()
    assert spread < 0.02, {k: s.objective for k, s in solutions.items()}
    for key, solution in solutions.items():
        difference = solution.excitations.to_numpy() - reference.excitations.to_numpy()
        rms = float(np.sqrt(np.mean(difference**2)))
        assert rms < 0.02, (key, rms)


def test_tendon_forces_follow_the_simulated_ground_truth(example, solutions):
    solution = solutions["F3", "static-optimization"]
    for i, name in enumerate(example.trial.muscle_names):
        truth = np.interp(solution.time_s, example.trial.time_s, example.tendon_forces_N[:, i])
        found = solution.tendon_forces_N[name].to_numpy()
        # not the same (the truth is not minimal effort), but the same shape over the cycle
        assert np.corrcoef(truth, found)[0, 1] > 0.8, name


def test_static_optimization_limit(example):
    """With tau_a = tau_d = 5 ms and kT = 1000 the dynamic solution approaches static
    optimization (the paper: the RMS activation difference drops about tenfold)."""
    differences = {}
    for label, changes in (
        ("default", {}),
        (
            "limit",
            dict(
                activation_time_constant_s=0.005,
                deactivation_time_constant_s=0.005,
                tendon_stiffness=1000.0,
            ),
        ),
    ):
        settings = Settings(formulation="F3", activation_lower_bound=0.0, **changes)
        dynamic = solve(example.trial, settings)
        static = solve_static_optimization(example.trial, settings, time_s=dynamic.time_s)
        assert static.converged
        difference = dynamic.activations.to_numpy() - static.activations
        differences[label] = float(np.sqrt(np.mean(difference**2)))
    assert differences["limit"] < differences["default"] / 5, differences


def test_a_failed_solve_says_so(example, tmp_path):
    settings = Settings(formulation="F3", initial_guess="arbitrary", solver={"max_iterations": 3})
    with pytest.raises(SolverDidNotConverge, match="did not converge.*not a solution") as caught:
        solve(example.trial, settings)
    # the advice fits the status and the settings (here: the arbitrary guess)
    assert "iteration limit (3, settings.solver.max_iterations)" in str(caught.value)
    assert "static-optimization initial guess" in str(caught.value)
    solution = solve(example.trial, settings, raise_on_failure=False)
    assert not solution.converged
    assert "Maximum_Iterations" in solution.status
    folder = solution.write(tmp_path / "failed")
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["converged"] is False
    assert "converged=false" in (folder / "activations.sto").read_text()


def test_advice_after_a_failed_solve_fits_its_status_and_settings():
    from types import SimpleNamespace

    from muscle_redundancy.solving.solution import non_convergence_advice

    used = Settings().model_dump(mode="json")  # F3, static-optimization guess
    infeasible = non_convergence_advice(
        SimpleNamespace(status="Infeasible_Problem_Detected", settings=used)
    )
    assert "reserve_scale_Nm 150.0" in infeasible and "loosen the bounds" in infeasible
    # muscles at full activation with a slack tendon on a short fiber (gait2392_ultrasound's
    # gastrocnemii, paper curves): the advice names them and the curve, not the reserves
    held = {"med_gas_r": 1.0, "lat_gas_r": 0.999, "semimem_r": 0.8}
    infeasible = non_convergence_advice(SimpleNamespace(
        status="Infeasible_Problem_Detected", settings=used,
        info={"passive_force_cancelling_muscles": held}))
    assert "lat_gas_r, med_gas_r reach full activation" in infeasible
    assert "semimem_r" not in infeasible and "'paper' passive" in infeasible
    assert "curve_set = 'opensim'" in infeasible and "raise the reserves" not in infeasible
    # a solution of solve() (no workflow info): found in its own tables
    import pandas as pd

    times = pd.Index([0.0, 0.1, 0.2], name="time")
    last_iterate = SimpleNamespace(
        status="Infeasible_Problem_Detected", settings=used, info={},
        activations=pd.DataFrame({"med_gas_r": [0.2, 1.0, 0.99], "soleus_r": [0.3] * 3}, times),
        tendon_forces_normalized=pd.DataFrame({"med_gas_r": [0.0] * 3, "soleus_r": [0.5] * 3},
                                              times),
        fiber_lengths_normalized=pd.DataFrame({"med_gas_r": [0.4] * 3, "soleus_r": [1.0] * 3},
                                              times))
    infeasible = non_convergence_advice(last_iterate)
    assert "med_gas_r reach full activation" in infeasible and "soleus_r" not in infeasible
    below = {"semimem_r": 0.8}
    infeasible = non_convergence_advice(SimpleNamespace(
        status="Infeasible_Problem_Detected", settings=used,
        info={"passive_force_cancelling_muscles": below}))
    assert "raise the reserves" in infeasible
    other = non_convergence_advice(SimpleNamespace(status="Diverging_Iterates", settings=used))
    assert "F3" not in other and "static-optimization" not in other and "finer mesh" in other
    f4 = {**used, "formulation": "F4", "initial_guess": "arbitrary"}
    other = non_convergence_advice(SimpleNamespace(status="Diverging_Iterates", settings=f4))
    assert "formulation F3" in other and "static-optimization initial guess" in other
    so = non_convergence_advice(SimpleNamespace(
        status="Maximum_Iterations_Exceeded", settings=used, formulation="static-optimization"))
    assert "raise the reserves" in so and "--max-iterations" not in so and "mesh" not in so


def test_solution_files(solutions, tmp_path):
    from muscle_redundancy.io.storage import read_storage

    solution = solutions["F3", "static-optimization"]
    folder = solution.write(tmp_path / "out")
    table = read_storage(folder / "activations.sto")
    np.testing.assert_allclose(table.values, solution.activations.to_numpy(), rtol=1e-12)
    moco = read_storage(folder / "moco_solution.sto")
    np.testing.assert_allclose(
        moco.column("/forceset/soleus_r/activation"),
        solution.activations["soleus_r"].to_numpy(),
        rtol=1e-12,
    )
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["converged"] is True and summary["iterations"] == solution.iterations
    assert summary["settings"]["formulation"] == "F3"
    with pytest.raises(FileExistsError, match="already exists"):
        solution.write(folder)
    assert read_storage(folder / "activations.sto").values.shape == table.values.shape


@pytest.mark.parametrize("formulation", ["F1", "F2", "F3", "F4", "rigid"])
@pytest.mark.parametrize("transcription", ["radau", "trapezoidal"])
def test_node_hessian_equals_casadis_own(example, formulation, transcription):
    """The block-wise Hessian of the Lagrangian given to IPOPT equals the one CasADi derives
    from the whole NLP, at a random point with random multipliers."""
    import casadi as ca

    from muscle_redundancy.transcription.derivatives import hessian_of_lagrangian
    from muscle_redundancy.transcription.nlp import build_nlp

    settings = Settings(formulation=formulation, transcription=transcription, mesh_intervals=8)
    problem = build_nlp(example.trial, settings)
    ours = hessian_of_lagrangian(problem)
    solver = ca.nlpsol("reference", "ipopt", problem.nlp, {"print_time": False})
    theirs = solver.get_function("nlp_hess_l")
    rng = np.random.default_rng(1)
    lower = np.maximum(problem.lbw, -1)
    upper = np.minimum(problem.ubw, 1.5)
    w = lower + (upper - lower) * rng.uniform(0.3, 0.7, len(lower))
    lam_g = rng.normal(size=problem.nlp["g"].shape[0])
    a = np.array(ca.DM(ours(w, [], 0.7, lam_g)).full())
    b = np.array(ca.DM(theirs(w, [], 0.7, lam_g)).full())
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())


@pytest.mark.parametrize("formulation", ["F1", "F2", "F3", "F4", "rigid"])
@pytest.mark.parametrize("transcription", ["radau", "trapezoidal"])
@pytest.mark.parametrize("initial_activation", ["free", "equals-excitation"])
def test_node_jacobian_and_gradient_equal_casadis_own(
    example, formulation, transcription, initial_activation
):
    """The constraint Jacobian and cost gradient assembled from one node equal CasADi's own
    derivatives of the whole NLP (values and g, f alongside)."""
    import casadi as ca

    from muscle_redundancy.transcription.derivatives import (
        gradient_of_cost,
        jacobian_of_constraints,
    )
    from muscle_redundancy.transcription.nlp import build_nlp

    settings = Settings(
        formulation=formulation,
        transcription=transcription,
        mesh_intervals=8,
        initial_activation=initial_activation,
    )
    problem = build_nlp(example.trial, settings)
    assert problem.initial_activation_fixed == (initial_activation == "equals-excitation")
    solver = ca.nlpsol("reference", "ipopt", problem.nlp, {"print_time": False})
    rng = np.random.default_rng(3)
    lower, upper = np.maximum(problem.lbw, -1), np.minimum(problem.ubw, 1.5)
    w = lower + (upper - lower) * rng.uniform(0.3, 0.7, len(lower))
    g_ours, jac_ours = jacobian_of_constraints(problem)(w, [])
    g_theirs, jac_theirs = solver.get_function("nlp_jac_g")(w, [])
    jac_ours, jac_theirs = (np.array(ca.DM(j).full()) for j in (jac_ours, jac_theirs))
    np.testing.assert_allclose(jac_ours, jac_theirs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(g_ours), np.array(g_theirs), rtol=1e-12, atol=1e-12)
    f_ours, grad_ours = gradient_of_cost(problem)(w, [])
    f_theirs, grad_theirs = solver.get_function("nlp_grad_f")(w, [])
    assert float(f_ours) == pytest.approx(float(f_theirs), rel=1e-12)
    np.testing.assert_allclose(np.array(grad_ours), np.array(grad_theirs), rtol=1e-12, atol=1e-12)


def test_initial_activation_is_tied_to_excitation_when_the_data_leave_no_padding(example):
    """'auto': padded windows keep the paper's free initial state; a window that starts at
    the first data sample gets a(t0) = e(t0), so no force comes for free at t0."""
    from dataclasses import replace

    from muscle_redundancy.transcription.nlp import build_nlp

    settings = Settings(transcription="trapezoidal", mesh_intervals=40)
    assert not build_nlp(example.trial, settings).initial_activation_fixed
    unpadded = replace(example.trial, window_s=(float(example.trial.time_s[0]), 1.0))
    assert build_nlp(unpadded, settings).initial_activation_fixed
    # no padding asked for: nothing absorbs a free initial state either, so tied as well
    no_padding = settings.with_changes(padding_samples=0)
    assert build_nlp(example.trial, no_padding).initial_activation_fixed
    tied = solve(unpadded, settings)
    assert tied.info["initial_activation_tied"] is True
    first = tied.activations.index[0]
    np.testing.assert_allclose(tied.activations.loc[first], tied.excitations.loc[first], atol=1e-6)
    free = solve(unpadded, settings.with_changes(initial_activation="free"))
    # left free, the initial activation exceeds its excitation somewhere (force for free)
    assert free.info["initial_activation_tied"] is False
    gap = free.activations.iloc[0] - free.excitations.iloc[0]
    assert gap.max() > 0.01
    assert free.objective < tied.objective


def test_node_hessian_with_tied_initial_activation(example):
    import casadi as ca

    from muscle_redundancy.transcription.derivatives import hessian_of_lagrangian
    from muscle_redundancy.transcription.nlp import build_nlp

    settings = Settings(mesh_intervals=6, initial_activation="equals-excitation")
    problem = build_nlp(example.trial, settings)
    assert problem.initial_activation_fixed
    solver = ca.nlpsol("reference", "ipopt", problem.nlp, {"print_time": False})
    rng = np.random.default_rng(2)
    w = np.clip(rng.uniform(0.2, 0.8, len(problem.lbw)), problem.lbw, problem.ubw)
    lam_g = rng.normal(size=problem.nlp["g"].shape[0])
    a = np.array(ca.DM(hessian_of_lagrangian(problem)(w, [], 1.3, lam_g)).full())
    b = np.array(ca.DM(solver.get_function("nlp_hess_l")(w, [], 1.3, lam_g)).full())
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())


def test_escape_hatch_changed_problem_gets_casadis_hessian(example):
    """Changing the CasADi problem before solving is allowed: the block-wise Hessian is then
    not used (it would no longer be the Hessian of the changed problem)."""
    import casadi as ca

    from muscle_redundancy.solving.solve import prepare

    prepared = prepare(example.trial, Settings(transcription="trapezoidal", mesh_intervals=30))
    assert prepared.nlp.is_as_built()
    # an extra cost term on the first excitation
    prepared.nlp.nlp["f"] = prepared.nlp.nlp["f"] + 0.0 * ca.sumsqr(prepared.nlp.nlp["x"][0])
    assert not prepared.nlp.is_as_built()
    solution = prepared.solve()
    assert solution.converged


@pytest.mark.parametrize("formulation", ["F1", "F2", "F3", "F4"])
def test_other_state_bounds_hold_at_the_solution(solutions, formulation):
    """Every formulation keeps F~T in its bounds and l~M in its bounds (one feasible set),
    though each bounds only its own state directly."""
    solution = solutions[formulation, "static-optimization"]
    settings = Settings()
    forces = solution.tendon_forces_normalized.to_numpy()
    lengths = solution.fiber_lengths_normalized.to_numpy()
    assert forces.min() >= settings.tendon_force_bounds.lower - 1e-6
    assert forces.max() <= settings.tendon_force_bounds.upper + 1e-6
    assert lengths.min() >= settings.fiber_length_bounds.lower - 1e-6
    assert lengths.max() <= settings.fiber_length_bounds.upper + 1e-6


def test_static_optimization_newton_equals_ipopt(example, monkeypatch):
    """The vectorized dual Newton method and IPOPT on the stacked QP give the same optimum."""
    import muscle_redundancy.solving.static_optimization as so

    settings = Settings()
    newton = so.solve_static_optimization(example.trial, settings)
    monkeypatch.setattr(so, "_solve_frames_newton", lambda *a, **k: (None, None, False, "", 0))
    ipopt = so.solve_static_optimization(example.trial, settings)
    assert newton.converged and ipopt.converged
    np.testing.assert_allclose(newton.activations, ipopt.activations, atol=2e-4)
    np.testing.assert_allclose(newton.objective, ipopt.objective, rtol=1e-5)
    # the torque constraint holds and the bounds are respected
    assert newton.activations.min() >= 0 and newton.activations.max() <= 1
    assert np.abs(newton.reserve_controls).max() <= 1


def test_the_static_optimization_command_keeps_the_activation_lower_bound(example):
    """`mrs solve --static-optimization` bounds activations by [activation_lower_bound, 1], as
    the dynamic problem (and OpenSim's muscles) do: 0.01 by default, the paper's 0 on request.
    With [0, 1] the 3D walk's dorsiflexors came out 0.08 RMS from OpenSim's static optimization,
    which keeps every muscle at 0.01 or more (bench/README.md)."""
    from muscle_redundancy.solving.static_optimization import static_optimization_solution

    floor = static_optimization_solution(example.trial, Settings())
    paper = static_optimization_solution(example.trial, Settings(activation_lower_bound=0.0))
    assert floor.converged and paper.converged
    assert floor.activations.to_numpy().min() >= 0.01 - 1e-9
    assert paper.activations.to_numpy().min() < 0.005  # some muscles rest entirely
    assert floor.objective > paper.objective


def test_the_static_optimizations_objective_is_a_time_integral_like_the_dynamic_one(example):
    """summary.json's objective of a static optimization was the sum over its frames (88.8 on
    gait2392's 87 frames, against 1.5 for the dynamic solve of the same trial); now it is the
    trapezoidal rule over the frames' times, on the scale of the rigid-tendon dynamic optimum
    (here 0.109 against 0.130: the dynamic one pays for activation dynamics and its padding;
    the sum over the frames was about 60 times larger)."""
    from muscle_redundancy.solving.static_optimization import static_optimization_solution

    settings = Settings(formulation="rigid", transcription="trapezoidal", mesh_intervals=60)
    so = static_optimization_solution(example.trial, settings)
    a, reserves = so.activations.to_numpy(), so.reserve_torques_Nm.to_numpy()
    per_frame = (a**2).sum(axis=1) + settings.reserve_weight * (
        (reserves / settings.reserve_scale_Nm) ** 2).sum(axis=1)
    time = so.activations.index.to_numpy()
    assert so.objective == pytest.approx(float(np.trapezoid(per_frame, time)), rel=1e-12)
    assert so.info["objective_sum_over_frames"] == pytest.approx(per_frame.sum(), rel=1e-12)
    dynamic = solve(example.trial, settings)
    assert dynamic.converged
    assert 0.7 * dynamic.objective < so.objective < dynamic.objective
    assert so.settings["formulation"] == "static-optimization"  # not the unused setting's F3


def test_reserve_control_limit_bounds_the_reserves(example):
    """With 1 N m reserves (MocoInverse's) the reserves are capped at +-limit N m."""
    from muscle_redundancy.solving.static_optimization import solve_static_optimization

    tight = Settings(
        reserve_scale_Nm=1.0, reserve_weight=1.0, transcription="trapezoidal", mesh_intervals=30
    )
    loose = tight.with_changes(reserve_control_limit=1000.0)
    for settings, limit in ((tight, 1.0), (loose, 1000.0)):
        static = solve_static_optimization(example.trial, settings)
        assert static.converged
        assert np.abs(static.reserve_torques_Nm).max() <= limit + 1e-9
        dynamic = solve(example.trial, settings)
        assert dynamic.max_reserve_torque_Nm <= limit + 1e-6
        assert "ipopt_time_s" in dynamic.info and dynamic.info["ipopt_time_s"]


def test_the_padding_added_is_recorded_and_short_padding_is_noted(example):
    """The CLI notes an end padded by less than 50 ms: the data end there, or the padding's
    samples span less time (1 kHz data, 5 samples: 5 ms), with the samples that would do."""
    from dataclasses import replace

    from muscle_redundancy.transcription.nlp import build_nlp
    from muscle_redundancy.workflow import edge_notes

    settings = Settings(transcription="trapezoidal", mesh_intervals=40)
    assert build_nlp(example.trial, settings).padding_added_samples == (5, 5)
    step = example.trial.sample_interval_s
    longer = settings.with_changes(padding_min_s=8.5 * step)  # dense data: more samples
    assert build_nlp(example.trial, longer).padding_added_samples == (9, 9)
    assert build_nlp(example.trial, longer).padding_asked_samples == 9
    # 'auto' ties a(t0) = e(t0) when the data before the window hold less than the padding
    # asked for, which the minimum padding can raise: 7 samples are room for 5, not for 9
    seven_before = replace(example.trial, window_s=(float(example.trial.time_s[7]), 1.0))
    assert build_nlp(seven_before, settings).padding_added_samples[0] == 5
    assert not build_nlp(seven_before, settings).initial_activation_fixed
    assert build_nlp(seven_before, longer).padding_added_samples[0] == 7
    assert build_nlp(seven_before, longer).initial_activation_fixed
    unpadded = replace(example.trial, window_s=(float(example.trial.time_s[0]), 1.0))
    assert build_nlp(unpadded, settings).padding_added_samples == (0, 5)

    window = [0.5, 1.5]
    at_100_hz = {"window_s": window, "padded_window_s": [0.45, 1.55],
                 "padding_added_samples": [5, 5]}
    assert edge_notes(at_100_hz, 5) == []
    # the window's edge between samples: 41 ms of padding at 100 Hz is the paper's, not noted
    assert edge_notes(dict(at_100_hz, padded_window_s=[0.459, 1.541]), 5) == []
    at_1_khz = dict(at_100_hz, padded_window_s=[0.495, 1.505])
    (note,) = edge_notes(at_1_khz, 5)
    assert "padded by only 5 ms at its start and end" in note
    assert "settings.padding_samples = 50 (or padding_min_s = 0.05) pads 50 ms" in note
    data_end = dict(at_100_hz, padded_window_s=[0.5, 1.52], padding_added_samples=[0, 2])
    assert "at its start and end" not in edge_notes(  # 30 ms of the 50 asked for: enough
        dict(data_end, padded_window_s=[0.5, 1.53], padding_added_samples=[0, 3]), 5)[0]
    (note,) = edge_notes(data_end, 5)
    assert "could not be padded (fully) at its start and end (the data end there: " in note
    both = dict(at_100_hz, padded_window_s=[0.5, 1.505], padding_added_samples=[0, 5])
    first, second = edge_notes(both, 5)
    assert "at its start (the data end there: " in first and "5 ms at its end" in second
    assert edge_notes(at_1_khz, 0) == []  # no padding asked for, none noted
    assert edge_notes({"window_s": window, "padded_window_s": [0.495, 1.505]}, 5)  # older info
    # the largest reserve at an end the data leave unpadded: the one away from it is given too
    import pandas as pd

    times = np.linspace(0.5, 1.5, 11)
    reserves = pd.DataFrame({"hip": [0.2] * 10 + [3.0], "knee": [0.7] + [0.1] * 10},
                            index=pd.Index(times, name="time"))
    end_only = dict(at_100_hz, padded_window_s=[0.45, 1.5], padding_added_samples=[5, 0])
    (note,) = edge_notes(end_only, 5, reserves)
    assert "the largest reserve torque, 3 N m, lies there (away from it, 0.7 N m)" in note
    quiet = reserves.assign(hip=[0.2] * 11)  # the largest is away from the end: nothing added
    assert "largest reserve" not in edge_notes(end_only, 5, quiet)[0]


def test_ctrl_c_during_ipopt_is_an_interrupt_not_a_failed_solve(example, monkeypatch):
    """CasADi turns the KeyboardInterrupt raised inside IPOPT into a failed solve; the solve
    raises the interrupt again (the command line then exits 130 and writes nothing)."""
    import os
    import signal
    import threading

    import casadi as ca

    import muscle_redundancy.solving.solve as solve_module

    real_nlpsol = ca.nlpsol

    def nlpsol_then_ctrl_c(*args, **kwargs):
        solver = real_nlpsol(*args, **kwargs)

        def solve_and_interrupt(**inputs):
            timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
            timer.start()
            try:
                return solver(**inputs)
            finally:
                timer.cancel()

        return solve_and_interrupt

    monkeypatch.setattr(solve_module.ca, "nlpsol", nlpsol_then_ctrl_c)
    # long enough to be interrupted: fine mesh, a large iteration budget, a tight tolerance
    settings = Settings(formulation="F4", mesh_intervals=400, initial_guess="arbitrary",
                        solver={"tolerance": 1e-12, "max_iterations": 100000})
    # Python's own handler, as in a terminal (a process started in the background by a shell
    # without job control ignores SIGINT, and this process would never see the Ctrl-C)
    started_with = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt, match="interrupted while IPOPT was solving"):
            solve(example.trial, settings, raise_on_failure=False)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, started_with)


def test_a_failed_solve_crosses_process_boundaries(example):
    """SolverDidNotConverge pickles with its solution: multiprocessing.Pool's result thread
    died on unpickling it, and the pool hung."""
    import pickle

    settings = Settings(mesh_intervals=10, solver={"max_iterations": 2})
    with pytest.raises(SolverDidNotConverge) as caught:
        solve(example.trial, settings)
    back = pickle.loads(pickle.dumps(caught.value))
    assert isinstance(back, SolverDidNotConverge) and str(back) == str(caught.value)
    assert back.solution.converged is False and back.solution.iterations == 2


def test_a_prepared_problem_keeps_its_own_settings(example):
    """Changing the caller's Settings for the next case must not change a problem already
    prepared (its reserves were scaled by the new value: a 28 N m 'moment error')."""
    settings = Settings(mesh_intervals=10, transcription="trapezoidal")
    problem = prepare(example.trial, settings)
    settings.reserve_scale_Nm = 5.0
    settings.formulation = "F4"
    solution = problem.solve()
    assert solution.settings["reserve_scale_Nm"] == 150.0 and solution.formulation == "F3"
    assert solution.max_moment_error_Nm < 1e-6


def test_solver_settings_are_checked_on_assignment():
    from pydantic import ValidationError

    settings = Settings()
    with pytest.raises(ValidationError, match="max_iterations"):
        settings.solver.max_iterations = -3
    with pytest.raises(ValidationError, match="tolerance"):
        settings.solver.tolerance = "x"


def _with_moments(trial, moments):
    from muscle_redundancy.problem.trial import Trial

    return Trial(trial.muscles, trial.geometry, moments, trial.window_s, trial.name,
                 dict(trial.metadata))


def test_moments_out_of_reach_are_located_and_advised_on(example):
    """A one-frame spike of the knee moment made the hot start infeasible, then 2000 iterations
    (75 s) and the advice to raise the iteration limit. Now the static optimization says where
    the moment is out of reach, the advice after the failed solve starts from it, and moments
    beyond any tendon force the bounds allow (N mm for N m) are refused before solving."""
    from muscle_redundancy.input_checks import moments_beyond_any_reach
    from muscle_redundancy.solving.solution import non_convergence_advice
    from muscle_redundancy.solving.solve import prepare
    from muscle_redundancy.solving.static_optimization import solve_static_optimization

    trial = example.trial
    k, i = 1, len(trial.time_s) // 2
    spiked = trial.moments_Nm.copy()
    spiked[i, k] = 20 * np.abs(trial.moments_Nm[:, k]).max()
    spike = _with_moments(trial, spiked)
    so = solve_static_optimization(spike, Settings())
    assert not so.converged
    name = trial.coordinate_names[k]
    assert f"{name} {spiked[i, k]:.4g} N m at {trial.time_s[i]:g} s (reach" in so.unreachable
    assert all(c not in so.unreachable for c in trial.coordinate_names if c != name)
    settings = Settings(transcription="trapezoidal", mesh_intervals=20,
                        solver={"max_iterations": 15})
    with pytest.warns(UserWarning, match=f"beyond what the muscles .* {name} "):
        prepared = prepare(spike, settings)
    solution = prepared.solve(raise_on_failure=False)
    assert not solution.converged
    assert name in solution.info["initial_guess_static_optimization_failed"]
    # F3 then starts from the arbitrary guess: corrector auto leaves IPOPT's corrector off
    assert solution.info["corrector"] == "none"
    advice = non_convergence_advice(solution)
    assert advice.startswith("The rigid-tendon static optimization of the initial guess had "
                             "failed: the inverse-dynamics moments are beyond")
    assert "more iterations will not help" in advice and "raise it" not in advice
    # within reach: nothing located
    assert solve_static_optimization(trial, Settings()).unreachable == ""
    assert moments_beyond_any_reach(trial, Settings()) == []
    millimetres = moments_beyond_any_reach(_with_moments(trial, trial.moments_Nm * 1000),
                                           Settings())
    assert len(millimetres) == len(trial.coordinate_names)
    assert "greatest tendon force (3 x FM0" in millimetres[0]
    assert moments_beyond_any_reach(_with_moments(trial, trial.moments_Nm * 1000),
                                    Settings(formulation="rigid")) == []


def test_the_iteration_limit_is_for_the_whole_solve(example):
    """F3 trapezoidal, 30 intervals, hot start: 36 IPOPT iterations with the affine corrector,
    26 without (2026-12-18). With at most 31, the corrector's solve (solver.corrector auto)
    stops at the user's limit and is not solved again without the corrector (which would run
    past the limit: a user test saw 5 + 5 iterations reported as 5); with at most 40 it
    converges with the corrector."""
    from muscle_redundancy.solving.solution import non_convergence_advice

    settings = Settings(formulation="F3", transcription="trapezoidal", mesh_intervals=30,
                        solver={"max_iterations": 31})
    limited = solve(example.trial, settings, raise_on_failure=False)
    assert not limited.converged and limited.status == "Maximum_Iterations_Exceeded"
    assert limited.info["corrector"] == "affine" and "corrector_retry" not in limited.info
    assert limited.iterations == 31
    assert "Maximum Number of Iterations Exceeded" in limited.ipopt_log
    assert "solved again without the corrector" not in limited.ipopt_log
    assert "iteration limit (31, settings.solver.max_iterations)" in non_convergence_advice(
        limited)
    enough = solve(example.trial, settings.with_changes(solver={"max_iterations": 40}))
    assert enough.converged and enough.info["corrector"] == "affine"
    assert "corrector_retry" not in enough.info


def test_a_solve_from_python_carries_and_says_its_notes(example, tmp_path):
    """A user test: from Python, solve() and solution.write() kept none of the notes mrs solve
    prints (the model's tendon strains it does not use, reserves carrying a share of a moment,
    ...), and summary.json had no input_notes or solution_notes. Now solve(), prepare().solve()
    and the static optimization put them on the solution (solution.notes) and say them as
    warnings; write() keeps them."""
    import dataclasses
    import warnings

    from muscle_redundancy.solving.solution_notes import SolutionNote
    from muscle_redundancy.solving.static_optimization import static_optimization_solution

    trial = example.trial
    weak = dataclasses.replace(
        trial,
        muscles=tuple(m.with_changes(max_isometric_force_N=0.3 * m.max_isometric_force_N)
                      for m in trial.muscles),
        metadata={**trial.metadata, "notes": ["an input note"], "model": "m.osim",
                  "model_tendon_strains": {m.name: 0.1 for m in trial.muscles}},
    )
    settings = Settings(formulation="F3", transcription="trapezoidal", mesh_intervals=30)
    solutions = []
    for run in (lambda: solve(weak, settings), lambda: prepare(weak, settings).solve(),
                lambda: static_optimization_solution(weak, settings)):
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            solution = run()
        solutions.append(solution)
        strains = "gives tendon strains at maximum isometric force of 0.1"
        reserves = [n for n in solution.notes if n.startswith("the reserve torque of")]
        assert len(reserves) >= 2, solution.notes
        assert solution.info["solution_notes"] == reserves
        said = [(w.category, str(w.message)) for w in said]
        assert [(SolutionNote, n) for n in reserves] == [s for s in said if s[0] is SolutionNote]
        if solution.formulation == "static-optimization":  # rigid: no tendon strain used
            assert solution.info["input_notes"] == ["an input note"]
            continue
        (strain_note,) = [n for n in solution.info["input_notes"] if strains in n]
        assert solution.info["input_notes"] == ["an input note", strain_note]
        assert (UserWarning, strain_note) in said
        assert ("an input note" not in [message for _, message in said])  # said when loaded
    solutions[0].write(tmp_path / "results")
    summary = json.loads((tmp_path / "results" / "summary.json").read_text())
    assert summary["input_notes"] + summary["solution_notes"] == solutions[0].notes
    assert weak.metadata["notes"] == ["an input note"]  # the trial's own list is left as it was
