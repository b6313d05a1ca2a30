"""Tests of reading muscles and coordinates from .osim files."""

from __future__ import annotations

import math
import warnings

import pytest

from muscle_redundancy.io.osim_model import (
    OsimModelError,
    read_osim_model,
    read_osim_muscles,
)
from muscle_redundancy.problem.muscles import Muscle


def _muscle_xml(kind, name, extra="", **props):
    values = {
        "max_isometric_force": "1000",
        "optimal_fiber_length": "0.1",
        "tendon_slack_length": "0.2",
        "pennation_angle_at_optimal": "0.1",
        "max_contraction_velocity": "10",
    }
    values.update(props)
    body = "".join(f"<{key}>{value}</{key}>" for key, value in values.items() if value is not None)
    return f'<{kind} name="{name}">{body}{extra}</{kind}>'


def _model_xml(forces, version="40000", coordinates=""):
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="{version}">
  <Model name="tiny">
    <JointSet><objects>{coordinates}</objects></JointSet>
    <ForceSet name="forceset"><objects>{"".join(forces)}</objects></ForceSet>
  </Model>
</OpenSimDocument>
"""


def _write(tmp_path, text, name="model.osim"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- real shared models --------------------------------------------------------------------


def test_gait2392_thelen_opensim3(shared_dir):
    model = read_osim_model(shared_dir / "data/gait2392_walking/subject1.osim")
    assert model.opensim_version == 30000
    assert model.name == "subject1"
    assert len(model.muscles) == 92
    assert set(model.muscle_types.values()) == {"Thelen2003Muscle"}
    soleus = model.muscle("soleus_r")
    assert math.sin(soleus.pennation_angle_at_optimal_rad) == pytest.approx(0.4226, abs=1e-4)
    assert math.degrees(soleus.pennation_angle_at_optimal_rad) == pytest.approx(25.0, abs=1e-6)
    assert soleus.max_contraction_velocity_m_per_s == pytest.approx(
        10 * soleus.optimal_fiber_length_m
    )
    assert soleus.tendon_stiffness is None
    assert model.tendon_strain_at_one_norm_force["soleus_r"] == pytest.approx(0.033)
    assert len(model.coordinates) == 23
    knee = model.coordinates["knee_angle_r"]
    assert knee.motion_type == "rotational" and knee.joint == "knee_r"
    assert model.coordinates["pelvis_tx"].motion_type == "translational"


def test_gait2392_ultrasound_model(shared_dir):
    muscles = read_osim_muscles(shared_dir / "data/gait2392_ultrasound/model.osim")
    assert len(muscles) == 92
    assert all(isinstance(m, Muscle) for m in muscles)
    assert "med_gas_l" in {m.name for m in muscles}


def test_gait10dof18musc_millard_opensim4(shared_dir):
    model = read_osim_model(shared_dir / "data/gait10dof18musc_walking/subject01.osim")
    assert model.opensim_version == 40000
    assert len(model.muscles) == 18
    assert set(model.muscle_types.values()) == {"Millard2012EquilibriumMuscle"}
    assert list(model.coordinates) == [
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
        "hip_flexion_r",
        "knee_angle_r",
        "ankle_angle_r",
        "hip_flexion_l",
        "knee_angle_l",
        "ankle_angle_l",
        "lumbar_extension",
    ]
    assert model.coordinates["pelvis_ty"].motion_type == "translational"
    assert model.coordinates["pelvis_ty"].default_value == pytest.approx(1.015)
    assert model.coordinates["hip_flexion_r"].joint_type == "PinJoint"
    assert model.coordinates["knee_angle_r"].motion_type == "rotational"


def test_rajagopal_millard_defaults_and_coupler(shared_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # CoordinateActuators are skipped silently
        model = read_osim_model(shared_dir / "data/rajagopal_walking_3d/subject_walk_scaled.osim")
    assert model.opensim_version == 40500
    assert len(model.muscles) == 80
    assert set(model.muscle_types.values()) == {"Millard2012EquilibriumMuscle"}
    assert set(model.other_forces.values()) == {"CoordinateActuator"}
    # the file omits max_contraction_velocity: OpenSim's default 10 lM0/s is used
    soleus = model.muscle("soleus_r")
    assert model.defaulted_properties["soleus_r"] == ("max_contraction_velocity",)
    assert soleus.max_contraction_velocity_m_per_s == pytest.approx(
        10 * soleus.optimal_fiber_length_m
    )
    beta = model.coordinates["knee_angle_r_beta"]
    assert beta.has_coupler_constraint
    assert beta.coupler_independent_coordinates == ("knee_angle_r",)
    assert beta.motion_type == "coupled"
    assert not model.coordinates["knee_angle_r"].has_coupler_constraint
    assert model.other_constraints == ()  # only the two patella couplers


def test_enforced_constraints_other_than_couplers_are_listed(tmp_path):
    constraints = (
        "<ConstraintSet><objects>"
        '<CoordinateCouplerConstraint name="c"><isEnforced>true</isEnforced>'
        "<dependent_coordinate_name>b</dependent_coordinate_name>"
        "<independent_coordinate_names>a</independent_coordinate_names>"
        "</CoordinateCouplerConstraint>"
        '<PointOnLineConstraint name="loop"/>'
        '<WeldConstraint name="off"><isEnforced>false</isEnforced></WeldConstraint>'
        '<WeldConstraint name="old_off"><isDisabled>true</isDisabled></WeldConstraint>'
        "</objects></ConstraintSet>"
    )
    text = _model_xml([_muscle_xml("Thelen2003Muscle", "m")]).replace(
        "</ForceSet>", "</ForceSet>" + constraints
    )
    model = read_osim_model(_write(tmp_path, text))
    assert model.other_constraints == ("PointOnLineConstraint loop",)


# --- small models --------------------------------------------------------------------------


def test_types_strains_and_disabled(tmp_path):
    forces = [
        _muscle_xml("Thelen2003Muscle", "thelen", "<FmaxTendonStrain>0.04</FmaxTendonStrain>"),
        _muscle_xml(
            "DeGrooteFregly2016Muscle",
            "dgf",
            "<tendon_strain_at_one_norm_force>0.05</tendon_strain_at_one_norm_force>",
        ),
        _muscle_xml(
            "Millard2012EquilibriumMuscle",
            "millard",
            "<TendonForceLengthCurve><strain_at_one_norm_force>0.06</strain_at_one_norm_force>"
            "</TendonForceLengthCurve>",
        ),
        _muscle_xml("Thelen2003Muscle", "off3", "<isDisabled>true</isDisabled>"),
        _muscle_xml("Millard2012EquilibriumMuscle", "off4", "<appliesForce>false</appliesForce>"),
        '<CoordinateActuator name="reserve"><optimal_force>1</optimal_force></CoordinateActuator>',
    ]
    model = read_osim_model(_write(tmp_path, _model_xml(forces)))
    assert model.muscle_names == ("thelen", "dgf", "millard")
    assert model.muscle_types == {
        "thelen": "Thelen2003Muscle",
        "dgf": "DeGrooteFregly2016Muscle",
        "millard": "Millard2012EquilibriumMuscle",
    }
    assert model.tendon_strain_at_one_norm_force == pytest.approx(
        {"thelen": 0.04, "dgf": 0.05, "millard": 0.06}
    )
    assert model.disabled_muscles == ("off3", "off4")
    assert model.other_forces == {"reserve": "CoordinateActuator"}
    dgf = model.muscle("dgf")
    assert dgf.max_isometric_force_N == 1000
    assert dgf.max_contraction_velocity_m_per_s == pytest.approx(1.0)


def test_path_actuators_are_other_forces_not_muscles(tmp_path):
    """A McKibben actuator (an exoskeleton's) or a PathActuator is no Muscle to OpenSim, whose
    muscle analysis never reports it: skipped as another force without a warning, also when it
    carries muscle-like properties (was: refused for a missing max_isometric_force, or read as
    a muscle that was then dropped from the automatic selection without a note)."""
    forces = [
        _muscle_xml("Thelen2003Muscle", "soleus_r"),
        '<McKibbenActuator name="exo_ankle"><optimal_force>1000</optimal_force>'
        "<thread_stiffness>0</thread_stiffness><number_of_turns>1.5</number_of_turns>"
        "</McKibbenActuator>",
        _muscle_xml("McKibbenActuator", "looks_like_a_muscle"),
        '<PathActuator name="cable"><optimal_force>100</optimal_force></PathActuator>',
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = read_osim_model(_write(tmp_path, _model_xml(forces)))
    assert model.muscle_names == ("soleus_r",)
    assert model.other_forces == {
        "exo_ankle": "McKibbenActuator",
        "looks_like_a_muscle": "McKibbenActuator",
        "cable": "PathActuator",
    }


def test_unknown_force_warns(tmp_path):
    forces = [_muscle_xml("Thelen2003Muscle", "m"), '<WeirdForce name="w"><a>1</a></WeirdForce>']
    path = _write(tmp_path, _model_xml(forces), "weird.osim")
    with pytest.warns(UserWarning, match="weird.osim.*'WeirdForce'.*w"):
        model = read_osim_model(path)
    assert model.muscle_names == ("m",)


def test_custom_joint_motion_types(tmp_path):
    coordinates = """
    <CustomJoint name="j">
      <coordinates>
        <Coordinate name="rot"><default_value>0</default_value></Coordinate>
        <Coordinate name="tra"><default_value>0.5</default_value>
          <range>-1 2</range><locked>true</locked></Coordinate>
        <Coordinate name="spl"/>
      </coordinates>
      <SpatialTransform>
        <TransformAxis name="rotation1"><coordinates>rot</coordinates><axis>0 0 1</axis>
          <LinearFunction name="function"><coefficients> -1 0</coefficients></LinearFunction>
        </TransformAxis>
        <TransformAxis name="rotation2"><coordinates>spl</coordinates><axis>0 1 0</axis>
          <SimmSpline name="function"><x>0 1</x><y>0 2</y></SimmSpline>
        </TransformAxis>
        <TransformAxis name="translation1"><coordinates>tra</coordinates><axis>1 0 0</axis>
          <LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>
        </TransformAxis>
      </SpatialTransform>
    </CustomJoint>"""
    path = _write(
        tmp_path, _model_xml([_muscle_xml("Thelen2003Muscle", "m")], "40000", coordinates)
    )
    coords = read_osim_model(path).coordinates
    assert {n: c.motion_type for n, c in coords.items()} == {
        "rot": "rotational",
        "tra": "translational",
        "spl": "coupled",
    }
    assert coords["tra"].locked and coords["tra"].range == (-1.0, 2.0)
    assert coords["tra"].default_value == 0.5 and not coords["rot"].locked


# --- bad input -----------------------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "absent.osim"
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    assert "absent.osim" in str(info.value) and "does not exist" in str(info.value)


def test_malformed_xml(tmp_path):
    text = _model_xml([_muscle_xml("Thelen2003Muscle", "m")]).replace("</Model>", "</Modl>")
    path = _write(tmp_path, text, "broken.osim")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    message = str(info.value)
    assert "broken.osim" in message and "line 6" in message and "column" in message


def test_no_muscles(tmp_path):
    forces = [_muscle_xml("Thelen2003Muscle", "off", "<isDisabled>true</isDisabled>")]
    path = _write(tmp_path, _model_xml(forces), "nomuscle.osim")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    message = str(info.value)
    assert "nomuscle.osim" in message and "no enabled muscles" in message
    assert "1 disabled" in message


def test_missing_parameter(tmp_path):
    forces = [_muscle_xml("Millard2012EquilibriumMuscle", "vasti_r", tendon_slack_length=None)]
    path = _write(tmp_path, _model_xml(forces), "missing.osim")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    message = str(info.value)
    assert "missing.osim" in message and "'vasti_r'" in message
    assert "<tendon_slack_length>" in message and "missing" in message


@pytest.mark.parametrize(
    ("prop", "value"),
    [
        ("max_isometric_force", "0"),
        ("optimal_fiber_length", "-0.1"),
        ("max_contraction_velocity", "0"),
        ("tendon_slack_length", "abc"),
    ],
)
def test_bad_parameter(tmp_path, prop, value):
    forces = [_muscle_xml("Thelen2003Muscle", "soleus_r", **{prop: value})]
    path = _write(tmp_path, _model_xml(forces), "bad.osim")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    message = str(info.value)
    assert "bad.osim" in message and "'soleus_r'" in message and f"<{prop}>" in message


def test_bad_pennation(tmp_path):
    forces = [_muscle_xml("Thelen2003Muscle", "pen", pennation_angle_at_optimal="1.6")]
    path = _write(tmp_path, _model_xml(forces), "pen.osim")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(path)
    message = str(info.value)
    assert "pen.osim" in message and "'pen'" in message and "pennation_angle_at_optimal" in message


def test_a_forceset_in_a_file_of_its_own_is_read_from_beside_the_model(tmp_path):
    forces = [
        _muscle_xml("Millard2012EquilibriumMuscle", "soleus_r"),
        _muscle_xml("Thelen2003Muscle", "tib_ant_r", "<isDisabled>true</isDisabled>"),
    ]
    inline = read_osim_model(_write(tmp_path, _model_xml(forces), "inline.osim"))
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "forces.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
        f'<ForceSet name="forceset"><objects>{"".join(forces)}</objects></ForceSet>'
        "</OpenSimDocument>\n"
    )
    text = _model_xml([]).replace(
        '<ForceSet name="forceset"><objects></objects></ForceSet>', '<ForceSet file="forces.xml"/>'
    )
    assert 'file="forces.xml"' in text
    split = read_osim_model(_write(folder, text, "split.osim"))
    assert split.muscles == inline.muscles and split.muscle_names == ("soleus_r",)
    assert split.muscle_types == inline.muscle_types
    assert split.disabled_muscles == ("tib_ant_r",)

    (folder / "forces.xml").unlink()
    with pytest.raises(OsimModelError) as info:
        read_osim_model(folder / "split.osim")
    message = str(info.value)
    assert "split.osim" in message and "'forces.xml'" in message and "does not exist" in message
    assert "no enabled muscles" not in message


def _split_off(model_path, folder, tags):
    """A copy of ``model_path`` in ``folder`` with the sets ``tags`` moved into files of their
    own (``<JointSet file="JointSet.xml"/>``), as OpenSim can read them."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(model_path)
    model = tree.getroot().find("Model")
    for tag in tags:
        element = model.find(tag)
        document = ET.Element("OpenSimDocument", {"Version": tree.getroot().get("Version")})
        document.append(element)
        ET.ElementTree(document).write(folder / f"{tag}.xml")
        index = list(model).index(element) if element in list(model) else len(model)
        model.remove(element)
        model.insert(index, ET.Element(tag, {"file": f"{tag}.xml"}))
    tree.write(folder / "split.osim")
    return folder / "split.osim"


@pytest.mark.parametrize(
    "model_file,joints",
    [
        ("gait10dof18musc_walking/subject01.osim", "JointSet"),  # OpenSim 4: the JointSet
        ("gait2392_walking/subject1.osim", "BodySet"),  # OpenSim 3: joints inside the bodies
        ("rajagopal_walking_3d/subject_walk_scaled.osim", "JointSet"),  # with couplers
    ],
)
def test_sets_kept_in_files_of_their_own(shared_dir, tmp_path, model_file, joints):
    """OpenSim reads a JointSet, BodySet, ConstraintSet or ForceSet from the file its
    ``file`` attribute names; so do we, and the coordinates (with their coupler constraints)
    and constraints are the same as in the model that has them inline."""
    original_path = shared_dir / "data" / model_file
    original = read_osim_model(original_path)
    import xml.etree.ElementTree as ET

    model = ET.parse(original_path).getroot().find("Model")
    tags = [t for t in ("BodySet", "JointSet", "ConstraintSet", "ForceSet") if model.find(t)
            is not None]
    assert "ForceSet" in tags and joints in tags
    split = read_osim_model(_split_off(original_path, tmp_path, tags))
    assert len(original.coordinates) > 5
    assert split.coordinates == original.coordinates
    assert split.other_constraints == original.other_constraints
    assert split.muscles == original.muscles
    if "rajagopal" in model_file:  # the ConstraintSet's couplers reach the coordinates
        assert "ConstraintSet" in tags
        assert split.coordinates["knee_angle_r_beta"].has_coupler_constraint

    (tmp_path / f"{joints}.xml").unlink()
    with pytest.raises(OsimModelError) as info:
        read_osim_model(tmp_path / "split.osim")
    message = str(info.value)
    assert "split.osim" in message and f"'{joints}.xml'" in message
    assert f"reads its {joints}" in message and "does not exist" in message
    (tmp_path / f"{joints}.xml").mkdir()
    with pytest.raises(OsimModelError, match="is a folder"):
        read_osim_model(tmp_path / "split.osim")


def test_nested_includes_are_read_relative_to_the_model(shared_dir, tmp_path):
    """An OpenSim 3 joint's CoordinateSet in a file named inside the included BodySet file:
    OpenSim reads both paths relative to the model's folder."""
    import xml.etree.ElementTree as ET

    original_path = shared_dir / "data/gait2392_walking/subject1.osim"
    original = read_osim_model(original_path)
    split_path = _split_off(original_path, tmp_path, ["BodySet"])
    (tmp_path / "sets").mkdir()
    (tmp_path / "BodySet.xml").rename(tmp_path / "sets" / "BodySet.xml")
    split_path.write_text(split_path.read_text().replace('file="BodySet.xml"',
                                                         'file="sets/BodySet.xml"'))
    tree = ET.parse(tmp_path / "sets" / "BodySet.xml")
    knee = next(j for j in tree.iter("CustomJoint") if j.get("name") == "knee_r")
    coordinates = knee.find("CoordinateSet")
    document = ET.Element("OpenSimDocument", {"Version": "30000"})
    document.append(coordinates)
    ET.ElementTree(document).write(tmp_path / "sets" / "knee_coordinates.xml")
    index = list(knee).index(coordinates) if coordinates in list(knee) else len(knee)
    knee.remove(coordinates)
    knee.insert(index, ET.Element("CoordinateSet", {"file": "sets/knee_coordinates.xml"}))
    tree.write(tmp_path / "sets" / "BodySet.xml")

    split = read_osim_model(split_path)
    assert split.coordinates == original.coordinates
    assert split.coordinates["knee_angle_r"].joint == "knee_r"

    (tmp_path / "sets" / "knee_coordinates.xml").unlink()
    with pytest.raises(OsimModelError) as info:
        read_osim_model(split_path)
    message = str(info.value)
    assert "included file" in message and "BodySet.xml" in message
    assert "'sets/knee_coordinates.xml'" in message and "reads its CoordinateSet" in message


def _model_with_joint_set_file():
    """A one-muscle model whose JointSet is read from joints.xml beside it."""
    text = _model_xml([_muscle_xml("Thelen2003Muscle", "soleus_r")]).replace(
        "<JointSet><objects></objects></JointSet>", '<JointSet file="joints.xml"/>'
    )
    assert 'file="joints.xml"' in text
    return text


def test_a_cycle_of_includes_is_refused(tmp_path):
    text = _model_with_joint_set_file()
    (tmp_path / "joints.xml").write_text(
        '<OpenSimDocument Version="40000"><JointSet><objects>'
        '<PinJoint name="knee" file="joints.xml"/></objects></JointSet></OpenSimDocument>'
    )
    with pytest.raises(OsimModelError, match="in a cycle"):  # a joint naming its own file
        read_osim_model(_write(tmp_path, text))
    (tmp_path / "joints.xml").write_text(
        '<OpenSimDocument Version="40000"><JointSet file="joints.xml"/></OpenSimDocument>'
    )
    with pytest.raises(OsimModelError, match="in a cycle"):
        read_osim_model(_write(tmp_path, text))


def test_a_malformed_included_file_names_the_model_that_includes_it(tmp_path):
    text = _model_with_joint_set_file()
    (tmp_path / "joints.xml").write_text("<OpenSimDocument><JointSet>")
    with pytest.raises(OsimModelError) as info:
        read_osim_model(_write(tmp_path, text))
    message = str(info.value)
    assert "joints.xml" in message and "not well-formed XML" in message
    assert "named by model file" in message and "model.osim" in message


def test_set_file_without_the_set(tmp_path):
    text = _model_with_joint_set_file()
    (tmp_path / "joints.xml").write_text('<OpenSimDocument Version="40000"><BodySet/>'
                                         "</OpenSimDocument>")
    with pytest.raises(OsimModelError, match=r"JointSet file .*joints\.xml.* holds no <JointSet>"):
        read_osim_model(_write(tmp_path, text))


def test_inspect_notes_clamped_and_locked_coordinates(tmp_path):
    from typer.testing import CliRunner

    from muscle_redundancy.cli import app

    coordinates = """
    <PinJoint name="knee_r"><coordinates>
      <Coordinate name="knee_angle_r"><range>-2 0.2</range><clamped>true</clamped></Coordinate>
    </coordinates></PinJoint>
    <PinJoint name="ankle_r"><coordinates>
      <Coordinate name="ankle_angle_r"><locked>true</locked></Coordinate>
    </coordinates></PinJoint>
    <PinJoint name="hip_r"><coordinates>
      <Coordinate name="hip_flexion_r"></Coordinate>
    </coordinates></PinJoint>"""
    forces = [_muscle_xml("Thelen2003Muscle", "m")]
    path = _write(tmp_path, _model_xml(forces, coordinates=coordinates), "clamped.osim")
    assert read_osim_model(path).coordinates["knee_angle_r"].clamped
    result = CliRunner().invoke(app, ["inspect", str(path)], terminal_width=200)
    assert result.exit_code == 0, result.output
    rows = {line.split()[1]: line for line in result.output.splitlines() if "_r " in line}
    assert "clamped" in rows["knee_angle_r"] and "locked" not in rows["knee_angle_r"]
    assert "locked" in rows["ankle_angle_r"] and "clamped" not in rows["ankle_angle_r"]
    assert "clamped" not in rows["hip_flexion_r"] and "locked" not in rows["hip_flexion_r"]
