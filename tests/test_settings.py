"""Settings: the paper's defaults (method.md 1.1, 1.4-1.8; one departure, the uF / uv weight)
and refusal of wrong values."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from muscle_redundancy.problem.formulation import Formulation
from muscle_redundancy.problem.settings import Bounds, Settings, SolverSettings


def test_defaults_are_the_papers_but_the_uF_weight():
    s = Settings()
    assert s.activation_time_constant_s == 0.015
    assert s.deactivation_time_constant_s == 0.060
    assert s.activation_smoothing == 0.1
    assert s.activation_lower_bound == 0.01
    assert (s.tendon_force_bounds.lower, s.tendon_force_bounds.upper) == (0.0, 3.0)
    assert (s.fiber_length_bounds.lower, s.fiber_length_bounds.upper) == (0.4, 1.6)
    assert (s.tendon_force_control_bounds.lower, s.tendon_force_control_bounds.upper) == (-50, 50)
    assert (s.fiber_velocity_bounds.lower, s.fiber_velocity_bounds.upper) == (-1.0, 1.0)
    assert s.reserve_weight == 1000.0
    assert s.reserve_scale_Nm == 150.0
    assert s.extra_control_weight == 1e-3  # a regularization; the paper has 0, v2.1 0.01
    assert s.solver.tolerance == 1e-6
    assert s.solver.max_iterations == 2000
    assert s.solver.hessian == "exact"
    assert s.padding_samples == 5 and s.padding_min_s == 0.05
    assert s.transcription == "radau"
    assert s.radau_degree == 3
    assert s.curve_set == "paper"
    assert s.number_of_intervals(1.4) == 100  # 100 in total, not per second
    assert s.number_of_intervals(3.0) == 100


def test_padding_is_five_samples_and_at_least_50_ms():
    s = Settings()
    assert s.padding_samples_for(1 / 60) == 5  # 83 ms: the paper's padding unchanged
    assert s.padding_samples_for(0.01) == 5  # exactly 50 ms
    assert s.padding_samples_for(1 / 120) == 6
    assert s.padding_samples_for(0.001) == 50  # 1 kHz: 50 ms, not 5
    assert s.with_changes(padding_samples=80).padding_samples_for(0.001) == 80
    assert s.with_changes(padding_min_s=0.0).padding_samples_for(0.001) == 5
    assert s.with_changes(padding_samples=0).padding_samples_for(0.001) == 0  # none asked
    assert s.padding_samples_for(0.0) == 5  # a single sample: no step to go by


def test_interval_length_setting():
    s = Settings(mesh_interval_s=0.02)
    assert s.number_of_intervals(1.0) == 50
    assert s.number_of_intervals(0.01) == 2  # never fewer than two
    assert Settings(mesh_intervals=37).number_of_intervals(5.0) == 37


def _message(excinfo) -> str:
    return str(excinfo.value)


def test_unknown_formulation_lists_the_valid_ones():
    with pytest.raises(ValidationError) as excinfo:
        Settings(formulation="F5")
    message = _message(excinfo)
    assert "unknown formulation 'F5'" in message
    for valid in ("F1", "F2", "F3", "F4", "rigid"):
        assert valid in message


@pytest.mark.parametrize("formulation", ["F1", "F2"])
def test_explicit_formulations_refuse_zero_activation(formulation):
    with pytest.raises(ValidationError) as excinfo:
        Settings(formulation=formulation, activation_lower_bound=0.0)
    message = _message(excinfo)
    assert "divides by the activation" in message
    assert "use F3, F4 or rigid for a lower bound of 0" in message


@pytest.mark.parametrize("formulation", ["F3", "F4", "rigid"])
def test_other_formulations_accept_zero_activation(formulation):
    assert Settings(formulation=formulation, activation_lower_bound=0.0).activation_lower_bound == 0


def test_refused_assignment_leaves_the_settings_unchanged():
    s = Settings(activation_lower_bound=0.0)
    with pytest.raises(ValidationError, match="divides by the activation"):
        s.formulation = "F1"
    assert s.formulation is Formulation.TENDON_FORCE_IMPLICIT
    with pytest.raises(ValidationError, match="not both"):
        Settings(mesh_intervals=10).mesh_interval_s = 0.01
    s = Settings(mesh_intervals=10)
    with pytest.raises(ValidationError):
        s.mesh_interval_s = 0.01
    assert s.mesh_interval_s is None
    s.formulation = "4"  # a valid assignment goes through, aliases too
    assert s.formulation is Formulation.FIBER_LENGTH_IMPLICIT


def test_one_mesh_interval_refused():
    with pytest.raises(ValidationError) as excinfo:
        Settings(mesh_intervals=1)
    assert "mesh_intervals" in _message(excinfo)
    assert "greater than or equal to 2" in _message(excinfo)


def test_both_mesh_settings_refused():
    with pytest.raises(ValidationError, match="either mesh_intervals or mesh_interval_s"):
        Settings(mesh_intervals=50, mesh_interval_s=0.01)


@pytest.mark.parametrize(
    "field",
    [
        "tendon_force_bounds",
        "fiber_length_bounds",
        "tendon_force_control_bounds",
        "fiber_velocity_bounds",
    ],
)
def test_inverted_bounds_refused(field):
    with pytest.raises(ValidationError) as excinfo:
        Settings(**{field: {"lower": 1.2, "upper": 0.9}})
    assert field in _message(excinfo)
    assert "must be below upper bound" in _message(excinfo)


BOUNDS_SETTINGS = [name for name, f in Settings.model_fields.items() if f.annotation is Bounds]


def test_every_bounds_setting_takes_a_partial_table():
    from muscle_redundancy.problem.settings import BOUNDS_FIELDS

    assert len(BOUNDS_SETTINGS) == 4 and set(BOUNDS_SETTINGS) == set(BOUNDS_FIELDS)


@pytest.mark.parametrize("field", BOUNDS_SETTINGS)
def test_a_bound_not_given_keeps_the_settings_default(field):
    """fiber_length_bounds = { lower = 0.2 } (the README's advice) was refused: 'upper: required
    field is missing', while with_changes and --set merged it with the default."""
    default = Settings.model_fields[field].get_default(call_default_factory=True)
    middle = (default.lower + default.upper) / 2
    given_lower = Settings(**{field: {"lower": middle}})
    assert getattr(given_lower, field) == Bounds(lower=middle, upper=default.upper)
    given_upper = Settings(**{field: {"upper": middle}})
    assert getattr(given_upper, field) == Bounds(lower=default.lower, upper=middle)
    assert given_lower == Settings().with_changes(**{field: {"lower": middle}})
    assigned = Settings()
    setattr(assigned, field, {"upper": middle})
    assert getattr(assigned, field) == Bounds(lower=default.lower, upper=middle)


def test_a_partial_bounds_table_in_a_configuration_file(tmp_path):
    from muscle_redundancy.io.config import TrialConfig

    head = 'model = "m.osim"\nmotion = "ik.mot"\nmoments = "id.sto"\ncoordinates = ["knee"]\n'
    for table in (
        "[settings]\nfiber_length_bounds.lower = 0.2\n",
        "[settings]\nfiber_length_bounds = { lower = 0.2 }\n",
    ):
        path = tmp_path / "fb2.toml"
        path.write_text(head + table)
        bounds = TrialConfig.from_toml(path).settings.fiber_length_bounds
        assert (bounds.lower, bounds.upper) == (0.2, 1.6)


def test_a_partial_bound_beyond_the_default_other_side_says_so():
    with pytest.raises(ValidationError) as excinfo:
        Settings(fiber_length_bounds={"lower": 1.7})
    message = _message(excinfo)
    assert "fiber_length_bounds" in message
    assert "lower bound 1.7 must be below upper bound 1.6" in message
    assert "the default upper bound" in message and "give upper too" in message
    with pytest.raises(ValidationError, match="give lower too"):
        Settings(tendon_force_control_bounds={"upper": -60.0})
    with pytest.raises(ValidationError, match="Extra inputs"):
        Settings(fiber_length_bounds={"lowr": 0.3})


def test_equal_bounds_refused():
    with pytest.raises(ValidationError, match="must be below"):
        Bounds(lower=1.0, upper=1.0)


def test_unknown_field_refused():
    with pytest.raises(ValidationError) as excinfo:
        Settings(mesh_interval=0.01)
    assert "mesh_interval" in _message(excinfo)
    assert "Extra inputs are not permitted" in _message(excinfo)
    with pytest.raises(ValidationError, match="Extra inputs"):
        SolverSettings(tol=1e-8)
    with pytest.raises(ValidationError, match="Extra inputs"):
        Settings(tendon_force_bounds={"lower": 0.0, "upper": 3.0, "hi": 4.0})


@pytest.mark.parametrize(
    "field", ["activation_time_constant_s", "deactivation_time_constant_s", "activation_smoothing"]
)
def test_nonpositive_time_constants_refused(field):
    for value in (-0.01, 0.0):
        with pytest.raises(ValidationError) as excinfo:
            Settings(**{field: value})
        assert field in _message(excinfo)
        assert "greater than 0" in _message(excinfo)


@pytest.mark.parametrize("lower", [0.15, 0.1495, 0.1, -0.2])
def test_fiber_length_lower_bound_at_the_pole_refused(lower):
    with pytest.raises(ValidationError) as excinfo:
        Settings(fiber_length_bounds={"lower": lower, "upper": 1.6})
    assert "pole" in _message(excinfo)
    assert "0.15" in _message(excinfo)


def test_fiber_length_lower_bound_just_above_the_pole_accepted():
    assert (
        Settings(fiber_length_bounds={"lower": 0.2, "upper": 1.8}).fiber_length_bounds.lower == 0.2
    )


def test_negative_tendon_force_lower_bound_refused():
    with pytest.raises(ValidationError, match="only pulls"):
        Settings(tendon_force_bounds={"lower": -0.1, "upper": 3.0})


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"radau_degree": 0}, "radau_degree"),
        ({"transcription": "euler"}, "transcription"),
        ({"curve_set": "thelen"}, "curve_set"),
        ({"activation_lower_bound": -0.01}, "activation_lower_bound"),
        ({"activation_lower_bound": 1.0}, "activation_lower_bound"),
        ({"reserve_scale_Nm": 0.0}, "reserve_scale_Nm"),
        ({"reserve_weight": -1.0}, "reserve_weight"),
        ({"active_force_width_scale": 0.9}, "active_force_width_scale"),
        ({"padding_samples": -1}, "padding_samples"),
        ({"solver": {"tolerance": 0.0}}, "tolerance"),
        ({"solver": {"max_iterations": 0}}, "max_iterations"),
        ({"solver": {"linear_solver": "pardiso"}}, "linear_solver"),
    ],
)
def test_other_wrong_values_refused(kwargs, field):
    with pytest.raises(ValidationError) as excinfo:
        Settings(**kwargs)
    assert field in _message(excinfo)


@pytest.mark.parametrize(
    "alias, expected",
    [
        ("1", Formulation.TENDON_FORCE_EXPLICIT),
        ("2", Formulation.FIBER_LENGTH_EXPLICIT),
        ("3", Formulation.TENDON_FORCE_IMPLICIT),
        ("4", Formulation.FIBER_LENGTH_IMPLICIT),
        ("f3", Formulation.TENDON_FORCE_IMPLICIT),
        (" F2 ", Formulation.FIBER_LENGTH_EXPLICIT),
        ("F4", Formulation.FIBER_LENGTH_IMPLICIT),
        ("rigid", Formulation.RIGID_TENDON),
        ("rigid-tendon", Formulation.RIGID_TENDON),
        ("RIGID", Formulation.RIGID_TENDON),
        (Formulation.TENDON_FORCE_EXPLICIT, Formulation.TENDON_FORCE_EXPLICIT),
    ],
)
def test_formulation_aliases(alias, expected):
    assert Settings(formulation=alias).formulation is expected


def test_default_formulation_is_f3():
    assert Settings().formulation is Formulation.TENDON_FORCE_IMPLICIT


def test_with_changes_validates_and_copies():
    s = Settings()
    t = s.with_changes(formulation="2", mesh_intervals=40)
    assert t.formulation is Formulation.FIBER_LENGTH_EXPLICIT
    assert t.mesh_intervals == 40
    assert s.formulation is Formulation.TENDON_FORCE_IMPLICIT and s.mesh_intervals is None
    assert t.tendon_force_bounds == s.tendon_force_bounds
    with pytest.raises(ValidationError, match="divides by the activation"):
        s.with_changes(formulation="F1", activation_lower_bound=0.0)
    with pytest.raises(ValidationError, match="Extra inputs"):
        s.with_changes(bogus=1)


def test_with_changes_changes_a_section_key_by_key():
    """A section given as a dict changes only the keys it names (a scripting user's sweep lost
    its tolerance when changing the iteration limit); an object replaces the whole section."""
    s = Settings().with_changes(solver={"tolerance": 1e-4, "options": {"print_level": 3}},
                                fiber_length_bounds={"lower": 0.3, "upper": 1.8})
    t = s.with_changes(solver={"max_iterations": 50}, fiber_length_bounds={"upper": 1.7})
    assert (t.solver.tolerance, t.solver.max_iterations) == (1e-4, 50)
    assert t.solver.options == {"print_level": 3}
    assert (t.fiber_length_bounds.lower, t.fiber_length_bounds.upper) == (0.3, 1.7)
    u = t.with_changes(solver={"options": {"max_wall_time": 5.0}})
    assert u.solver.options == {"print_level": 3, "max_wall_time": 5.0}
    assert s.solver.max_iterations == 2000 and s.solver.options == {"print_level": 3}  # unchanged
    assert u.with_changes(solver={"options": {}}).solver.options == {}  # empty: cleared
    kept = u.with_changes(solver={})  # an empty section of fixed fields changes nothing
    assert (kept.solver.tolerance, kept.solver.options) == (1e-4, u.solver.options)
    whole = u.with_changes(solver=SolverSettings(max_iterations=10))
    assert (whole.solver.tolerance, whole.solver.options) == (1e-6, {})
    with pytest.raises(ValidationError, match="lower bound 1.9 must be below upper bound 1.7"):
        t.with_changes(fiber_length_bounds={"lower": 1.9})  # merged with the upper bound 1.7


def test_with_changes_setting_one_mesh_setting_clears_the_other():
    """Settings(mesh_intervals=50).with_changes(mesh_interval_s=0.01) was refused ("not both")
    though only one was given; a layer of changes setting one now clears the other."""
    by_length = Settings(mesh_intervals=50).with_changes(mesh_interval_s=0.01)
    assert (by_length.mesh_intervals, by_length.mesh_interval_s) == (None, 0.01)
    by_count = by_length.with_changes(mesh_intervals=40)
    assert (by_count.mesh_intervals, by_count.mesh_interval_s) == (40, None)
    assert by_length.with_changes(formulation="F1").mesh_interval_s == 0.01  # others: kept
    assert by_length.with_changes(mesh_intervals=None).mesh_interval_s == 0.01  # unset: no more
    with pytest.raises(ValidationError, match="either mesh_intervals or mesh_interval_s"):
        by_count.with_changes(mesh_intervals=30, mesh_interval_s=0.02)  # both in one layer


def test_a_configurations_changes_setting_one_mesh_setting_clear_the_other():
    """TrialConfig.with_changes (the CLI's --set) with a dotted key or a settings table."""
    from muscle_redundancy.io.config import TrialConfig, TrialInputError

    config = TrialConfig.from_dict(
        {"name": "t", "model": "m.osim", "motion": "ik.mot", "moments": "id.sto",
         "coordinates": ["knee"], "settings": {"mesh_intervals": 50}}
    )
    for changes in (
        {"settings.mesh_interval_s": 0.01},
        {"settings": {"mesh_interval_s": 0.01}},
        {"settings": {"formulation": "F1"}, "settings.mesh_interval_s": 0.01},
    ):
        changed = config.with_changes(changes).settings
        assert (changed.mesh_intervals, changed.mesh_interval_s) == (None, 0.01), changes
    back = config.with_changes({"settings.mesh_interval_s": 0.01}).with_changes(
        {"settings.mesh_intervals": 30}
    )
    assert (back.settings.mesh_intervals, back.settings.mesh_interval_s) == (30, None)
    assert config.with_changes({"name": "x"}).settings.mesh_intervals == 50
    with pytest.raises(TrialInputError, match="not both"):
        config.with_changes({"settings.mesh_intervals": 40, "settings.mesh_interval_s": 0.01})
    with pytest.raises(TrialInputError, match="'name' is not a section"):
        config.with_changes({"name.x": 1})


def test_round_trip_through_a_dict():
    s = Settings(
        formulation="F4",
        transcription="trapezoidal",
        mesh_intervals=30,
        fiber_length_bounds={"lower": 0.3, "upper": 1.7},
    )
    assert Settings.model_validate(s.model_dump()) == s
    assert Settings.model_validate_json(s.model_dump_json()) == s


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"fiber_velocity_bounds": {"lower": -5.0, "upper": 5.0}}, "force-velocity curve's domain"),
        ({"tendon_force_bounds": {"lower": 0.0, "upper": float("inf")}}, "finite number"),
        ({"fiber_length_margin_above_width": 0.0}, "greater than or equal to 0.001"),
    ],
)
def test_values_that_would_break_the_model_are_refused(changes, message):
    with pytest.raises(ValidationError, match=message):
        Settings(**changes)


FLOAT_SETTINGS = [
    (model, name)
    for model in (Settings, SolverSettings)
    for name, field in model.model_fields.items()
    if "float" in str(field.annotation) and name != "options"
]


def test_the_float_settings_are_found():
    names = {name for _, name in FLOAT_SETTINGS}
    assert {"reserve_scale_Nm", "tendon_stiffness", "mesh_interval_s", "tolerance",
            "barrier_min_centering"} <= names


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf"), "NaN", "inf"])
@pytest.mark.parametrize("model, field", FLOAT_SETTINGS)
def test_a_non_finite_float_setting_is_refused_by_name(model, field, value):
    """Settings(reserve_scale_Nm=inf) was accepted (and inf in padding_min_s, tendon_stiffness,
    mesh_interval_s and others); a NaN tolerance was 'less than 1' at fault."""
    with pytest.raises(ValidationError) as excinfo:
        model(**{field: value})
    assert f"{field} must be " in _message(excinfo) and "a finite number" in _message(excinfo)
    assigned = model()
    with pytest.raises(ValidationError, match=f"{field} must be "):
        setattr(assigned, field, value)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"solver": {"tolerance": float("nan")}}, "tolerance must be a finite number in (0, 1)"),
        ({"reserve_scale_Nm": float("inf")}, "reserve_scale_Nm must be a finite number > 0"),
        ({"padding_min_s": float("inf")}, "padding_min_s must be a finite number >= 0"),
        ({"activation_time_constant_s": float("nan")}, "a finite number in (0, 1]"),
        ({"activation_lower_bound": float("nan")}, "a finite number in [0, 1)"),
        ({"solver": {"barrier_min_centering": float("nan")}},
         "barrier_min_centering must be 'auto' or a finite number in (0, 1)"),
        ({"fiber_length_bounds": {"lower": float("-inf")}}, "lower must be a finite number"),
        # a review: these said 'a finite number' of words, integers and optional settings
        ({"radau_degree": float("nan")}, "radau_degree must be an integer in [1, 9]"),
        ({"mesh_intervals": float("inf")}, "an integer in [2, 100000] or none"),
        ({"tendon_stiffness": float("nan")}, "tendon_stiffness must be a finite number > 0 or "
                                             "none"),
        ({"curve_set": float("nan")}, "Input should be 'paper' or 'opensim'"),
        ({"solver": {"linear_solver": "nan"}}, "Input should be 'mumps', 'ma27'"),
        ({"initial_activation": float("inf")}, "Input should be 'auto', 'free'"),
    ],
)
def test_a_non_finite_value_says_what_the_setting_takes(changes, message):
    with pytest.raises(ValidationError) as excinfo:
        Settings(**changes)
    assert message in _message(excinfo)


def test_a_non_finite_setting_in_a_configuration_file_names_it(tmp_path):
    from muscle_redundancy.io.config import TrialConfig, TrialInputError

    path = tmp_path / "nan.toml"
    path.write_text('model = "m.osim"\nmotion = "ik.mot"\nmoments = "id.sto"\n'
                    'coordinates = ["knee"]\n[settings]\nreserve_scale_Nm = inf\n'
                    "solver.tolerance = nan\n")
    with pytest.raises(TrialInputError) as excinfo:
        TrialConfig.from_toml(path)
    message = str(excinfo.value)
    assert "nan.toml" in message
    assert "field 'settings.reserve_scale_Nm': reserve_scale_Nm must be a finite number" in message
    assert "field 'settings.solver.tolerance': tolerance must be a finite number in (0, 1)" in (
        message
    )


def test_ipopts_own_options_are_passed_as_they_are():
    assert Settings(solver={"options": {"max_wall_time": float("inf")}}).solver.options == {
        "max_wall_time": float("inf")
    }


@pytest.mark.parametrize("weight", [0, 0.0, -1.0])
def test_a_reserve_weight_of_zero_is_refused_saying_why(weight):
    """With reserve_weight = 0 the reserves cost nothing (transcription.nlp: the integrand is
    e^2 + w eT^2): the muscles may stay idle, and the static optimization divides by w."""
    with pytest.raises(ValidationError) as excinfo:
        Settings(reserve_weight=weight)
    message = _message(excinfo)
    assert "reserve_weight must be above 0" in message
    assert "cost nothing" in message and "muscles stay idle" in message
    assert Settings(reserve_weight=1e-3).reserve_weight == 1e-3


def test_a_mesh_interval_giving_too_many_intervals_is_refused():
    with pytest.raises(ValueError, match="more than 100000"):
        Settings(mesh_interval_s=1e-7).number_of_intervals(1.2)


def test_formulation_names_are_case_insensitive():
    assert Settings(formulation="Rigid").formulation is Formulation.RIGID_TENDON
    assert Settings(formulation="rigid_tendon").formulation is Formulation.RIGID_TENDON


def test_muscle_parameters_accept_numpy_numbers_and_refuse_booleans():
    import numpy as np

    from muscle_redundancy.problem.muscles import Muscle

    assert Muscle("m", np.float32(100.0), 0.1, 0.2).max_isometric_force_N == 100.0
    with pytest.raises(ValueError, match="muscle 'm': max_isometric_force_N"):
        Muscle("m", True, 0.1, 0.2)


def test_ipopt_options_follow_the_settings_and_user_options_win():
    from muscle_redundancy.solving.solve import ipopt_options

    options = ipopt_options(Settings())["ipopt"]
    assert options["linear_solver"] == "mumps" and options["tol"] == 1e-6
    assert options["min_refinement_steps"] == 0  # refinement only where a residual needs it
    user = Settings(solver={"options": {"min_refinement_steps": 1, "max_iter": 7}})
    options = ipopt_options(user)["ipopt"]
    assert options["min_refinement_steps"] == 1 and options["max_iter"] == 7


@pytest.mark.parametrize(
    "formulation,expected",
    [
        ("F3", "never-monotone-mode"),
        ("F4", "obj-constr-filter"),
        ("F1", "obj-constr-filter"),
        ("F2", "obj-constr-filter"),
        ("rigid", "obj-constr-filter"),
    ],
)
def test_barrier_globalization_auto_follows_the_formulation(formulation, expected):
    from muscle_redundancy.solving.solve import ipopt_options

    options = ipopt_options(Settings(formulation=formulation))["ipopt"]
    assert options["adaptive_mu_globalization"] == expected
    chosen = Settings(formulation=formulation, solver={"barrier_globalization": "kkt-error"})
    assert ipopt_options(chosen)["ipopt"]["adaptive_mu_globalization"] == "kkt-error"
    user = Settings(
        formulation=formulation,
        solver={"options": {"adaptive_mu_globalization": "obj-constr-filter"}},
    )
    assert ipopt_options(user)["ipopt"]["adaptive_mu_globalization"] == "obj-constr-filter"
    # the monotone barrier has no globalization to choose
    monotone = Settings(formulation=formulation, solver={"barrier_strategy": "monotone"})
    assert "adaptive_mu_globalization" not in ipopt_options(monotone)["ipopt"]


def test_unknown_barrier_globalization_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="never-monotone-mode"):
        Settings(solver={"barrier_globalization": "never"})


@pytest.mark.parametrize(
    "formulation,expected",
    [("F3", 1e-4), ("F4", 1e-6), ("F1", 1e-6), ("F2", 1e-6), ("rigid", 1e-6)],
)
def test_barrier_min_centering_auto_follows_the_formulation(formulation, expected):
    from muscle_redundancy.solving.solve import ipopt_options

    options = ipopt_options(Settings(formulation=formulation))["ipopt"]
    assert options["sigma_min"] == expected
    chosen = Settings(formulation=formulation, solver={"barrier_min_centering": 1e-3})
    assert ipopt_options(chosen)["ipopt"]["sigma_min"] == 1e-3
    user = Settings(formulation=formulation, solver={"options": {"sigma_min": 1e-5}})
    assert ipopt_options(user)["ipopt"]["sigma_min"] == 1e-5
    # the monotone barrier has no centering parameter to choose
    monotone = Settings(formulation=formulation, solver={"barrier_strategy": "monotone"})
    assert "sigma_min" not in ipopt_options(monotone)["ipopt"]


@pytest.mark.parametrize(
    "formulation,guess,expected",
    [
        ("F3", "static-optimization", "affine"),
        ("F3", "arbitrary", "none"),
        ("rigid", "static-optimization", "affine"),
        ("rigid", "arbitrary", "affine"),
        ("F1", "static-optimization", "none"),
        ("F2", "static-optimization", "none"),
        ("F4", "static-optimization", "none"),
        ("F4", "arbitrary", "none"),
    ],
)
def test_corrector_auto_follows_the_formulation_and_the_guess(formulation, guess, expected):
    from muscle_redundancy.solving.solve import ipopt_options

    options = ipopt_options(Settings(formulation=formulation, initial_guess=guess))["ipopt"]
    # IPOPT's own default is none: the option is only set for a corrector
    assert options.get("corrector_type", "none") == expected
    chosen = Settings(formulation=formulation, initial_guess=guess,
                      solver={"corrector": "primal-dual"})
    assert ipopt_options(chosen)["ipopt"]["corrector_type"] == "primal-dual"
    off = Settings(formulation=formulation, initial_guess=guess, solver={"corrector": "none"})
    assert "corrector_type" not in ipopt_options(off)["ipopt"]
    user = Settings(formulation=formulation, solver={"options": {"corrector_type": "affine"}})
    assert ipopt_options(user)["ipopt"]["corrector_type"] == "affine"
    # the monotone barrier skips correctors (IPOPT's skip_corr_in_monotone_mode)
    monotone = Settings(formulation=formulation, initial_guess=guess,
                        solver={"barrier_strategy": "monotone"})
    assert "corrector_type" not in ipopt_options(monotone)["ipopt"]


def test_corrector_auto_follows_the_guess_actually_used():
    """A static optimization that did not converge leaves the solve at the arbitrary guess
    (``hot_start=False``): F3 then gets no corrector, rigid tendons keep theirs."""
    from muscle_redundancy.solving.solve import ipopt_options

    f3 = Settings(formulation="F3")
    assert ipopt_options(f3, hot_start=True)["ipopt"]["corrector_type"] == "affine"
    assert "corrector_type" not in ipopt_options(f3, hot_start=False)["ipopt"]
    rigid = Settings(formulation="rigid")
    assert ipopt_options(rigid, hot_start=False)["ipopt"]["corrector_type"] == "affine"


def test_unknown_corrector_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="primal-dual"):
        Settings(solver={"corrector": "mehrotra"})


def test_barrier_min_centering_from_a_configuration_string():
    """A number written as text (``"1e-6"`` in a JSON configuration) is read as the number."""
    assert Settings(solver={"barrier_min_centering": "1e-6"}).solver.barrier_min_centering == 1e-6


@pytest.mark.parametrize("value", ["never", 0, 1, -1e-4])
def test_barrier_min_centering_outside_0_1_is_refused_naming_the_field(value):
    with pytest.raises(ValueError, match="barrier_min_centering"):
        Settings(solver={"barrier_min_centering": value})


@pytest.mark.parametrize(
    "formulation,transcription,expected",
    [
        ("F3", "trapezoidal", 0),
        ("F4", "trapezoidal", 0),
        ("F1", "trapezoidal", 0),
        ("rigid", "trapezoidal", None),
        ("F3", "radau", None),
        ("rigid", "radau", None),
    ],
)
def test_mumps_permuting_scaling_follows_the_transcription(formulation, transcription, expected):
    """Compliant tendons on a trapezoidal mesh: no maximum-weight matching before MUMPS's
    ordering; IPOPT's default otherwise; the user's option and other linear solvers win."""
    from muscle_redundancy.solving.solve import ipopt_options

    settings = Settings(formulation=formulation, transcription=transcription)
    assert ipopt_options(settings)["ipopt"].get("mumps_permuting_scaling") == expected
    user = settings.with_changes(solver={"options": {"mumps_permuting_scaling": 7}})
    assert ipopt_options(user)["ipopt"]["mumps_permuting_scaling"] == 7
    ma27 = settings.with_changes(solver={"linear_solver": "ma27"})
    assert "mumps_permuting_scaling" not in ipopt_options(ma27)["ipopt"]
    ma27_option = settings.with_changes(solver={"options": {"linear_solver": "ma27"}})
    assert "mumps_permuting_scaling" not in ipopt_options(ma27_option)["ipopt"]


@pytest.mark.parametrize("formulation", ["F3", "F4", "F1", "F2", "rigid"])
def test_barrier_floor_follows_the_formulation_the_corrector_and_the_tolerance(formulation):
    """F3 without a corrector: IPOPT's mu_min a thousandth of the tolerance (never below
    IPOPT's 1e-11); with a corrector, and for the other formulations, IPOPT's default; the
    user's option wins; the monotone barrier keeps IPOPT's."""
    from muscle_redundancy.solving.solve import ipopt_options

    arbitrary = ipopt_options(Settings(formulation=formulation, initial_guess="arbitrary"))
    off = ipopt_options(Settings(formulation=formulation, solver={"corrector": "none"}))
    hot = ipopt_options(Settings(formulation=formulation))  # F3 and rigid: affine
    failed_hot_start = ipopt_options(Settings(formulation=formulation), hot_start=False)
    if formulation == "F3":
        for options in (arbitrary, off, failed_hot_start):
            assert options["ipopt"]["mu_min"] == pytest.approx(1e-9)
        assert hot["ipopt"]["corrector_type"] == "affine" and "mu_min" not in hot["ipopt"]
    else:
        for options in (arbitrary, off, hot, failed_hot_start):
            assert "mu_min" not in options["ipopt"]
    tight = Settings(formulation=formulation, initial_guess="arbitrary",
                     solver={"tolerance": 1e-10})
    assert ipopt_options(tight)["ipopt"].get("mu_min") == (
        1e-11 if formulation == "F3" else None)
    user = Settings(formulation=formulation, initial_guess="arbitrary",
                    solver={"options": {"mu_min": 1e-7}})
    assert ipopt_options(user)["ipopt"]["mu_min"] == 1e-7
    monotone = Settings(formulation=formulation, initial_guess="arbitrary",
                        solver={"barrier_strategy": "monotone"})
    assert "mu_min" not in ipopt_options(monotone)["ipopt"]
    # a corrector set through solver.options counts as one, and none as none
    user_affine = Settings(formulation=formulation, initial_guess="arbitrary",
                           solver={"options": {"corrector_type": "affine"}})
    assert "mu_min" not in ipopt_options(user_affine)["ipopt"]
    user_none = Settings(formulation=formulation, solver={"options": {"corrector_type": "none"}})
    assert ipopt_options(user_none)["ipopt"].get("mu_min") == (
        pytest.approx(1e-9) if formulation == "F3" else None)
    # below IPOPT's own default floor, min(1e-11, tol / 2), it is not lowered further
    tiny = Settings(formulation=formulation, initial_guess="arbitrary",
                    solver={"tolerance": 1e-12})
    assert ipopt_options(tiny)["ipopt"].get("mu_min") == (
        pytest.approx(5e-13) if formulation == "F3" else None)


@pytest.mark.parametrize(
    "call",
    ["solve", "prepare", "solve_static_optimization", "static_optimization_solution"],
)
def test_solving_with_the_wrong_argument_types_says_what_to_pass(call):
    """A settings dict or a formulation name, or a configuration path for the trial: a
    TypeError that says what to pass (was: AttributeError 'str' object has no attribute
    'split_independent_parts')."""
    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.solving import solve as solve_module
    from muscle_redundancy.solving import static_optimization

    function = getattr(solve_module, call, None) or getattr(static_optimization, call)
    trial = make_example().trial
    with pytest.raises(TypeError, match=rf"{call}\(\) takes a muscle_redundancy.*Settings"
                                        r".*got str 'F3'.*Settings\(formulation='F3'\)"):
        function(trial, "F3")
    with pytest.raises(TypeError, match=r"got dict \{'formulation': 'F4'\}.*Settings\(\*\*"):
        function(trial, {"formulation": "F4"})
    with pytest.raises(TypeError, match=rf"{call}\(\) takes a Trial.*got str 'walking.toml'"
                                        r".*solve_config"):
        function("walking.toml", Settings())


def test_ipopt_options_are_checked_when_the_settings_are_made(tmp_path, capfd):
    """A user test: a misspelled IPOPT option, or a value of the wrong type, failed only
    once the trial and the hot start were built, with CasADi's traceback and exit 1 (not
    converged). Now the settings refuse it, naming the option and saying what IPOPT takes."""
    cases = [
        ({"not_an_option": 1}, "IPOPT has no option 'not_an_option'"),
        ({"tol": "abc"}, "IPOPT's option 'tol' takes a number, got 'abc'"),
        ({"max_iter": "10"}, "IPOPT's option 'max_iter' takes an integer, got '10'"),
        ({"mu_strategy": "bogus"}, "IPOPT refused mu_strategy = 'bogus'"),
        ({"print_level": 99}, "IPOPT refused print_level = 99"),
        ({"output_file": 3}, "IPOPT's option 'output_file' takes a text value, got 3"),
    ]
    for options, message in cases:
        with pytest.raises(ValidationError) as caught:
            Settings(solver={"options": {"tol": 1e-4, **options}})
        assert "solver.options" in str(caught.value) and message in str(caught.value)
    # IPOPT's own explanation of a refused value is in the message, not on the terminal
    with pytest.raises(ValidationError, match="Valid Settings:; monotone .*; adaptive"):
        Settings(solver={"options": {"mu_strategy": "bogus"}})
    assert "mu_strategy" not in capfd.readouterr().out
    with pytest.raises(ValidationError, match="IPOPT has no option 'tol_typo'"):
        Settings().with_changes(solver={"options": {"tol_typo": 1e-4}})
    taken = {"tol": 1, "max_wall_time": 600, "mu_strategy": "monotone", "mu_min": 1e-9,
             "mumps_pivot_order": 5, "print_timing_statistics": "yes"}
    assert Settings(solver={"options": taken}).solver.options == taken
    # a file option is not tried (trying would create or truncate the user's file)
    log = tmp_path / "mine.log"
    Settings(solver={"options": {"output_file": str(log)}})
    assert not log.exists()


def test_the_option_check_reads_no_ipopt_opt_of_the_current_folder(tmp_path, monkeypatch):
    """A review: IPOPT reads ./ipopt.opt when a solver is created, so the check truncated the
    output_file that file names and blamed its errors on the option checked."""
    kept = tmp_path / "kept.log"
    kept.write_text("the user's log\n")
    (tmp_path / "ipopt.opt").write_text(f"output_file {kept}\nmu_strategy bogus\n")
    monkeypatch.chdir(tmp_path)
    assert Settings(solver={"options": {"tol": 1.234e-7}}).solver.options == {"tol": 1.234e-7}
    assert kept.read_text() == "the user's log\n"
