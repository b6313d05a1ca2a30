"""Tests of reading muscle geometry from a MuscleAnalysis output folder."""

from __future__ import annotations

import numpy as np
import pytest

from muscle_redundancy.io.muscle_analysis_folder import (
    MuscleAnalysisFolderError,
    read_muscle_analysis_folder,
)
from muscle_redundancy.io.storage import read_storage, write_storage

TIME_S = np.array([0.0, 0.01, 0.02])


def _make_folder(tmp_path, coordinates=("knee_angle_r", "ankle_angle_r"), muscles=("a", "b")):
    folder = tmp_path / "ma"
    folder.mkdir()
    lengths = {m: 0.3 + 0.01 * i + TIME_S for i, m in enumerate(muscles)}
    write_storage(folder / "run_MuscleAnalysis_Length.sto", TIME_S, lengths, name="Length")
    for j, c in enumerate(coordinates):
        arms = {m: np.full(3, 0.01 * (i + 1) + 0.1 * j) for i, m in enumerate(muscles)}
        write_storage(folder / f"run_MuscleAnalysis_MomentArm_{c}.sto", TIME_S, arms)
    return folder


def test_real_gait2392_folder(shared_dir):
    folder = shared_dir / "data/gait2392_walking/muscle_analysis"
    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    geometry = read_muscle_analysis_folder(folder, coords, ["soleus_r", "med_gas_r", "rect_fem_r"])
    assert geometry.muscle_names == ("soleus_r", "med_gas_r", "rect_fem_r")
    assert geometry.coordinate_names == tuple(coords)
    assert geometry.lengths_m.shape == (87, 3)
    assert geometry.moment_arms_m.shape == (87, 3, 3)
    length = read_storage(folder / "Walking_IK_MuscleAnalysis_Length.sto")
    np.testing.assert_array_equal(geometry.lengths_m[:, 0], length.column("soleus_r"))
    # the soleus crosses the ankle only, the rectus femoris hip and knee
    assert np.all(geometry.moment_arms_m[:, 0, :2] == 0)
    assert np.all(geometry.moment_arms_m[:, 0, 2] < 0)
    assert np.all(geometry.moment_arms_m[:, 2, 0] != 0)


def test_real_folder_all_muscles(shared_dir):
    folder = shared_dir / "data/gait2392_walking/muscle_analysis"
    geometry = read_muscle_analysis_folder(folder, ["knee_angle_r"])
    assert len(geometry.muscle_names) == 92
    assert geometry.moment_arms_m.shape == (87, 92, 1)


def test_small_folder_values(tmp_path):
    folder = _make_folder(tmp_path)
    geometry = read_muscle_analysis_folder(folder, ["ankle_angle_r", "knee_angle_r"], ["b", "a"])
    np.testing.assert_allclose(geometry.lengths_m[:, 0], 0.31 + TIME_S)
    np.testing.assert_allclose(geometry.moment_arms_m[0], [[0.12, 0.02], [0.11, 0.01]])


def test_missing_folder(tmp_path):
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(tmp_path / "absent", ["knee_angle_r"])
    assert "absent" in str(info.value) and "does not exist" in str(info.value)


def test_no_length_file(tmp_path):
    folder = _make_folder(tmp_path)
    (folder / "run_MuscleAnalysis_Length.sto").unlink()
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(folder, ["knee_angle_r"])
    assert str(folder) in str(info.value) and "_MuscleAnalysis_Length.sto" in str(info.value)


def test_missing_moment_arm_file(tmp_path):
    folder = _make_folder(tmp_path)
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(folder, ["knee_angle_r", "hip_flexion_r"])
    message = str(info.value)
    assert str(folder) in message and "'hip_flexion_r'" in message
    assert "ankle_angle_r, knee_angle_r" in message  # the coordinates that have a file


def test_unknown_muscle(tmp_path):
    folder = _make_folder(tmp_path)
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(folder, ["knee_angle_r"], ["a", "soleus_r"])
    message = str(info.value)
    assert "run_MuscleAnalysis_Length.sto" in message and "'soleus_r'" in message


def test_muscle_columns_disagree(tmp_path):
    folder = _make_folder(tmp_path)
    write_storage(
        folder / "run_MuscleAnalysis_MomentArm_knee_angle_r.sto",
        TIME_S,
        {"a": np.zeros(3), "c": np.zeros(3)},
        overwrite=True,
    )
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(folder, ["knee_angle_r"])
    message = str(info.value)
    assert "MomentArm_knee_angle_r.sto" in message and "'b'" in message and "'c'" in message
    with pytest.raises(MuscleAnalysisFolderError, match="no column for muscle.*'b'"):
        read_muscle_analysis_folder(folder, ["knee_angle_r"], ["b"])
    # a muscle present in all files is fine
    geometry = read_muscle_analysis_folder(folder, ["knee_angle_r"], ["a"])
    assert geometry.muscle_names == ("a",)


def test_times_disagree(tmp_path):
    folder = _make_folder(tmp_path)
    write_storage(
        folder / "run_MuscleAnalysis_MomentArm_ankle_angle_r.sto",
        TIME_S + np.array([0.0, 0.0, 0.005]),
        {"a": np.zeros(3), "b": np.zeros(3)},
        overwrite=True,
    )
    with pytest.raises(MuscleAnalysisFolderError) as info:
        read_muscle_analysis_folder(folder, ["ankle_angle_r"])
    message = str(info.value)
    assert "MomentArm_ankle_angle_r.sto" in message and "row 3" in message


def test_several_runs_need_prefix(tmp_path):
    folder = _make_folder(tmp_path)
    write_storage(folder / "other_MuscleAnalysis_Length.sto", TIME_S, {"a": np.ones(3)})
    with pytest.raises(MuscleAnalysisFolderError, match="prefix="):
        read_muscle_analysis_folder(folder, ["knee_angle_r"])
    geometry = read_muscle_analysis_folder(folder, ["knee_angle_r"], prefix="run")
    assert geometry.muscle_names == ("a", "b")


def test_the_cache_key_follows_a_forceset_the_model_reads_from_a_file(tmp_path):
    """A model with <ForceSet file="forces.xml"/> has its muscle paths in that file: editing it
    must not reuse the analysis cached for the old paths (no OpenSim needed)."""
    from muscle_redundancy.io.muscle_analysis import _cache_key

    model = tmp_path / "split.osim"
    model.write_text('<OpenSimDocument><Model><ForceSet file="forces.xml"/></Model>'
                     "</OpenSimDocument>\n")
    motion = tmp_path / "motion.mot"
    motion.write_text("m\nendheader\ntime\tq\n0\t0\n")
    forces = tmp_path / "forces.xml"

    def key():
        return _cache_key(model, motion, None, ["q"], None, None, 1)

    forces.write_text("<ForceSet><objects><Thelen2003Muscle name='a'/></objects></ForceSet>")
    first = key()
    assert key() == first
    forces.write_text("<ForceSet><objects><Thelen2003Muscle name='b'/></objects></ForceSet>")
    assert key() != first


def test_the_cache_key_follows_nested_and_single_quoted_includes(tmp_path):
    """A BodySet in a file (single-quoted attribute) whose joint reads its CoordinateSet from
    another file: editing the inner file changes the key too."""
    from muscle_redundancy.io.muscle_analysis import _cache_key, included_files

    model = tmp_path / "split.osim"
    model.write_text("<OpenSimDocument><Model><BodySet file='sets/bodies.xml'/></Model>"
                     "</OpenSimDocument>\n")
    (tmp_path / "sets").mkdir()
    (tmp_path / "sets" / "bodies.xml").write_text(
        '<BodySet><objects><Body name="tibia"><CustomJoint name="knee">'
        '<CoordinateSet file="sets/knee.xml"/></CustomJoint></Body></objects></BodySet>'
    )
    inner = tmp_path / "sets" / "knee.xml"
    motion = tmp_path / "motion.mot"
    motion.write_text("m\nendheader\ntime\tq\n0\t0\n")

    def key():
        return _cache_key(model, motion, None, ["q"], None, None, 1)

    inner.write_text('<CoordinateSet><objects><Coordinate name="q"/></objects></CoordinateSet>')
    assert set(included_files(model)) == {"sets/bodies.xml", "sets/knee.xml"}
    first = key()
    inner.write_text('<CoordinateSet><objects><Coordinate name="q2"/></objects></CoordinateSet>')
    assert key() != first


def test_the_cache_key_of_an_older_model_with_includes_changed_with_its_inlining(
    tmp_path, monkeypatch
):
    """An OpenSim 3 model with includes reaches OpenSim inlined now; a result cached when
    OpenSim got it with its includes dropped (and still loaded it) is not reused."""
    from muscle_redundancy.io import muscle_analysis as ma

    (tmp_path / "constraints.xml").write_text("<ConstraintSet><objects/></ConstraintSet>")
    model = tmp_path / "old.osim"
    model.write_text('<OpenSimDocument Version="30000"><Model><ConstraintSet '
                     'file="constraints.xml"/></Model></OpenSimDocument>')
    motion = tmp_path / "motion.mot"
    motion.write_text("m\nendheader\ntime\tq\n0\t0\n")
    inlined = ma._cache_key(model, motion, None, ["q"], None, None, 1)
    monkeypatch.setattr(ma, "document_version", lambda path: 40000)  # as if read as it is
    assert ma._cache_key(model, motion, None, ["q"], None, None, 1) != inlined


def test_an_opensim3_model_with_includes_is_handed_to_opensim_inlined(tmp_path):
    """OpenSim 4.6 drops the objects an OpenSim 3 model reads from files of its own; the muscle
    analysis hands OpenSim a copy in its scratch folder with them inlined (nested ones too),
    leaving the user's files as they are. OpenSim 4 models and models without includes are
    handed over as they are (no OpenSim needed here)."""
    import xml.etree.ElementTree as ET

    from muscle_redundancy.io.muscle_analysis import (
        MuscleAnalysisError,
        _inlined_note,
        _model_for_opensim,
    )

    (tmp_path / "forces.xml").write_text(
        '<OpenSimDocument Version="30000"><ForceSet name="forces"><objects>'
        '<Thelen2003Muscle name="soleus_r"><max_isometric_force>3000</max_isometric_force>'
        "</Thelen2003Muscle></objects></ForceSet></OpenSimDocument>"
    )
    (tmp_path / "bodies.xml").write_text(
        '<OpenSimDocument Version="30000"><BodySet><objects><Body name="tibia_r"><Joint>'
        '<PinJoint name="knee_r"><CoordinateSet file="knee.xml"/></PinJoint></Joint></Body>'
        "</objects></BodySet></OpenSimDocument>"
    )
    knee = ('<CoordinateSet><objects><Coordinate name="knee_angle_r"/></objects>'
            "</CoordinateSet>")
    (tmp_path / "knee.xml").write_text(f'<OpenSimDocument Version="30000">{knee}</OpenSimDocument>')
    old = tmp_path / "old.osim"
    old.write_text('<OpenSimDocument Version="30000"><Model name="m"><BodySet file="bodies.xml"/>'
                   '<ForceSet file="forces.xml"/></Model></OpenSimDocument>')
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    scratch = tmp_path / "scratch"
    scratch.mkdir()

    copy = _model_for_opensim(old, scratch)
    assert copy == scratch / "old.osim"
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    model = ET.parse(copy).getroot().find("Model")
    assert ET.parse(copy).getroot().get("Version") == "30000"
    assert not [e.tag for e in model.iter() if e.get("file")]  # nothing left to include
    muscle = model.find("ForceSet/objects/Thelen2003Muscle")
    assert muscle.get("name") == "soleus_r" and muscle.findtext("max_isometric_force") == "3000"
    coordinate = model.find("BodySet/objects/Body/Joint/PinJoint/CoordinateSet/objects/Coordinate")
    assert coordinate.get("name") == "knee_angle_r"
    note = _inlined_note(old, copy)
    assert "copy of this OpenSim 3 model" in note and "bodies.xml" in note and "knee.xml" in note
    assert _inlined_note(old, old) == ""

    new = tmp_path / "new.osim"
    new.write_text(old.read_text().replace("30000", "40000"))
    assert _model_for_opensim(new, scratch) == new
    inline = tmp_path / "inline.osim"
    inline.write_text('<OpenSimDocument Version="30000"><Model><ForceSet><objects/></ForceSet>'
                      "</Model></OpenSimDocument>")
    assert _model_for_opensim(inline, scratch) == inline
    assert sorted(p.name for p in scratch.iterdir()) == ["old.osim"]

    # OpenSim updates each file from its own version (10500 without <OpenSimDocument>): one
    # document cannot keep a mix, which is refused naming the file
    (tmp_path / "knee.xml").write_text(knee)
    with pytest.raises(MuscleAnalysisError) as info:
        _model_for_opensim(old, scratch)
    message = str(info.value)
    assert "old.osim" in message and "format version 30000" in message
    assert "knee.xml' (version 10500)" in message and "bodies.xml" not in message
    assert info.value.input_error
    # a model without <OpenSimDocument> is older than OpenSim 4's format too: inlined
    (tmp_path / "knee.xml").write_text(knee)
    (tmp_path / "bodies.xml").write_text(
        (tmp_path / "bodies.xml").read_text().split(">", 1)[1].rsplit("<", 1)[0]
    )
    (tmp_path / "forces.xml").write_text(
        (tmp_path / "forces.xml").read_text().split(">", 1)[1].rsplit("<", 1)[0]
    )
    bare = tmp_path / "bare.osim"
    bare.write_text('<Model name="m"><BodySet file="bodies.xml"/><ForceSet file="forces.xml"/>'
                    "</Model>")
    inlined = ET.parse(_model_for_opensim(bare, scratch)).getroot()
    assert inlined.tag == "Model" and inlined.find("ForceSet/objects/Thelen2003Muscle") is not None
    # a model that is not XML is OpenSim's to report, as a prestarted worker does
    (tmp_path / "broken.osim").write_text('<OpenSimDocument Version="30000"><Model>')
    assert _model_for_opensim(tmp_path / "broken.osim", scratch) == tmp_path / "broken.osim"
