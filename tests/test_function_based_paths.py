"""Function-based paths evaluated without OpenSim (``io.function_based_paths``): OpenSim's
coefficient order, lengths and moment arms against hand-written polynomials and finite
differences, how coordinates are posed (degrees, locked and absent coordinates, full-path labels,
the window), when OpenSim is needed instead, and bad files. The agreement with OpenSim's own
muscle analysis on the Rajagopal walk is in test_real_rajagopal.py.
"""

from __future__ import annotations

import re
import shutil
import warnings
from dataclasses import dataclass, field
from math import comb
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from muscle_redundancy.cli import app
from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.io.function_based_paths import (
    FunctionBasedPathsError,
    PolynomialPath,
    evaluates_natively,
    native_geometry,
    polynomial_exponents,
    read_function_based_paths,
)
from muscle_redundancy.io.osim_model import CoordinateInfo
from muscle_redundancy.io.storage import StorageTable, read_storage
from muscle_redundancy.workflow import TrialInputError, load_trial, prestart_muscle_analysis


def test_exponents_follow_opensims_order():
    """'Ascending powers starting from the last independent component': for two coordinates
    and order 2 the terms are 1, q2, q2^2, q1, q1 q2, q1^2."""
    table = polynomial_exponents(2, 2)
    assert table.tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [2, 0]]
    assert polynomial_exponents(1, 3).tolist() == [[0], [1], [2], [3]]


@pytest.mark.parametrize("dimension", [1, 2, 3, 4])
@pytest.mark.parametrize("order", [0, 1, 3, 5])
def test_exponent_table_has_every_term_once(dimension, order):
    table = polynomial_exponents(dimension, order)
    assert len(table) == comb(dimension + order, order)
    assert len({tuple(row) for row in table}) == len(table)
    assert table.sum(axis=1).max() == order and table.min() == 0


def test_exponents_refuse_an_empty_polynomial():
    with pytest.raises(ValueError, match="dimension 0"):
        polynomial_exponents(0, 2)


def test_length_and_moment_arm_of_a_hand_written_polynomial():
    c = np.array([0.3, -0.02, 0.004, 0.05, -0.01, 0.007])
    path = PolynomialPath("m", ("q1", "q2"), polynomial_exponents(2, 2), c)
    q = np.array([[0.4, -1.1], [1.3, 0.2], [0.0, 0.0]])
    q1, q2 = q[:, 0], q[:, 1]
    expected = c[0] + c[1] * q2 + c[2] * q2**2 + c[3] * q1 + c[4] * q1 * q2 + c[5] * q1**2
    np.testing.assert_allclose(path.length_m(q), expected, rtol=0, atol=1e-15)
    d_q1 = c[3] + c[4] * q2 + 2 * c[5] * q1
    d_q2 = c[1] + 2 * c[2] * q2 + c[4] * q1
    np.testing.assert_allclose(
        path.length_derivatives(q), np.column_stack([d_q1, d_q2]), rtol=0, atol=1e-15
    )


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(7)
    exponents = polynomial_exponents(4, 5)
    path = PolynomialPath("m", ("a", "b", "c", "d"), exponents, rng.normal(size=len(exponents)))
    q = rng.uniform(-1.2, 1.2, size=(6, 4))
    h = 1e-6
    for j in range(4):
        step = np.zeros(4)
        step[j] = h
        numeric = (path.length_m(q + step) - path.length_m(q - step)) / (2 * h)
        np.testing.assert_allclose(path.length_derivatives(q)[:, j], numeric, rtol=1e-7, atol=1e-8)


# ---- files -------------------------------------------------------------------------------


def _path_xml(name, coordinates, coefficients, dimension=None, order=2, function=None):
    dimension = len(coordinates) if dimension is None else dimension
    function = function or (
        "<MultivariatePolynomialFunction>"
        f"<coefficients>{' '.join(str(c) for c in coefficients)}</coefficients>"
        f"<dimension>{dimension}</dimension><order>{order}</order>"
        "</MultivariatePolynomialFunction>"
    )
    paths = " ".join(f"/jointset/j/{c}" for c in coordinates)
    return (
        f'<FunctionBasedPath name="/forceset/{name}"><coordinate_paths>{paths}'
        f"</coordinate_paths><length_function>{function}</length_function></FunctionBasedPath>"
    )


def _set_file(folder: Path, *paths: str) -> Path:
    file = folder / "paths.xml"
    file.write_text(
        '<?xml version="1.0"?><OpenSimDocument Version="40600"><Set_FunctionBasedPath_>'
        f"<objects>{''.join(paths)}</objects></Set_FunctionBasedPath_></OpenSimDocument>"
    )
    return file


C2 = [0.3, -0.02, 0.004, 0.05, -0.01, 0.007]  # two coordinates, order 2
C1 = [0.2, 0.03, -0.001]  # one coordinate, order 2


def test_reads_polynomials_and_sets_other_functions_apart(tmp_path):
    constant = "<Constant><value>0.3</value></Constant>"
    file = _set_file(
        tmp_path,
        _path_xml("m1", ["q1", "q2"], C2),
        _path_xml("m2", ["q2"], C1),
        _path_xml("m3", ["q1"], [], function=constant),
    )
    found = read_function_based_paths(file)
    assert sorted(found.paths) == ["m1", "m2"]
    assert found.paths["m1"].coordinates == ("q1", "q2")
    assert found.other == {"/forceset/m3": "length_function ['Constant']"}
    assert not evaluates_natively(file)
    assert evaluates_natively(_set_file(tmp_path, _path_xml("m1", ["q1", "q2"], C2)))


@pytest.mark.parametrize(
    "paths, message",
    [
        ((_path_xml("m1", ["q1", "q2"], C2[:-1]),), "'/forceset/m1' has 5 coefficient"),
        ((_path_xml("m1", ["q1", "q2"], C2, dimension=3),), "2 coordinate.*dimension 3"),
        ((_path_xml("m1", ["q1"], ["0.1", "x", "0"]),), "'/forceset/m1': unreadable"),
        ((_path_xml("m1", [], C1),), "'/forceset/m1' has no coordinate_paths"),
        ((_path_xml("m1", ["q1"], C1), _path_xml("m1", ["q2"], C1)), "two paths for muscle"),
        ((), "has no FunctionBasedPath"),
    ],
)
def test_bad_sets_are_refused_naming_the_file_and_path(tmp_path, paths, message):
    file = _set_file(tmp_path, *paths)
    with pytest.raises(FunctionBasedPathsError, match=message) as caught:
        read_function_based_paths(file)
    assert str(file) in str(caught.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FunctionBasedPathsError, match="does not exist"):
        read_function_based_paths(tmp_path / "absent.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<OpenSimDocument><Set_FunctionBasedPath_>")
    with pytest.raises(FunctionBasedPathsError, match="not valid XML.*line 1"):
        read_function_based_paths(broken)
    assert not evaluates_natively(broken)


# ---- posing the coordinates ---------------------------------------------------------------


@dataclass
class _Model:  # what native_geometry reads of an OsimModel
    muscle_names: tuple[str, ...]
    coordinates: dict[str, CoordinateInfo]
    other_constraints: tuple[str, ...] = ()
    disabled_muscles: tuple[str, ...] = ()
    other_forces: dict[str, str] = field(default_factory=dict)
    path: Path = Path("model.osim")


def _coordinate(
    name, motion_type="rotational", default=0.0, locked=False, coupled=False, joint="j"
):
    return CoordinateInfo(
        name=name,
        joint=joint,
        joint_type="CustomJoint",
        motion_type=motion_type,
        default_value=default,
        range=None,
        locked=locked,
        has_coupler_constraint=coupled,
    )


def _motion(labels, values, degrees=True, declared=True):
    time = np.arange(len(values)) * 0.01
    header = {"inDegrees": "yes" if degrees else "no"} if declared else {}
    return StorageTable(
        Path("motion.sto"), "m", labels, time, np.asarray(values, float), degrees, header
    )


def test_degrees_locked_and_absent_coordinates_are_posed_as_opensim_does(tmp_path):
    """Rotational values in degrees are converted, translations not; a locked coordinate and one
    absent from the motion take the model's default; full-path '/value' labels are read and
    '/speed' columns ignored; moment arms are -dlMT/dq about the chosen coordinates only."""
    file = _set_file(
        tmp_path,
        _path_xml("m1", ["q1", "tx"], C2),
        _path_xml("m2", ["q2"], C1),
        _path_xml("m3", ["q3"], C1),
    )
    model = _Model(
        ("m1", "m2", "m3"),
        {
            "q1": _coordinate("q1"),
            "tx": _coordinate("tx", "translational"),
            "q2": _coordinate("q2", default=0.25, locked=True),
            "q3": _coordinate("q3", default=-0.5),
        },
    )
    q1_deg, tx_m = np.array([10.0, 20.0, 30.0]), np.array([0.1, 0.2, 0.3])
    motion = _motion(
        ["/jointset/j/q1/value", "/jointset/j/q1/speed", "tx", "q2"],
        np.column_stack([q1_deg, [9.0, 9.0, 9.0], tx_m, [50.0, 60.0, 70.0]]),
    )
    geometry, reason = native_geometry(file, model, motion, ["q1", "tx"])
    assert reason is None
    assert geometry.muscle_names == ("m1", "m2", "m3")
    q1 = np.radians(q1_deg)
    m1 = PolynomialPath("m1", ("q1", "tx"), polynomial_exponents(2, 2), np.array(C2))
    np.testing.assert_allclose(geometry.lengths_m[:, 0], m1.length_m(np.column_stack([q1, tx_m])))
    slopes = m1.length_derivatives(np.column_stack([q1, tx_m]))
    np.testing.assert_allclose(geometry.moment_arms_m[:, 0, 0], -slopes[:, 0])
    np.testing.assert_allclose(geometry.moment_arms_m[:, 0, 1], -slopes[:, 1])
    at = {"m2": 0.25, "m3": -0.5}  # locked q2 (the file's 50-70 deg ignored), absent q3
    for m, name in ((1, "m2"), (2, "m3")):
        expected = C1[0] + C1[1] * at[name] + C1[2] * at[name] ** 2
        np.testing.assert_allclose(geometry.lengths_m[:, m], expected)
    assert not geometry.moment_arms_m[:, 1:].any()  # m2 and m3 span no chosen coordinate


def test_window_and_radians(tmp_path):
    file = _set_file(tmp_path, _path_xml("m1", ["q1"], C1))
    model = _Model(("m1",), {"q1": _coordinate("q1")})
    q = np.linspace(-1.0, 1.0, 11)
    motion = _motion(["q1"], q[:, None], degrees=False)
    geometry, _ = native_geometry(file, model, motion, ["q1"], time_window_s=(0.02, 0.05))
    np.testing.assert_allclose(geometry.time_s, [0.02, 0.03, 0.04, 0.05])
    np.testing.assert_allclose(
        geometry.lengths_m[:, 0], C1[0] + C1[1] * q[2:6] + C1[2] * q[2:6] ** 2
    )


def test_undeclared_degrees_are_refused_unless_the_configuration_says(tmp_path):
    """As OpenSim's worker: any posed rotational coordinate of the motion beyond 2 pi, whether a
    path uses it or not."""
    file = _set_file(tmp_path, _path_xml("m1", ["q1"], C1))
    model = _Model(("m1",), {"q1": _coordinate("q1"), "q0": _coordinate("q0")})
    values = [[0.1, 10.0], [0.2, 45.0], [0.3, 80.0]]
    motion = _motion(["q1", "q0"], values, degrees=False, declared=False)
    with pytest.raises(FunctionBasedPathsError, match="no inDegrees line.*'q0' reaches 80.0") as e:
        native_geometry(file, model, motion, ["q1"])
    assert "motion.sto" in str(e.value)
    geometry, _ = native_geometry(file, model, motion, ["q1"], motion_in_degrees=False)
    q = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(geometry.lengths_m[:, 0], C1[0] + C1[1] * q + C1[2] * q**2)
    geometry, _ = native_geometry(file, model, motion, ["q1"], motion_in_degrees=True)
    q = np.radians(q)
    np.testing.assert_allclose(geometry.lengths_m[:, 0], C1[0] + C1[1] * q + C1[2] * q**2)


def test_the_degrees_flag_is_read_in_any_case(tmp_path):  # as OpenSim's worker reads it
    file = _set_file(tmp_path, _path_xml("m1", ["q1"], C1))
    model = _Model(("m1",), {"q1": _coordinate("q1")})
    sto = tmp_path / "motion.sto"
    sto.write_text("motion\nInDegrees=Yes\nendheader\ntime\tq1\n0\t90\n0.01\t180\n")
    geometry, _ = native_geometry(file, model, read_storage(sto), ["q1"])
    q = np.radians([90.0, 180.0])
    np.testing.assert_allclose(geometry.lengths_m[:, 0], C1[0] + C1[1] * q + C1[2] * q**2)


def test_paths_sharing_coordinates_keep_their_own_coefficients(tmp_path):
    """Muscles whose paths share coordinates are evaluated together; each keeps its own result,
    in the model's muscle order (here not the file's), and the first of two columns for one
    coordinate (a plain and a full-path label) is the one read."""
    other = [0.1, 0.02, -0.03, 0.04, 0.005, -0.006]
    file = _set_file(
        tmp_path,
        _path_xml("m1", ["q1", "q2"], C2),
        _path_xml("m3", ["q2"], C1),
        _path_xml("m2", ["q1", "q2"], other),
    )
    model = _Model(("m2", "m3", "m1"), {"q1": _coordinate("q1"), "q2": _coordinate("q2")})
    values = np.array([[0.3, -0.4, 9.0], [0.6, 0.1, 9.0], [-0.2, 0.8, 9.0]])
    motion = _motion(["q1", "q2", "/jointset/j/q1/value"], values, degrees=False)
    geometry, _ = native_geometry(file, model, motion, ["q2", "q1"])
    q = values[:, :2]
    table = polynomial_exponents(2, 2)
    for m, coefficients in ((0, other), (2, C2)):
        path = PolynomialPath("m", ("q1", "q2"), table, np.array(coefficients))
        np.testing.assert_allclose(geometry.lengths_m[:, m], path.length_m(q), atol=1e-15)
        slopes = path.length_derivatives(q)
        np.testing.assert_allclose(geometry.moment_arms_m[:, m, 0], -slopes[:, 1], atol=1e-15)
        np.testing.assert_allclose(geometry.moment_arms_m[:, m, 1], -slopes[:, 0], atol=1e-15)
    q2 = values[:, 1]
    np.testing.assert_allclose(geometry.lengths_m[:, 1], C1[0] + C1[1] * q2 + C1[2] * q2**2)


@pytest.mark.parametrize(
    "model, reason",
    [
        (_Model(("m1", "m9"), {"q1": _coordinate("q1")}), "no function-based path.*m9"),
        (_Model(("m9",), {"q1": _coordinate("q1")}), r"for \['m1'\], which the model does not"),
        (_Model(("m1",), {"q1": _coordinate("q1", coupled=True)}), "'q1' follows a coupler"),
        (_Model(("m1",), {"q1": _coordinate("q1", "coupled")}), "motion type 'coupled'"),
        (_Model(("m1",), {"q0": _coordinate("q0")}), "'/jointset/j/q1' of 'm1' is not in"),
        (_Model(("m1",), {"q1": _coordinate("q1", joint="k")}), "'/jointset/j/q1' of 'm1'"),
        (
            _Model(("m1",), {"q1": _coordinate("q1")}, other_constraints=("WeldConstraint w",)),
            "other constraints \\(WeldConstraint w\\)",
        ),
    ],
)
def test_what_only_opensim_evaluates(tmp_path, model, reason):
    file = _set_file(tmp_path, _path_xml("m1", ["q1"], C1))
    motion = _motion(["q1"], [[1.0], [3.0]])
    geometry, why = native_geometry(file, model, motion, [])
    assert geometry is None
    assert why is not None and re.search(reason, why), why


def test_moment_arm_functions_are_left_to_opensim(tmp_path):
    path = _path_xml("m1", ["q1"], C1).replace(
        "</FunctionBasedPath>",
        "<moment_arm_functions><MultivariatePolynomialFunction/></moment_arm_functions>"
        "</FunctionBasedPath>",
    )
    file = _set_file(tmp_path, path)
    assert read_function_based_paths(file).other == {"/forceset/m1": "has moment_arm_functions"}
    geometry, why = native_geometry(
        file, _Model(("m1",), {"q1": _coordinate("q1")}), _motion(["q1"], [[1.0]]), ["q1"]
    )
    assert geometry is None and "moment_arm_functions" in why


@pytest.mark.parametrize(
    "coordinate, window, message",
    [
        (_coordinate("q1", locked=True), None, "'q1' is locked in model 'model.osim'"),
        (_coordinate("q1", coupled=True), None, "'q1' of model 'model.osim' is the dependent"),
        (_coordinate("q1"), (5.0, 6.0), r"no frames of motion.sto \(times 0..0.01 s\) lie in"),
    ],
)
def test_what_opensim_refuses_too_is_an_error(tmp_path, coordinate, window, message):
    file = _set_file(tmp_path, _path_xml("m1", ["q1"], C1))
    model = _Model(("m1",), {"q1": coordinate})
    with pytest.raises(FunctionBasedPathsError, match=message):
        native_geometry(file, model, _motion(["q1"], [[1.0], [2.0]]), ["q1"], window)


# ---- the workflow --------------------------------------------------------------------------


def _walk3d_config(shared_dir: Path, folder: Path, paths_file: Path | None = None, extra=""):
    d = shared_dir / "data" / "rajagopal_walking_3d"
    paths_file = paths_file or d / "subject_walk_scaled_FunctionBasedPathSet.xml"
    path = folder / "walk3d.toml"
    path.write_text(
        f"model = '{d / 'subject_walk_scaled.osim'}'\n"
        f"motion = '{d / 'coordinates_assembled.sto'}'\nmoments = '{d / 'id_walk.sto'}'\n"
        f"function_based_paths = '{paths_file}'\n"
        "coordinates = ['knee_angle_r', 'ankle_angle_r']\nwindow_s = [0.6, 0.8]\n"
        f"cache_dir = '{folder / 'cache'}'\n{extra}"
    )
    return TrialConfig.from_toml(path)


def test_no_opensim_process_for_polynomial_paths(shared_dir, tmp_path):
    config = _walk3d_config(shared_dir, tmp_path)
    assert prestart_muscle_analysis(config) is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config)
    assert trial.metadata["geometry_source"].startswith("function-based paths")
    assert trial.metadata["muscle_analysis_posed"]["evaluated"].startswith("polynomial")
    assert "soleus_r" in trial.muscle_names and "soleus_l" not in trial.muscle_names
    assert not (tmp_path / "cache").exists()  # nothing cached: nothing to cache


def test_a_broken_set_is_a_trial_input_error_naming_the_file(shared_dir, tmp_path):
    source = shared_dir / "data" / "rajagopal_walking_3d"
    broken = tmp_path / "paths.xml"
    shutil.copy(source / "subject_walk_scaled_FunctionBasedPathSet.xml", broken)
    text = broken.read_text()
    start = text.index("<coefficients>") + len("<coefficients>")
    broken.write_text(text[:start] + text[start:].split(" ", 1)[1])  # one coefficient fewer
    with pytest.raises(TrialInputError, match="'/forceset/addbrev_r' has 55 coefficient") as e:
        load_trial(_walk3d_config(shared_dir, tmp_path, broken))
    assert str(broken) in str(e.value)


def test_opensim_can_be_asked_for(shared_dir, tmp_path, opensim_required):
    config = _walk3d_config(
        shared_dir, tmp_path, extra="function_based_paths_evaluation = 'opensim'\n"
    )
    worker = prestart_muscle_analysis(config)
    assert worker is not None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config, opensim_worker=worker)
    assert trial.metadata["geometry_source"].startswith("muscle analysis (OpenSim)")
    assert "function_based_paths_need_opensim" not in trial.metadata["muscle_analysis_posed"]


def test_a_set_that_needs_opensim_gets_it(shared_dir, tmp_path, opensim_required):
    """A set without a path for soleus_r: OpenSim replaces the other paths and keeps soleus_r's
    geometric one; the trial's metadata says why OpenSim ran."""
    source = shared_dir / "data" / "rajagopal_walking_3d"
    partial = tmp_path / "paths.xml"
    text = (source / "subject_walk_scaled_FunctionBasedPathSet.xml").read_text()
    start = text.index('<FunctionBasedPath name="/forceset/soleus_r">')
    end = text.index("</FunctionBasedPath>", start) + len("</FunctionBasedPath>")
    partial.write_text(text[:start] + text[end:])
    config = _walk3d_config(shared_dir, tmp_path, partial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config, opensim_worker=prestart_muscle_analysis(config))
    assert trial.metadata["geometry_source"].startswith("muscle analysis (OpenSim)")
    reason = trial.metadata["muscle_analysis_posed"]["function_based_paths_need_opensim"]
    assert "no function-based path for muscle(s) ['soleus_r']" in reason
    assert "soleus_r" in trial.muscle_names


def test_the_evaluation_setting_is_validated(shared_dir, tmp_path):
    with pytest.raises(
        TrialInputError,
        match="field .function_based_paths_evaluation.: Input should be .auto. or .opensim.",
    ):
        _walk3d_config(shared_dir, tmp_path, extra="function_based_paths_evaluation = 'numpy'\n")


def _flat(result) -> str:
    return " ".join(result.output.split())


def test_mrs_inspect_tells_whether_opensim_is_needed(shared_dir, tmp_path):
    runner = CliRunner()
    walk = shared_dir / "data" / "rajagopal_walking_3d"
    result = runner.invoke(
        app, ["inspect", str(walk / "subject_walk_scaled_FunctionBasedPathSet.xml"), "--all"]
    )
    assert result.exit_code == 0, result.output
    assert "80 paths" in _flat(result) and "no OpenSim needed" in _flat(result)
    assert "soleus_r" in result.output and "knee_angle_r" in result.output
    constant = "<Constant><value>0.3</value></Constant>"
    mixed = _set_file(
        tmp_path, _path_xml("m1", ["q1"], C1), _path_xml("m2", ["q1"], [], function=constant)
    )
    result = runner.invoke(app, ["inspect", str(mixed)])
    assert result.exit_code == 0, result.output
    assert "1 polynomial, 1 other (these need OpenSim's" in _flat(result)
    broken = _set_file(tmp_path, _path_xml("m1", ["q1"], C1[:2]))
    result = runner.invoke(app, ["inspect", str(broken)])
    assert result.exit_code == 2
    assert "'/forceset/m1' has 2 coefficient" in _flat(result)


def test_motion_units_that_contradict_the_file_are_refused(shared_dir, tmp_path):
    """A file that says radians but holds degrees is an error naming the file (not 2000
    iterations of wrong geometry); motion_in_degrees overrides the file's line, with a note."""
    from muscle_redundancy.io.storage import read_storage, write_storage

    config = _walk3d_config(shared_dir, tmp_path)
    table = read_storage(config.motion)
    in_degrees = np.where(
        [label.endswith(("_tx", "_ty", "_tz")) for label in table.labels],
        table.values,
        np.degrees(table.values),
    )
    wrong = tmp_path / "degrees_said_radians.sto"
    write_storage(wrong, table.time_s, (table.labels, in_degrees), in_degrees=False)
    mislabelled = config.with_changes({"motion": str(wrong)})
    with pytest.raises(TrialInputError, match="says inDegrees=no .radians., but rotational") as e:
        load_trial(mislabelled)
    assert str(wrong) in str(e.value) and "looks like degrees" in str(e.value)
    # the configuration overrides the file's line, with a note: degrees, as they are
    with pytest.warns(UserWarning, match="says inDegrees=no, but the configuration's "
                      "motion_in_degrees = true overrides it: its angles are read as degrees"):
        corrected = load_trial(mislabelled.with_changes({"motion_in_degrees": True}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        insisted = load_trial(mislabelled.with_changes({"motion_in_degrees": False}))
        right = load_trial(config)
    np.testing.assert_allclose(corrected.geometry.lengths_m, right.geometry.lengths_m, atol=1e-9)
    assert not np.allclose(insisted.geometry.lengths_m, right.geometry.lengths_m)
    # a file that rightly says degrees, read as radians by the configuration: refused
    said_degrees = tmp_path / "degrees.sto"
    write_storage(said_degrees, table.time_s, (table.labels, in_degrees), in_degrees=True)
    degrees = config.with_changes({"motion": str(said_degrees)})
    with pytest.raises(TrialInputError, match="motion_in_degrees = false reads them as radians"):
        load_trial(degrees.with_changes({"motion_in_degrees": False}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from_degrees = load_trial(degrees)
    np.testing.assert_allclose(from_degrees.geometry.lengths_m, right.geometry.lengths_m, atol=1e-9)


def test_a_disabled_muscle_asked_for_is_said_to_be_disabled(shared_dir, tmp_path):
    source = shared_dir / "data" / "rajagopal_walking_3d" / "subject_walk_scaled.osim"
    model = tmp_path / "soleus_off.osim"
    tag = '<Millard2012EquilibriumMuscle name="soleus_r">'
    model.write_text(source.read_text().replace(tag, tag + "<appliesForce>false</appliesForce>"))
    config = _walk3d_config(shared_dir, tmp_path).with_changes(
        {"model": str(model), "muscles": ["soleus_r", "gasmed_r"]}
    )
    with pytest.raises(TrialInputError, match="muscle 'soleus_r' is disabled there") as e:
        load_trial(config)
    assert str(model) in str(e.value) and "appliesForce" in str(e.value)


def test_rounded_time_stamps_at_1_khz_still_meet(shared_dir, tmp_path, rounded_moments):
    """1 kHz moments whose last stamp is 0.7999985 s (OpenSim's rounding): a window ending at
    0.8 s is inside the data (the 60 Hz case: test_workflow_errors)."""
    config = _walk3d_config(shared_dir, tmp_path)
    rounded = rounded_moments(config.moments, 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config.with_changes({"moments": str(rounded)}))
    assert trial.window_s[1] == pytest.approx(0.8) and trial.time_s[-1] == pytest.approx(0.8)


def _without_column(source: Path, target: Path, column: str) -> Path:
    """A copy of a tab-separated .sto/.mot without one column."""
    header, _, body = source.read_text().partition("endheader\n")
    lines = body.splitlines()
    j = lines[0].split("\t").index(column)
    kept = ["\t".join(v for i, v in enumerate(line.split("\t")) if i != j) for line in lines]
    header = re.sub(r"nColumns=(\d+)", lambda m: f"nColumns={int(m.group(1)) - 1}", header)
    target.write_text(header + "endheader\n" + "\n".join(kept) + "\n")
    return target


def test_a_free_coordinate_missing_from_the_motion_is_noted(shared_dir, tmp_path):
    """The 3D walk's motion has no mtp columns, which no path uses: no note. Without the
    hip rotation column, the knee muscles whose paths take it (the hamstrings) are named:
    they are posed at its default value."""
    def notes_of(config):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return load_trial(config).metadata["notes"]

    def missing_notes(notes):
        return [n for n in notes if "has no column for the model's free" in n]

    assert missing_notes(notes_of(_walk3d_config(shared_dir, tmp_path))) == []
    d = shared_dir / "data" / "rajagopal_walking_3d"
    trimmed = _without_column(
        d / "coordinates_assembled.sto", tmp_path / "no_hip_rotation.sto", "hip_rotation_r"
    )
    config = _walk3d_config(shared_dir, tmp_path).model_copy(update={"motion": trimmed})
    found = missing_notes(notes_of(config))
    assert len(found) == 1
    assert "hip_rotation_r (default 0 rad, used by " in found[0]
    assert re.search(r"used by (\w+, ){4}\.\.\. \(\d+ muscles\)", found[0])  # cut after four
    assert "mtp_angle" not in found[0] and "soleus_r" not in found[0]


def test_a_free_coordinate_missing_from_the_motion_is_noted_for_opensim_paths(shared_dir, tmp_path):
    """Without function-based paths the crossing muscles are not known here: the coordinate
    is named with its default value (from the model's XML)."""
    from muscle_redundancy.input_checks import note_coordinates_not_in_the_motion
    from muscle_redundancy.io.osim_model import read_osim_model

    d = shared_dir / "data" / "gait10dof18musc_walking"
    trimmed = _without_column(
        d / "subject01_walk_IK.mot", tmp_path / "no_ankle.mot", "ankle_angle_r"
    )
    config = TrialConfig.from_dict(
        {"model": str(d / "subject01.osim"), "motion": str(trimmed),
         "moments": str(d / "subject01_walk_ID.sto"), "coordinates": ["knee_angle_r"]}
    )
    model = read_osim_model(d / "subject01.osim")
    with pytest.warns(UserWarning, match="no column for the model's free coordinate") as caught:
        note_coordinates_not_in_the_motion(
            config, model, read_storage(trimmed), ["gastroc_r"], notes := []
        )
    assert "ankle_angle_r (default 0 rad)" in str(caught[0].message)
    assert notes == [str(caught[0].message)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        note_coordinates_not_in_the_motion(
            config, model, read_storage(d / "subject01_walk_IK.mot"), ["gastroc_r"], []
        )
