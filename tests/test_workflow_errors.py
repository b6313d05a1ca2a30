"""Real-trial workflow: bad inputs give clear TrialInputErrors naming the file, column or muscle;
`mrs solve` exit codes (0 converged, 1 not converged, 2 bad input); an existing output folder
is refused and left untouched. Also the preprocessing pieces (filter, selection, overrides).

Bad files are modified copies of the shared gait2392 data written into pytest's tmp_path.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from muscle_redundancy.cli import app
from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.io.preprocessing import (
    _ALIASES,
    OVERRIDABLE_PARAMETERS,
    apply_overrides,
    lowpass,
    select_spanning_muscles,
)
from muscle_redundancy.io.storage import StorageError, read_storage, write_storage
from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
from muscle_redundancy.problem.muscles import Muscle
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.workflow import TrialInputError, load_trial, solve_config

COORDS = ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r"]
SMALL_MUSCLES = [
    "med_gas_r",
    "lat_gas_r",
    "soleus_r",
    "tib_ant_r",
    "vas_int_r",
    "rect_fem_r",
    "bifemsh_r",
]


@pytest.fixture()
def g2392(shared_dir: Path) -> Path:
    return shared_dir / "data" / "gait2392_walking"


def toml_text(d: Path, **fields) -> str:
    base = {
        "name": "'gait2392'",
        "model": f"'{d / 'subject1.osim'}'",
        "motion": f"'{d / 'Walking_IK.mot'}'",
        "moments": f"'{d / 'Walking_ID.sto'}'",
        "muscle_analysis": f"'{d / 'muscle_analysis'}'",
        "coordinates": str(COORDS),
        "window_s": "[0.6, 1.9]",
    }
    sections = {k: v for k, v in fields.items() if isinstance(v, dict)}
    base.update({k: v for k, v in fields.items() if not isinstance(v, dict)})
    lines = [f"{k} = {v}" for k, v in base.items() if v is not None]
    for section, values in sections.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def write_toml(folder: Path, d: Path, **fields) -> Path:
    path = folder / "trial.toml"
    path.write_text(toml_text(d, **fields))
    return path


def config(tmp_path: Path, d: Path, **fields) -> TrialConfig:
    return TrialConfig.from_toml(write_toml(tmp_path, d, **fields))


def modified_copy(
    src: Path,
    dst: Path,
    drop: str | None = None,
    nan_at: tuple | None = None,
    duplicate_row: int | None = None,
    swap_rows: int | None = None,
) -> Path:
    table = read_storage(src)
    labels, values, time = list(table.labels), table.values.copy(), table.time_s.copy()
    if drop is not None:
        keep = [i for i, lab in enumerate(labels) if lab != drop]
        labels, values = [labels[i] for i in keep], values[:, keep]
    if nan_at is not None:
        values[nan_at[0], labels.index(nan_at[1])] = np.nan
    lines = None
    if duplicate_row is not None or swap_rows is not None:
        write_storage(dst, time, (labels, values), in_degrees=table.in_degrees, overwrite=True)
        lines = dst.read_text().splitlines()
        start = next(i for i, ln in enumerate(lines) if ln.startswith("time")) + 1
        k = start + (duplicate_row if duplicate_row is not None else swap_rows)
        if duplicate_row is not None:
            lines.insert(k, lines[k])
        else:
            lines[k], lines[k + 1] = lines[k + 1], lines[k]
        dst.write_text("\n".join(lines) + "\n")
        return dst
    if nan_at is not None:  # write_storage refuses NaN: write by hand
        text = [
            "nan-test",
            "version=1",
            f"nRows={len(time)}",
            f"nColumns={len(labels) + 1}",
            "inDegrees=no",
            "endheader",
            "\t".join(["time", *labels]),
        ]
        text += [
            "\t".join(repr(float(x)) for x in (t, *row))
            for t, row in zip(time, values, strict=True)
        ]
        dst.write_text("\n".join(text) + "\n")
        return dst
    write_storage(dst, time, (labels, values), in_degrees=table.in_degrees, overwrite=True)
    return dst


# ----------------------------------------------------------------------------- good input
def test_gait2392_loads_43_muscles_and_clips_the_window(tmp_path, g2392):
    cfg = config(tmp_path, g2392, window_s="[0.516, 1.95]")
    with pytest.warns(UserWarning, match="clipped"):
        trial = load_trial(cfg)
    assert len(trial.muscles) == 43
    assert trial.window_s[0] == pytest.approx(0.51666667)
    assert trial.window_s[1] == pytest.approx(1.95)
    assert trial.coordinate_names == tuple(COORDS)
    assert "clipped" in trial.metadata["notes"][0]


def test_relative_paths_resolve_against_the_toml_folder(tmp_path, g2392):
    folder = tmp_path / "cfg"
    folder.mkdir()
    for name in ("subject1.osim", "Walking_IK.mot", "Walking_ID.sto"):
        (folder / name).symlink_to(g2392 / name)
    (folder / "ma").symlink_to(g2392 / "muscle_analysis")
    path = folder / "trial.toml"
    path.write_text(
        "model = 'subject1.osim'\nmotion = 'Walking_IK.mot'\nmoments = 'Walking_ID.sto'\n"
        "muscle_analysis = 'ma'\ncoordinates = ['ankle_angle_r']\noutput = 'out'\n"
    )
    cfg = TrialConfig.from_toml(path)
    assert cfg.model == folder / "subject1.osim"
    assert cfg.output == folder / "out"
    assert cfg.name == "trial"
    trial = load_trial(cfg)
    assert set(trial.muscle_names) >= {"soleus_r", "med_gas_r", "tib_ant_r"}


def test_overrides_by_pattern(tmp_path, g2392):
    cfg = config(tmp_path, g2392, overrides={'"soleus_r|*gas_r"': "{tendon_stiffness = 20}"})
    trial = load_trial(cfg)
    kt = {m.name: m.tendon_stiffness for m in trial.muscles}
    assert kt["soleus_r"] == kt["med_gas_r"] == kt["lat_gas_r"] == 20
    assert kt["tib_ant_r"] is None


# ----------------------------------------------------------------------------- bad input
def test_unknown_coordinate(tmp_path, g2392):
    cfg = config(tmp_path, g2392, coordinates="['hip_flexon_r']")
    with pytest.raises(TrialInputError, match="hip_flexon_r") as error:
        load_trial(cfg)
    assert "subject1.osim" in str(error.value) and "hip_flexion_r" in str(error.value)


def test_a_model_without_coordinates_says_so(tmp_path, g2392):
    import xml.etree.ElementTree as ET

    tree = ET.parse(g2392 / "subject1.osim")
    bodies = tree.getroot().find("Model/BodySet/objects")
    for body in list(bodies):
        bodies.remove(body)
    tree.write(tmp_path / "no_joints.osim")
    cfg = config(tmp_path, g2392, model=f"'{tmp_path / 'no_joints.osim'}'")
    with pytest.raises(TrialInputError) as error:
        load_trial(cfg)
    text = str(error.value)
    assert "no_joints.osim" in text and "'hip_flexion_r'" in text
    assert "No coordinate was found in its joints" in text and "Its coordinates are" not in text


def test_missing_moment_column_lists_the_moment_columns(tmp_path, g2392):
    bad = modified_copy(g2392 / "Walking_ID.sto", tmp_path / "ID.sto", drop="knee_angle_r_moment")
    cfg = config(tmp_path, g2392, moments=f"'{bad}'")
    with pytest.raises(TrialInputError) as error:
        load_trial(cfg)
    text = str(error.value)
    assert "knee_angle_r_moment" in text and str(bad) in text
    assert "hip_flexion_r_moment" in text  # lists what exists


def test_missing_coordinate_column_in_the_motion(tmp_path, g2392):
    bad = modified_copy(g2392 / "Walking_IK.mot", tmp_path / "IK.mot", drop="ankle_angle_r")
    cfg = config(tmp_path, g2392, motion=f"'{bad}'")
    with pytest.raises(TrialInputError, match="ankle_angle_r") as error:
        load_trial(cfg)
    assert str(bad) in str(error.value) and "knee_angle_r" in str(error.value)


@pytest.mark.parametrize("kind", ["duplicate", "decreasing"])
def test_bad_time_stamps_surface_the_reader_message(tmp_path, g2392, kind):
    dst = tmp_path / "ID.sto"
    if kind == "duplicate":
        bad = modified_copy(g2392 / "Walking_ID.sto", dst, duplicate_row=10)
        pattern = "repeats"
    else:
        bad = modified_copy(g2392 / "Walking_ID.sto", dst, swap_rows=10)
        pattern = "must increase"
    cfg = config(tmp_path, g2392, moments=f"'{bad}'")
    with pytest.raises(TrialInputError, match=pattern) as error:
        load_trial(cfg)
    assert str(bad) in str(error.value) and "line" in str(error.value)


def test_repeated_time_stamps_are_refused_with_the_setting_that_keeps_the_first(
    tmp_path, g2392
):
    bad = modified_copy(g2392 / "Walking_IK.mot", tmp_path / "IK.mot", duplicate_row=10)
    with pytest.raises(TrialInputError, match="repeats") as error:
        load_trial(config(tmp_path, g2392, motion=f"'{bad}'"))
    assert "repeated_time_stamps = 'keep-first'" in str(error.value)
    assert "--set repeated_time_stamps=keep-first" in str(error.value)


@pytest.mark.parametrize("field, source", [("motion", "Walking_IK.mot"),
                                           ("moments", "Walking_ID.sto")])
def test_keep_first_drops_repeated_rows_with_a_note(tmp_path, g2392, field, source):
    """repeated_time_stamps = 'keep-first': the later row of each repeated time stamp is
    dropped, the trial is the one of the file without it, and a note names the file and the
    rows (kept in the trial's notes)."""
    bad = modified_copy(g2392 / source, tmp_path / source, duplicate_row=10)
    clean = load_trial(config(tmp_path, g2392))
    with pytest.warns(UserWarning, match="dropped 1 row") as caught:
        kept = load_trial(
            config(tmp_path, g2392, **{field: f"'{bad}'", "repeated_time_stamps": "'keep-first'"})
        )
    notes = [str(w.message) for w in caught if "dropped 1 row" in str(w.message)]
    assert str(bad) in notes[0] and "identical to the kept rows" in notes[0]
    assert any("dropped 1 row" in note for note in kept.metadata["notes"])
    np.testing.assert_array_equal(kept.time_s, clean.time_s)
    np.testing.assert_array_equal(kept.moments_Nm, clean.moments_Nm)
    np.testing.assert_array_equal(kept.geometry.lengths_m, clean.geometry.lengths_m)


def test_nan_values_name_the_column(tmp_path, g2392):
    bad = modified_copy(
        g2392 / "Walking_ID.sto", tmp_path / "ID.sto", nan_at=(30, "ankle_angle_r_moment")
    )
    cfg = config(tmp_path, g2392, moments=f"'{bad}'")
    with pytest.raises(TrialInputError, match="NaN") as error:
        load_trial(cfg)
    assert "ankle_angle_r_moment" in str(error.value) and str(bad) in str(error.value)


def test_nan_in_a_moment_nobody_uses_is_no_error(tmp_path, g2392):
    """NaN in the moments of a coordinate left out (pelvis_tx_force) does not matter."""
    gaps = modified_copy(
        g2392 / "Walking_ID.sto", tmp_path / "ID.sto", nan_at=(30, "pelvis_tx_force")
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = load_trial(config(tmp_path, g2392, moments=f"'{gaps}'"))
    assert np.isfinite(trial.moments_Nm).all() and list(trial.coordinate_names) == COORDS
    # (NaN in a chosen coordinate's moment: test_nan_values_name_the_column)


def test_window_outside_the_data_states_both_ranges(tmp_path, g2392):
    cfg = config(tmp_path, g2392, window_s="[0.3, 2.2]")
    with pytest.raises(TrialInputError) as error:
        load_trial(cfg)
    text = str(error.value)
    # 'a to b s': '-5e-07-2.5 s' read badly for a time range starting before 0
    assert "0.3 to 2.2 s" in text and "0.516667 to 1.95 s" in text
    assert "muscle_analysis" in text and "Walking_ID.sto" in text


def test_a_reversed_window_names_the_window_not_an_empty_field(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    result = runner.invoke(app, ["solve", str(path), "--window", "1.5", "1.0", "-o",
                                 str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "window_s [1.5, 1.0]: the start must be before the end" in flat(result)
    assert "field ''" not in result.output and "Value error" not in result.output


def test_time_stamps_rounded_by_opensim_still_meet(tmp_path, g2392, rounded_moments):
    """Moments ending at 1.9499985 s (OpenSim's rounding of 1.95) and geometry ending at 1.95 s:
    the last sample is common to both, and a window ending there is inside the data."""
    rounded = rounded_moments(g2392 / "Walking_ID.sto", 1.95)
    trial = load_trial(config(tmp_path, g2392, moments=f"'{rounded}'", window_s="[0.6, 1.95]"))
    assert trial.time_s[-1] == pytest.approx(1.95) and trial.window_s[1] == pytest.approx(1.95)


def test_unknown_muscle_lists_the_muscles(tmp_path, g2392):
    cfg = config(tmp_path, g2392, muscles="['soleus_r', 'solues_r']")
    with pytest.raises(TrialInputError, match="solues_r") as error:
        load_trial(cfg)
    assert "tib_ant_r" in str(error.value) and "close: soleus_r" in str(error.value)


def test_muscle_spanning_none_of_the_coordinates(tmp_path, g2392):
    cfg = config(
        tmp_path, g2392, coordinates="['ankle_angle_r']", muscles="['soleus_r', 'glut_max1_r']"
    )
    with pytest.raises(TrialInputError, match="glut_max1_r") as error:
        load_trial(cfg)
    assert "span none" in str(error.value) and "soleus_r" not in str(error.value)


def test_coordinate_that_no_selected_muscle_crosses_is_refused(tmp_path, g2392):
    """Its moment would all go to the reserve while the solve looks like a success."""
    cfg = config(
        tmp_path,
        g2392,
        coordinates="['knee_angle_r', 'ankle_angle_r', 'hip_adduction_r']",
        muscles="['soleus_r', 'vas_lat_r']",
    )
    with pytest.raises(TrialInputError, match="crosses coordinate 'hip_adduction_r'") as error:
        load_trial(cfg)
    message = str(error.value)
    assert "reserve" in message and "knee_angle_r" not in message
    # automatic selection keeps only muscles crossing some coordinate; all are crossed here
    assert load_trial(config(tmp_path, g2392, coordinates="['knee_angle_r']")).muscles


def test_unknown_override_muscle_lists_the_muscles(tmp_path, g2392):
    cfg = config(tmp_path, g2392, overrides={'"solues_r"': "{tendon_stiffness = 20}"})
    with pytest.raises(TrialInputError, match="solues_r") as error:
        load_trial(cfg)
    assert "soleus_r" in str(error.value)


def test_unknown_override_parameter(tmp_path, g2392):
    cfg = config(tmp_path, g2392, overrides={'"soleus_r"': "{stiffness = 20}"})
    with pytest.raises(TrialInputError, match="stiffness.*tendon_stiffness"):
        load_trial(cfg)


def test_malformed_xml_names_the_model(tmp_path, g2392):
    bad = tmp_path / "broken.osim"
    text = (g2392 / "subject1.osim").read_text()
    bad.write_text(text[: len(text) // 2])
    cfg = config(tmp_path, g2392, model=f"'{bad}'")
    with pytest.raises(TrialInputError, match="not well-formed XML") as error:
        load_trial(cfg)
    assert str(bad) in str(error.value)


@pytest.mark.parametrize("field", ["moments", "motion"])
def test_empty_file(tmp_path, g2392, field):
    bad = tmp_path / "empty.sto"
    bad.write_text("")
    cfg = config(tmp_path, g2392, **{field: f"'{bad}'"})
    with pytest.raises(TrialInputError, match="empty") as error:
        load_trial(cfg)
    assert str(bad) in str(error.value)


def test_missing_file_names_the_field(tmp_path, g2392):
    cfg = config(tmp_path, g2392, moments=f"'{tmp_path / 'nope.sto'}'")
    with pytest.raises(TrialInputError, match="nope.sto.*'moments'"):
        load_trial(cfg)


def test_a_folder_given_as_an_input_file_is_named_as_a_folder(tmp_path, g2392):
    cfg = config(tmp_path, g2392, model=f"'{tmp_path}'")
    with pytest.raises(TrialInputError, match="model file .* is a folder, not a file.*'model'"):
        load_trial(cfg)
    cfg = config(tmp_path, g2392, motion=f"'{tmp_path}'")
    with pytest.raises(TrialInputError, match="is a folder, not a file.*'motion'"):
        load_trial(cfg)
    with pytest.raises(TrialInputError, match="configuration file .* is a folder; name the"):
        TrialConfig.from_toml(tmp_path)


@pytest.mark.parametrize("option", ["--model", "--motion", "--moments", "--muscle-analysis",
                                    "--function-based-paths"])
def test_an_empty_path_option_is_refused_not_taken_as_the_current_folder(
    tmp_path, g2392, option
):
    out = tmp_path / "results"
    result = CliRunner().invoke(
        app, ["solve", str(small_toml(tmp_path, g2392)), "--output", str(out), option, ""]
    )
    assert result.exit_code == 2
    assert f"{option} was given an empty path" in " ".join(result.output.split())
    assert not out.exists()


@pytest.mark.parametrize("field", ["model", "moments", "muscle_analysis", "output"])
def test_an_empty_path_in_the_configuration_is_refused(tmp_path, g2392, field):
    with pytest.raises(TrialInputError, match=f"field '{field}'.*is an empty path"):
        config(tmp_path, g2392, **{field: "''"})
    with pytest.raises(TrialInputError, match=f"field '{field}'.*is an empty path"):
        config(tmp_path, g2392).with_changes({field: " "})


@pytest.mark.parametrize("field, source, column", [
    ("moments", "Walking_ID.sto", "knee_angle_r_moment"),
    ("motion", "Walking_IK.mot", "knee_angle_r"),
])
def test_a_column_given_twice_is_an_error_not_the_first_copy(tmp_path, g2392, field, source,
                                                             column):
    lines = (g2392 / source).read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("time"))
    labels = lines[header].split("\t")
    assert labels.count(column) == 1
    labels[1] = column  # another coordinate's column under the same name
    lines[header] = "\t".join(labels)
    copy = tmp_path / f"twice_{source}"
    copy.write_text("\n".join(lines) + "\n")
    cfg = config(tmp_path, g2392, **{field: f"'{copy}'"})
    with pytest.raises(TrialInputError, match=f"twice_{source}.*the column '{column}' appears 2 "
                                              "times .columns 1, "):
        load_trial(cfg)


def test_the_command_shows_warnings_as_notes_but_not_the_libraries_deprecations(
    tmp_path, g2392, monkeypatch
):
    import muscle_redundancy.workflow as workflow

    real = workflow.solve_config

    def warning_solve_config(*args, **kwargs):
        warnings.warn("a library's function is deprecated", DeprecationWarning, stacklevel=1)
        warnings.warn("soon to go", PendingDeprecationWarning, stacklevel=1)
        warnings.warn("something about the data", UserWarning, stacklevel=1)
        return real(*args, **kwargs)

    monkeypatch.setattr(workflow, "solve_config", warning_solve_config)
    out = tmp_path / "results"
    result = CliRunner().invoke(app, ["solve", str(small_toml(tmp_path, g2392)), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "note: something about the data" in result.output
    assert "deprecated" not in result.output and "soon to go" not in result.output

    from muscle_redundancy.batch import run_trial

    config = TrialConfig.load(small_toml(tmp_path, g2392))
    row = run_trial(
        {"name": "t", "output": str(tmp_path / "batch" / "t"), "config": config.model_dump()}
    )
    assert row["status"] == "converged", row
    # a batch trial's notes: the same (with the model's: gait2392's tendon strains etc.)
    assert row["note"].startswith("something about the data")
    assert "deprecated" not in row["note"] and "soon to go" not in row["note"]


def test_a_batch_trial_that_did_not_converge_gets_the_advice(tmp_path, g2392):
    """The batch summary's error of a trial that did not converge says what to try, as `mrs
    solve` does (was: the IPOPT status alone)."""
    from muscle_redundancy.batch import run_trial

    config = TrialConfig.load(small_toml(tmp_path, g2392, settings={"solver.max_iterations": 2}))
    row = run_trial(
        {"name": "t", "output": str(tmp_path / "batch" / "t"), "config": config.model_dump()}
    )
    assert row["status"] == "not converged", row
    assert row["error"].startswith("IPOPT: Maximum_Iterations_Exceeded after 2 iterations. ")
    assert "settings.solver.max_iterations" in row["error"]


def test_overwrite_never_deletes_the_trials_own_inputs(tmp_path, g2392, monkeypatch):
    """`--output` pointed at the data folder with --overwrite: refused before solving, by the
    command and by a batch trial, and every input file is still there."""
    data = tmp_path / "subject"
    data.mkdir()
    for name in ("subject1.osim", "Walking_IK.mot", "Walking_ID.sto"):
        shutil.copy(g2392 / name, data / name)
    toml = small_toml(data, data)
    before = sorted(p.name for p in data.iterdir())
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["solve", str(toml), "-o", str(data), "--overwrite"])
    assert result.exit_code == 2
    assert "holds files of this trial" in " ".join(result.output.split())
    assert "subject1.osim" in result.output
    assert sorted(p.name for p in data.iterdir()) == before
    # even once it looks like a results folder (the inputs copied into one)
    (data / "summary.json").write_text("{}")
    assert CliRunner().invoke(
        app, ["solve", str(toml), "-o", str(data), "--overwrite"]
    ).exit_code == 2
    from muscle_redundancy.batch import run_trial

    row = run_trial(
        {"name": "t", "output": str(data), "config": TrialConfig.load(toml).model_dump()}
    )
    assert row["status"] == "input error" and "holds files of this trial" in row["error"]
    assert sorted(p.name for p in data.iterdir()) == sorted([*before, "summary.json"])


def test_the_configuration_file_and_the_cache_are_kept_and_archives_rerun_in_place(
    tmp_path, g2392
):
    out = tmp_path / "results"
    toml = small_toml(tmp_path, g2392)
    assert CliRunner().invoke(app, ["solve", str(toml), "-o", str(out)]).exit_code == 0
    inside = out / "trial.toml"  # a configuration kept in its results folder
    inside.write_text(toml.read_text())
    result = CliRunner().invoke(app, ["solve", str(inside), "-o", str(out), "--overwrite"])
    assert result.exit_code == 2 and "holds files of this trial" in " ".join(result.output.split())
    assert inside.exists()
    inside.unlink()
    # without --overwrite: the suggestion to pass it only where it would work
    result = CliRunner().invoke(app, ["solve", str(toml), "-o", str(tmp_path)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "would not replace it" in text
    # a results folder's config.json rerun from a copy of the folder (an archive)
    archive = tmp_path / "archive" / "v1"
    shutil.copytree(out, archive)
    result = CliRunner().invoke(app, ["solve", str(archive / "config.json"), "--overwrite"])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "names" in text and "--output" in text
    assert CliRunner().invoke(
        app, ["solve", str(archive / "config.json"), "-o", str(archive), "--overwrite"]
    ).exit_code == 0
    rerun = CliRunner().invoke(app, ["solve", str(out / "config.json"), "--overwrite"])
    assert rerun.exit_code == 0, rerun.output  # in place: its own folder
    # OpenSim's muscle-analysis cache inside the results folder would be deleted with it
    no_analysis = small_toml(tmp_path, g2392, muscle_analysis=None,
                             cache_dir=f"'{out / 'cache'}'")
    result = CliRunner().invoke(app, ["solve", str(no_analysis), "-o", str(out), "--overwrite"])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "muscle-analysis cache folder" in text


def test_an_output_folder_that_cannot_be_made_is_said_before_the_solve(
    tmp_path, g2392, monkeypatch
):
    import muscle_redundancy.workflow as workflow

    (tmp_path / "a_file").write_text("x")
    monkeypatch.setattr(workflow, "load_trial", lambda *a, **k: pytest.fail("solved"))
    with pytest.raises(TrialInputError, match="cannot make the output folder .*a_file' is a file"):
        solve_config(small_toml(tmp_path, g2392), output=tmp_path / "a_file" / "sub" / "deeper")


def test_config_errors_name_the_field_and_the_file(tmp_path, g2392):
    path = write_toml(tmp_path, g2392, windw_s="[0.6, 1.9]", settings={"formulation": "'F7'"})
    with pytest.raises(TrialInputError) as error:
        TrialConfig.from_toml(path)
    text = str(error.value)
    assert str(path) in text and "windw_s" in text and "settings.formulation" in text
    path.write_text("model = 'a.osim\n")
    with pytest.raises(TrialInputError, match="not valid TOML"):
        TrialConfig.from_toml(path)
    with pytest.raises(TrialInputError, match="does not exist"):
        TrialConfig.from_toml(tmp_path / "absent.toml")


def test_existing_output_folder_is_refused_and_untouched(tmp_path, g2392):
    out = tmp_path / "results"
    out.mkdir()
    (out / "keep.txt").write_text("old results")
    cfg = config(tmp_path, g2392, output=f"'{out}'")
    with pytest.raises(TrialInputError, match="already exists"):
        solve_config(cfg)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "old results"


# ----------------------------------------------------------------------------- CLI
runner = CliRunner()


def flat(result) -> str:
    return " ".join(result.output.split())


def small_toml(tmp_path, g2392, **fields) -> Path:
    settings = {"formulation": "'rigid'", "mesh_intervals": 20}
    settings.update(fields.pop("settings", {}))
    base = {
        "coordinates": "['knee_angle_r', 'ankle_angle_r']",
        "muscles": str(SMALL_MUSCLES),
        "window_s": "[0.8, 1.4]",
        "settings": settings,
    }
    base.update(fields)
    return write_toml(tmp_path, g2392, **base)


def test_cli_exit_0_on_converged(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "ok"
    result = runner.invoke(app, ["solve", str(path), "--output", str(out)])
    assert result.exit_code == 0, result.output
    assert "converged" in result.output
    assert (out / "activations.sto").is_file() and (out / "config.json").is_file()
    assert not (out / "NOT_CONVERGED.txt").exists()
    again = TrialConfig.load(out / "config.json")  # the effective config reloads
    assert again.muscles == SMALL_MUSCLES and again.settings.mesh_intervals == 20


def test_cli_exit_1_on_not_converged(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "fail"
    result = runner.invoke(
        app,
        ["solve", str(path), "--output", str(out), "--formulation", "F3", "--max-iterations", "2"],
    )
    assert result.exit_code == 1, result.output
    assert "NOT CONVERGED" in flat(result) and "not a solution" in flat(result)
    assert "iteration limit (2, --max-iterations): raise it" in flat(result)
    assert (out / "NOT_CONVERGED.txt").is_file()
    assert '"converged": false' in (out / "summary.json").read_text()


def test_cli_exit_2_on_bad_input_without_traceback(tmp_path, g2392):
    path = small_toml(tmp_path, g2392, muscles="['solues_r']")
    result = runner.invoke(app, ["solve", str(path), "--output", str(tmp_path / "x")])
    assert result.exit_code == 2
    assert "solues_r" in flat(result) and "Traceback" not in result.output
    assert not (tmp_path / "x").exists()
    result = runner.invoke(app, ["solve", str(path), "--formulation", "F9"])
    assert result.exit_code == 2 and "settings.formulation" in flat(result)


def test_cli_exit_2_on_existing_output_folder(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "old"
    out.mkdir()
    (out / "a.sto").write_text("old")
    result = runner.invoke(app, ["solve", str(path), "--output", str(out)])
    assert result.exit_code == 2 and "already exists" in flat(result)
    assert [p.name for p in out.iterdir()] == ["a.sto"] and (out / "a.sto").read_text() == "old"


def test_cli_set_option_reaches_nested_fields(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    result = runner.invoke(app, ["solve", str(path), "--set", "filter.order=0"])
    assert result.exit_code == 2 and "filter.order" in flat(result)


def test_cli_exit_2_on_an_option_ipopt_does_not_take(tmp_path, g2392):
    """A user test: exit 1 (the code of 'not converged') and CasADi's traceback, after the
    trial was loaded; now exit 2 before any work, naming the option."""
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "never"
    for assignment, said in (("not_an_option=1", "IPOPT has no option 'not_an_option'"),
                             ("tol=abc", "IPOPT's option 'tol' takes a number, got 'abc'")):
        result = runner.invoke(app, ["solve", str(path), "-o", str(out),
                                     "--set", f"settings.solver.options.{assignment}"])
        assert result.exit_code == 2, result.output
        assert said in flat(result) and "Traceback" not in result.output
        assert not out.exists()


def test_set_values_none_and_ipopts_own_none():
    from muscle_redundancy.cli import _parse_value

    assert _parse_value("none", "settings.mesh_intervals") is None
    assert _parse_value("NULL", "settings.tendon_stiffness") is None
    assert _parse_value("none", "settings.solver.options.nlp_scaling_method") == "none"
    assert _parse_value('"none"', "name") == "none"
    assert _parse_value("1e-4", "settings.solver.tolerance") == 1e-4


def test_set_corrector_none_is_the_choice_not_the_unset_state():
    """--set settings.solver.corrector=none: the word is one of the field's choices ('none'),
    though --set reads none as the unset state elsewhere."""
    from muscle_redundancy.cli import _parse_value
    from muscle_redundancy.io.config import TrialConfig

    value = _parse_value("none", "settings.solver.corrector")
    config = TrialConfig.from_dict(
        {"name": "t", "model": "m.osim", "motion": "ik.mot", "moments": "id.sto",
         "coordinates": ["knee_angle_r"]}
    ).with_changes({"settings.solver.corrector": value})
    assert config.settings.solver.corrector == "none"
    assert Settings(solver={"corrector": None}).solver.corrector == "none"


def test_cli_set_none_unsets_a_field(tmp_path, g2392):
    """The file gives mesh_intervals; --set settings.mesh_intervals=none lets
    settings.mesh_interval_s take over (both given on the command line is an error)."""
    path = small_toml(tmp_path, g2392)
    both = runner.invoke(app, ["solve", str(path), "--mesh-intervals", "30",
                               "--set", "settings.mesh_interval_s=0.05"])
    assert both.exit_code == 2 and "not both" in flat(both)
    out = tmp_path / "by_interval"
    result = runner.invoke(
        app,
        ["solve", str(path), "-o", str(out), "--set", "settings.mesh_intervals=none",
         "--set", "settings.mesh_interval_s=0.05"],
    )
    assert result.exit_code == 0, result.output
    from muscle_redundancy.problem.settings import Settings

    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["mesh_intervals"] is None
    start, end = summary["padded_window_s"]
    expected = Settings(mesh_interval_s=0.05).number_of_intervals(end - start)
    assert summary["mesh_intervals"] == expected != 20


@pytest.mark.parametrize(
    "file_setting, options, expected",
    [
        ("mesh_intervals = 20", ["--set", "settings.mesh_interval_s=0.05"], (None, 0.05)),
        ("mesh_intervals = 20", ["--mesh-interval-s", "0.05"], (None, 0.05)),
        ("mesh_interval_s = 0.05", ["--set", "settings.mesh_intervals=30"], (30, None)),
        ("mesh_interval_s = 0.05", ["--mesh-intervals", "30"], (30, None)),
        ("mesh_interval_s = 0.05", ["--set", "settings.formulation=F1"], (None, 0.05)),
    ],
)
def test_cli_setting_one_mesh_setting_clears_the_files_other(
    tmp_path, monkeypatch, file_setting, options, expected
):
    """--set settings.mesh_interval_s=0.05 on a configuration with mesh_intervals was refused
    ("not both"); the command line's setting now replaces the file's other one."""
    import muscle_redundancy.workflow as workflow

    solved = []

    def record(config, **kwargs):
        solved.append(config)
        raise TrialInputError("stopped before solving")

    monkeypatch.setattr(workflow, "prestart_muscle_analysis", lambda config: None)
    monkeypatch.setattr(workflow, "solve_config", record)
    path = tmp_path / "mesh.toml"
    path.write_text('model = "m.osim"\nmotion = "ik.mot"\nmoments = "id.sto"\n'
                    f'coordinates = ["knee_angle_r"]\n[settings]\n{file_setting}\n')
    result = runner.invoke(app, ["solve", str(path), *options])
    assert "stopped before solving" in flat(result), result.output
    (config,) = solved
    assert (config.settings.mesh_intervals, config.settings.mesh_interval_s) == expected


def test_cli_inspect(g2392):
    result = runner.invoke(app, ["inspect", str(g2392 / "subject1.osim"), "--all"])
    assert result.exit_code == 0, result.output
    assert "92 enabled muscles" in flat(result) and "knee_angle_r" in result.output
    result = runner.invoke(app, ["inspect", str(g2392 / "Walking_IK.mot")])
    assert result.exit_code == 0, result.output
    assert "121 rows" in flat(result) and "degrees" in flat(result)
    assert "0.5 to 2.5 s" in flat(result)


# ----------------------------------------------------------------------------- preprocessing
def test_lowpass_is_zero_phase_and_removes_high_frequencies():
    t = np.arange(0, 2, 1 / 100)
    slow, fast = np.sin(2 * np.pi * 1.0 * t), 0.5 * np.sin(2 * np.pi * 25 * t)
    out = lowpass(t, np.column_stack([slow + fast, slow]), 6.0, 4)
    inner = slice(20, -20)
    assert np.abs(out[inner, 0] - slow[inner]).max() < 0.02
    assert np.abs(out[inner, 1] - slow[inner]).max() < 0.01  # no phase lag
    assert np.array_equal(lowpass(t, slow, None), slow)
    with pytest.raises(TrialInputError, match="Nyquist"):
        lowpass(t, slow, 60.0)


def test_automatic_selection_threshold():
    t = np.linspace(0, 1, 5)
    arms = np.zeros((5, 3, 1))
    arms[2, 0, 0] = 2e-4
    arms[:, 1, 0] = 5e-5
    arms[:, 2, 0] = -0.03
    g = MuscleGeometry(t, ("a", "b", "c"), ("q",), np.ones((5, 3)), arms)
    assert select_spanning_muscles(g) == ("a", "c")


def test_apply_overrides_exact_and_fnmatch():
    muscles = [Muscle(n, 1000.0, 0.1, 0.2) for n in ("soleus_r", "gasmed_r", "gaslat_r", "ta_r")]
    out = apply_overrides(
        muscles, {"soleus_r|gas*": {"tendon_stiffness": 20}, "ta_r": {"max_isometric_force": 500}}
    )
    assert [m.tendon_stiffness for m in out] == [20, 20, 20, None]
    assert out[3].max_isometric_force_N == 500
    with pytest.raises(TrialInputError, match="matches no muscle.*soleus_r, gasmed_r"):
        apply_overrides(muscles, {"glut*": {"tendon_stiffness": 20}})


def test_an_unknown_override_lists_every_accepted_name_as_the_readme_does():
    """A misspelled parameter's error lists the names with their units and their aliases (was:
    the full names only, a list unlike the README's); the README names each of them."""
    muscles = [Muscle("soleus_r", 3000.0, 0.05, 0.25)]
    with pytest.raises(TrialInputError) as info:
        apply_overrides(muscles, {"soleus_r": {"max_isometric_forc": 1000}})
    message = str(info.value)
    assert "unknown parameter 'max_isometric_forc'" in message
    names = [*OVERRIDABLE_PARAMETERS, *_ALIASES]
    assert "max_isometric_force_N (or max_isometric_force)" in message
    assert "pennation_angle_at_optimal_rad (or pennation_angle_at_optimal)" in message
    assert "tendon_stiffness (or kT)" in message and all(name in message for name in names)
    (changed,) = apply_overrides(muscles, {"soleus_r": {"pennation_angle_at_optimal": 0.4}})
    assert changed.pennation_angle_at_optimal_rad == 0.4  # radians under either name
    readme = Path(__file__).resolve().parents[1] / "README.md"
    if readme.is_file():  # its configuration example's [overrides] table
        block = readme.read_text().split("[overrides.", 1)[1].split("[settings]", 1)[0]
        words = set(re.findall(r"\w+", block))
        assert all(name in words for name in names), sorted(set(names) - words)


def test_an_optimal_fiber_length_override_keeps_vmmax_in_optimal_lengths_per_second():
    """vMmax is OpenSim's max_contraction_velocity (optimal lengths per second) x lM0: a new lM0
    scales it, unless the override gives vMmax too (as it stood, a doubled lM0 halved the
    normalized maximum velocity silently)."""
    muscle = Muscle("soleus_r", 3000.0, 0.05, 0.25, max_contraction_velocity_m_per_s=0.6)
    (longer,) = apply_overrides([muscle], {"soleus_r": {"optimal_fiber_length": 0.10}})
    assert longer.optimal_fiber_length_m == 0.10
    assert longer.max_contraction_velocity_m_per_s == pytest.approx(1.2, rel=1e-15)
    changes = {"optimal_fiber_length": 0.10, "max_contraction_velocity_m_per_s": 0.7}
    (both,) = apply_overrides([muscle], {"soleus_r": changes})
    assert both.max_contraction_velocity_m_per_s == 0.7
    # overlapping entries: a vMmax given by one is not rescaled by another's lM0
    (both,) = apply_overrides([muscle], {"soleus_r": {"max_contraction_velocity_m_per_s": 0.7},
                                         "sol*": {"optimal_fiber_length": 0.10}})
    assert both.optimal_fiber_length_m == 0.10 and both.max_contraction_velocity_m_per_s == 0.7
    assert muscle.with_changes(tendon_stiffness=20).max_contraction_velocity_m_per_s == 0.6
    with pytest.raises(TrialInputError) as info:
        apply_overrides([muscle], {"soleus_r": {"optimal_fiber_length": -1}})
    assert "optimal_fiber_length_m must be a positive" in str(info.value)
    assert "max_contraction_velocity" not in str(info.value)  # only what the user gave


def test_a_configuration_dict_is_taken_as_a_toml_files_tables(tmp_path, g2392):
    """load_trial / solve_config with a dict (e.g. tomllib.load of a file) as with the file
    (was: TypeError 'expected str, bytes or os.PathLike object, not dict'); anything else is
    refused saying what to pass."""
    import tomllib

    path = write_toml(tmp_path, g2392)
    with open(path, "rb") as f:
        fields = tomllib.load(f)
    from_dict, from_file = load_trial(fields), load_trial(path)
    assert from_dict.muscle_names == from_file.muscle_names
    np.testing.assert_array_equal(from_dict.moments_Nm, from_file.moments_Nm)
    with pytest.raises(TypeError, match="a TrialConfig, a dict of its fields or the path"):
        load_trial(42)


def test_no_warning_leak_for_clean_window(tmp_path, g2392):
    cfg = config(tmp_path, g2392)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trial = load_trial(cfg)
    assert trial.window_s == (0.6, 1.9)


def test_solution_folder_copy_is_complete(tmp_path, g2392):
    """shutil is used to check nothing half-written is left beside the output."""
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "r"
    solve_config(TrialConfig.from_toml(path), output=out, report=True)
    assert (out / "report.pdf").is_file()
    assert any((out / "report_png").glob("*.png"))
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []
    shutil.rmtree(out)


def test_cli_options_override_the_config(tmp_path, g2392):
    path = small_toml(tmp_path, g2392)
    out = tmp_path / "opts"
    result = runner.invoke(
        app,
        [
            "solve",
            str(path),
            "--output",
            str(out),
            "--window",
            "0.9",
            "1.3",
            "--mesh-intervals",
            "12",
            "--transcription",
            "trapezoidal",
            "--filter-hz",
            "8",
            "--set",
            "overrides.soleus_r.tendon_stiffness=20",
            "--set",
            "filter.moments_hz=false",
        ],
    )
    assert result.exit_code == 0, result.output
    cfg = TrialConfig.load(out / "config.json")
    assert cfg.window_s == (0.9, 1.3) and cfg.settings.mesh_intervals == 12
    assert cfg.settings.transcription == "trapezoidal"
    assert cfg.filter.cutoff("lengths") == 8 and cfg.filter.cutoff("moments") is None
    assert cfg.overrides == {"soleus_r": {"tendon_stiffness": 20.0}}
    summary = (out / "summary.json").read_text()
    assert '"window_s": [\n    0.9,\n    1.3\n  ]' in summary


def _console_script(*args) -> subprocess.CompletedProcess:
    """``mrs ARGS`` as the installed console script runs it (cli.main, its quick exit)."""
    code = "import sys; from muscle_redundancy.cli import main; sys.argv[0] = 'mrs'; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300
    )


def test_console_script_exit_codes_and_output_survive_the_quick_exit(tmp_path, g2392):
    """cli.main leaves without the interpreter's teardown: the exit code, everything printed
    (also into a pipe) and every results file must still be there."""
    shown = _console_script("inspect", str(g2392 / "Walking_IK.mot"))
    assert shown.returncode == 0, shown.stderr
    assert "121 rows" in " ".join(shown.stdout.split())
    bad = _console_script("solve", str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "does not exist" in bad.stdout + bad.stderr
    assert _console_script().returncode == 2  # no command: the help, as typer exits
    out = tmp_path / "ok"
    solved = _console_script("solve", str(small_toml(tmp_path, g2392)), "--output", str(out))
    assert solved.returncode == 0, solved.stdout + solved.stderr
    assert "converged" in solved.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True
    assert (out / "activations.sto").read_text().rstrip().endswith(tuple("0123456789"))


def test_cli_inspect_says_a_files_quirks_as_notes(tmp_path):
    bad = tmp_path / "quirky.sto"
    bad.write_text("quirky\nversion=1\nnRows=2\nnColumns=5\ninDegrees=no\nendheader\n"
                   "time\tq\n0\t1\n0.1\t2\n")
    result = runner.invoke(app, ["inspect", str(bad)])
    assert result.exit_code == 0, result.output
    assert "note:" in result.output and "nColumns=5" in flat(result)
    assert "UserWarning" not in result.output and "2 rows" in flat(result)
    assert "angles in radians (inDegrees=no)" in flat(result)
    undeclared = tmp_path / "fascicles.mot"
    undeclared.write_text("fascicles\nendheader\ntime\tmed_gas_l\n0\t60.5\n0.1\t61.0\n")
    result = runner.invoke(app, ["inspect", str(undeclared)])
    assert result.exit_code == 0, result.output
    assert "no inDegrees line (as a motion, its angles would be read as radians)" in flat(result)
    assert "angles in no" not in flat(result)
    assert "med_gas_l reaches 61, more than 2 pi" in flat(result)  # not plausible radians
    assert "set motion_in_degrees = true" in flat(result)
    radians = tmp_path / "radians.mot"
    radians.write_text("ik\nendheader\ntime\tknee_angle_r\tpelvis_tx\tknee_angle_r_moment"
                       "\tground_force_vy\tground_force_px\tground_torque_y\n"
                       "0\t-1.2\t40\t80\t810\t12\t9\n0.1\t0.1\t41\t90\t700\t13\t8\n")
    result = runner.invoke(app, ["inspect", str(radians)])
    assert result.exit_code == 0, result.output
    assert "2 pi" not in flat(result)  # translations and moments may be large


def test_unknown_fields_get_the_close_names_of_their_section(tmp_path):
    base = {"model": "m.osim", "motion": "q.mot", "moments": "id.sto", "coordinates": ["a"]}
    with pytest.raises(TrialInputError) as caught:
        TrialConfig.from_dict({**base, "windw_s": [0, 1], "zzz": 1})
    message = str(caught.value)
    assert "'windw_s': unknown field (did you mean window_s?)" in message
    assert "'zzz': unknown field (check the spelling)" in message
    config = TrialConfig.from_dict(base)
    with pytest.raises(TrialInputError) as caught:
        config.with_changes({"settings.solver.tolerence": 1e-3, "filter.cuttoff_hz": 8})
    message = str(caught.value)
    assert message.startswith("the configuration with these options is invalid")
    assert "'settings.solver.tolerence': unknown field (did you mean tolerance?)" in message
    assert "'filter.cuttoff_hz': unknown field (did you mean cutoff_hz?)" in message


def test_config_with_changes_merges_tables_as_a_manifest_does():
    base = {"model": "m.osim", "motion": "q.mot", "moments": "id.sto", "coordinates": ["a"],
            "settings": {"mesh_intervals": 40, "solver": {"tolerance": 1e-4}}}
    config = TrialConfig.from_dict(base)
    changed = config.with_changes({
        "settings": {"formulation": "F1", "solver": {"max_iterations": 9}},
        "filter": {"cutoff_hz": 8},
    })
    assert changed.settings.formulation.value == "F1"
    assert changed.settings.mesh_intervals == 40  # kept
    assert (changed.settings.solver.tolerance, changed.settings.solver.max_iterations) == (1e-4, 9)
    assert changed.filter.cutoff_hz == 8 and changed.filter.enabled == config.filter.enabled
    assert config.settings.formulation.value == "F3"  # the original is unchanged
    overridden = TrialConfig.from_dict({**base, "overrides": {"a_r": {"tendon_stiffness": 20}}})
    assert overridden.with_changes({"overrides": {}}).overrides == {}  # an empty table clears
    # ... and keys after it fill the cleared table (a review: one layer merged them, and the
    # old table came back: --set overrides={} --set overrides.gas_r.kT=30)
    refilled = overridden.with_changes({"overrides": {}, "overrides.gas_r.kT": 30})
    assert list(refilled.overrides) == ["gas_r"]
    tuned = TrialConfig.from_dict({**base, "settings": {"solver": {"options": {"mu_min": 1e-9}}}})
    retuned = tuned.with_changes({"settings.solver.options": {},
                                  "settings.solver.options.tol": 1e-7})
    assert retuned.settings.solver.options == {"tol": 1e-7}
    assert tuned.with_changes({"settings.solver.options.tol": 1e-7}).settings.solver.options == {
        "mu_min": 1e-9, "tol": 1e-7}  # without the empty table: added to the old one


def test_activation_that_only_cancels_a_negative_passive_force_is_noted():
    """A short fiber (0.4 optimal lengths) with a slack tendon: the paper's passive curve is
    negative there, so the muscle is active at no force; the note names it. Not with the
    OpenSim curves, nor for a muscle whose tendon carries force, nor for a long fiber."""
    from types import SimpleNamespace

    import pandas as pd

    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.workflow import cancelled_passive_force_notes

    time = pd.Index(np.linspace(0.0, 1.0, 11), name="time")
    frame = lambda **columns: pd.DataFrame(columns, index=time)  # noqa: E731
    ones = np.ones(len(time))
    solution = SimpleNamespace(
        formulation="F3",
        activations=frame(short=0.7 * ones, pulling=0.7 * ones, long=0.7 * ones),
        tendon_forces_normalized=frame(short=0.0 * ones, pulling=0.3 * ones, long=0.0 * ones),
        fiber_lengths_normalized=frame(short=0.4 * ones, pulling=0.4 * ones, long=1.2 * ones),
    )
    notes = cancelled_passive_force_notes(solution, Settings(curve_set="paper"))
    assert len(notes) == 1 and notes[0].startswith("1 muscle(s) are active")
    assert "short (up to 0.70, fiber 0.40 optimal lengths, within 0-1 s)" in notes[0]
    assert "pulling (" not in notes[0] and "long (" not in notes[0]
    assert "curve_set = 'opensim'" in notes[0]
    assert cancelled_passive_force_notes(solution, Settings(curve_set="opensim")) == []
    # the peak-activation tables mark the muscle, with the reason under the table
    from rich.console import Console

    from muscle_redundancy.cli import _peak_table
    from muscle_redundancy.workflow import cancelled_passive_force_muscles

    found = cancelled_passive_force_muscles(solution, Settings())
    cancelling = {m: a for a, m, *_ in found}
    assert list(cancelling) == ["short"]

    def rendered(peaks, cancelling):
        console = Console(record=True, width=120)
        console.print(_peak_table("peak activations", peaks, cancelling))
        return " ".join(console.export_text().split())

    peaks = solution.activations.max()
    text = rendered(peaks, cancelling)
    assert "short *" in text and "pulling *" not in text and "cancels a negative passive" in text
    assert "*" not in rendered(peaks, {})
    # a muscle whose peak comes while its tendon pulls is not marked (gait2392's med_gas_r:
    # 0.26 at a slack tendon, 0.91 at push-off)
    assert "*" not in rendered(peaks, {"short": peaks["short"] - 0.3})
    ignored = Settings(curve_set="paper", ignore_passive_fiber_force=True)
    assert cancelled_passive_force_notes(solution, ignored) == []


def test_options_the_solve_will_not_use_are_noted(tmp_path, g2392):
    from muscle_redundancy.cli import ignored_option_notes

    cfg = config(tmp_path, g2392)
    rigid = cfg.with_changes(
        {"settings.formulation": "rigid", "settings.transcription": "trapezoidal",
         "filter.enabled": False}
    )
    given = ["--tendon-stiffness", "--radau-degree", "--filter-hz", "--mesh-intervals"]
    notes = ignored_option_notes(rigid, given, static_optimization=False)
    assert notes == [
        "--radau-degree ignored: not used by the trapezoidal transcription",
        "--tendon-stiffness ignored: not used by rigid tendons",
        "--filter-hz ignored: not used by unfiltered inputs (filter.enabled = false)",
    ]
    so = ignored_option_notes(cfg, ["--formulation", "--mesh-intervals"], True)
    assert so == ["--formulation, --mesh-intervals ignored: not used by the static optimization "
                  "(rigid tendons, every data sample of the window)"]
    assert ignored_option_notes(cfg, given, static_optimization=False) == []  # F3, Radau


def test_degrees_without_an_indegrees_line_are_said_before_opensim_starts(shared_dir):
    """The ultrasound example's IK has no inDegrees line and holds degrees: refused up front
    with the remedy, not as a failed OpenSim muscle analysis pointing at MuscleAnalysis
    folders."""
    d = shared_dir / "data" / "gait2392_ultrasound"
    cfg = TrialConfig.from_dict(
        {
            "model": str(d / "model.osim"),
            "motion": str(d / "trial_1_IK.mot"),
            "moments": str(d / "trial_1_ID.mot"),
            "coordinates": ["knee_angle_l", "ankle_angle_l"],
        }
    )
    with pytest.raises(TrialInputError, match="has no inDegrees line, and rotational") as e:
        load_trial(cfg)
    assert "motion_in_degrees = true" in str(e.value)
    assert "muscle analysis" not in str(e.value) and "MuscleAnalysis" not in str(e.value)


def test_radians_in_a_file_that_says_degrees_are_noted(tmp_path, g2392):
    """The opposite of degrees said to be radians: angles of a walk that stay within a few
    degrees are radians read as degrees (a knee of 1.2 degrees over a stride); noted, not
    refused (a quiet stance may stay within a few degrees), before OpenSim starts."""
    import re

    from muscle_redundancy.input_checks import check_motion_units
    from muscle_redundancy.io.osim_model import read_osim_model
    from muscle_redundancy.io.storage import read_storage

    source = (g2392 / "Walking_IK.mot").read_text()
    header, _, body = source.partition("endheader\n")
    assert re.search("inDegrees=yes", header)
    lines = body.splitlines()
    columns = lines[0].split("\t")
    converted = [lines[0]]
    for line in lines[1:]:
        values = line.split("\t")
        converted.append("\t".join(
            v if i == 0 or columns[i].startswith("pelvis_t") or not v.strip()
            else repr(float(np.radians(float(v)))) for i, v in enumerate(values)
        ))
    motion_path = tmp_path / "radians_said_degrees.mot"
    motion_path.write_text(header + "endheader\n" + "\n".join(converted) + "\n")
    model = read_osim_model(g2392 / "subject1.osim")
    base = {"model": str(g2392 / "subject1.osim"), "moments": str(g2392 / "Walking_ID.sto"),
            "coordinates": ["knee_angle_r"]}
    cfg = TrialConfig.from_dict({**base, "motion": str(motion_path)})
    with pytest.warns(UserWarning, match="that looks like radians") as caught:
        check_motion_units(cfg, model, read_storage(motion_path), notes := [])
    assert "motion_in_degrees = false" in str(caught[0].message)
    assert "inDegrees=yes" in str(caught[0].message)
    assert notes == [str(caught[0].message)]  # kept for summary.json's input_notes
    # the real file (degrees) draws no such note
    import warnings

    real = TrialConfig.from_dict({**base, "motion": str(g2392 / "Walking_IK.mot")})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_motion_units(real, model, read_storage(g2392 / "Walking_IK.mot"), [])


def test_notes_drawn_by_the_inputs_are_kept_with_the_trial(tmp_path, g2392):
    """A warning raised while the inputs are read is shown and kept in the trial's notes
    (summary.json's input_notes), so it stays with the results."""
    cfg = config(tmp_path, g2392, motion_in_degrees="false")
    with pytest.warns(UserWarning, match="motion_in_degrees = false overrides it"):
        trial = load_trial(cfg)
    assert sum("overrides it" in note for note in trial.metadata["notes"]) == 1


def test_the_models_tendon_strains_and_time_constants_are_noted_or_used(tmp_path, g2392):
    """gait2392's Thelen muscles say FmaxTendonStrain 0.033 and 10 / 40 ms; solved with the
    paper's kT = 35 and 15 / 60 ms, each is noted before the solve, naming the muscles; not
    where the solve does not use them (rigid tendons, the static optimization) nor where the
    settings were given; with tendon_stiffness_from_model the kT of 0.033 strain is used,
    and a per-muscle override still wins."""
    from muscle_redundancy.input_checks import model_parameter_notes
    from muscle_redundancy.physics.curves import CurveSet
    from muscle_redundancy.problem.settings import Settings

    coords = "['knee_angle_r', 'ankle_angle_r']"
    trial = load_trial(config(tmp_path, g2392, coordinates=coords))
    assert trial.metadata["model_tendon_strains"]["soleus_r"] == pytest.approx(0.033)
    notes = model_parameter_notes(trial, Settings())
    strain_note = [n for n in notes if "tendon strains" in n]
    assert len(strain_note) == 1 and "0.033 (kT 48.6) for" in strain_note[0]
    assert "kT = 35" in strain_note[0] and "tendon_stiffness_from_model = true" in strain_note[0]
    assert any("10 / 40 ms for" in n and "15 / 60 ms" in n for n in notes)
    assert all(m.tendon_stiffness is None for m in trial.muscles)
    # not used, or chosen: nothing to say
    assert not any("tendon strains" in n for n in model_parameter_notes(
        trial, Settings(formulation="rigid")))
    assert model_parameter_notes(trial, Settings(), static_optimization=True) == []
    chosen = Settings(tendon_stiffness=35, activation_time_constant_s=0.01,
                      deactivation_time_constant_s=0.05)
    assert model_parameter_notes(trial, chosen) == []
    # said by the solve, and kept in summary.json
    out = tmp_path / "noted"
    with pytest.warns(UserWarning, match="gives tendon strains"):
        solve_config(config(tmp_path, g2392, coordinates="['ankle_angle_r']",
                            settings={"mesh_intervals": 10}), output=out)
    summary = json.loads((out / "summary.json").read_text())
    assert any("gives tendon strains" in n for n in summary["input_notes"])
    used = load_trial(
        config(
            tmp_path,
            g2392,
            coordinates=coords,
            tendon_stiffness_from_model="true",
            overrides={'"soleus_r"': "{tendon_stiffness = 20}"},
        )
    )
    expected = CurveSet.paper().tendon.stiffness_for_strain(0.033)
    by_name = {m.name: m.tendon_stiffness for m in used.muscles}
    assert by_name.pop("soleus_r") == 20
    assert by_name and all(k == pytest.approx(expected) for k in by_name.values())
    assert not any("tendon strains" in n for n in model_parameter_notes(used, Settings()))

def test_cli_version_and_the_help_of_flags_and_the_window():
    """mrs --version; a flag takes no value, so its help shows none (not '<bool>', which
    made users type '--overwrite true'); --window takes two numbers, START END."""
    from muscle_redundancy import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and f"muscle-redundancy {__version__}" in result.output
    result = runner.invoke(app, ["solve", "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    rows = {line.split()[1]: line for line in result.output.splitlines() if "│ --" in line}
    assert "<bool>" not in rows["--overwrite"] and "<bool>" not in rows["--report"]
    assert "START END" in rows["--window"] and "float,float" not in rows["--window"]


def test_inspect_shows_a_table_with_repeated_time_stamps(tmp_path):
    """mrs solve refuses repeated time stamps (naming the line); mrs inspect still shows the
    table, saying which rows repeat and that the solve will refuse them."""
    repeated = tmp_path / "repeated.sto"
    repeated.write_text("repeated\ninDegrees=yes\nendheader\ntime\tknee\n0\t1\n0.1\t2\n"
                        "0.1\t2.5\n0.2\t3\n")
    result = runner.invoke(app, ["inspect", str(repeated)])
    assert result.exit_code == 0, result.output
    assert "3 rows" in flat(result) and "line 7" in flat(result)
    assert "mrs solve refuses such a file" in flat(result)
    with pytest.raises(StorageError, match="remove the repeated rows|Remove the repeated rows"):
        read_storage(repeated)


def test_a_comma_separated_table_is_said_to_be(tmp_path):
    table = tmp_path / "commas.sto"
    table.write_text("commas\nendheader\ntime,knee\n0,1\n0.1,2\n")
    with pytest.raises(StorageError, match="separated by commas.*by tabs"):
        read_storage(table)


def test_a_worker_python_without_numpy_is_named(shared_dir, tmp_path, monkeypatch):
    """MRS_OPENSIM_PYTHON pointing at a Python that lacks NumPy: a message saying what to
    install where, not the worker's traceback as 'the analysis failed' (no OpenSim needed:
    the interpreter is a stand-in)."""
    import stat

    from muscle_redundancy.io.muscle_analysis import MuscleAnalysisError, compute_muscle_geometry

    fake = tmp_path / "python-without-numpy"
    fake.write_text(
        "#!/bin/sh\n"
        'echo "Traceback (most recent call last):" >&2\n'
        "echo \"ModuleNotFoundError: No module named 'numpy'\" >&2\n"
        "exit 1\n"
    )
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("MRS_OPENSIM_PYTHON", str(fake))
    d = shared_dir / "data" / "gait10dof18musc_walking"
    with pytest.raises(MuscleAnalysisError) as caught:
        compute_muscle_geometry(
            d / "subject01.osim", d / "subject01_walk_IK.mot", ["knee_angle_r"],
            cache_dir=tmp_path / "cache",
        )
    message = str(caught.value)
    assert "has no module 'numpy'" in message and "-m pip install numpy" in message
    assert "Traceback" not in message


def test_a_note_is_said_even_when_the_inputs_then_fail(tmp_path, g2392):
    """Notes are said as they come: the motion_in_degrees override is shown although the
    window then turns out to lie outside the data."""
    cfg = config(tmp_path, g2392, motion_in_degrees="false", window_s="[0.3, 2.2]")
    with pytest.warns(UserWarning, match="motion_in_degrees = false overrides it"):
        with pytest.raises(TrialInputError, match="before the data"):
            load_trial(cfg)


def test_a_coordinate_no_muscle_of_the_model_crosses(tmp_path, g2392):
    """With automatic selection every crossing muscle is selected already: the remedy is only
    to leave the coordinate out."""
    from muscle_redundancy.input_checks import check_every_coordinate_crossed
    from muscle_redundancy.problem.muscle_geometry import MuscleGeometry

    arms = np.zeros((4, 1, 2))
    arms[:, 0, 0] = 0.03
    geometry = MuscleGeometry(np.arange(4.0), ("m",), ("knee", "lumbar"), np.ones((4, 1)), arms)
    with pytest.raises(TrialInputError, match="no muscle of the model crosses") as caught:
        check_every_coordinate_crossed(geometry, ["knee", "lumbar"], 1e-4, "here", False)
    assert "'lumbar'" in str(caught.value) and "to 'muscles'" not in str(caught.value)
    with pytest.raises(TrialInputError, match="no selected muscle crosses.*to 'muscles'"):
        check_every_coordinate_crossed(geometry, ["knee", "lumbar"], 1e-4, "here", True)


def test_tendon_stiffness_from_model_says_what_it_leaves_and_refuses_bad_strains(
    tmp_path, g2392
):
    cfg = config(tmp_path, g2392, coordinates="['ankle_angle_r']",
                 tendon_stiffness_from_model="true", settings={"tendon_stiffness": 20})
    with pytest.warns(UserWarning, match=r"settings.tendon_stiffness \(20\) applies only"):
        load_trial(cfg)
    broken = tmp_path / "broken.osim"
    broken.write_text((g2392 / "subject1.osim").read_text().replace(
        "<FmaxTendonStrain>0.033</FmaxTendonStrain>", "<FmaxTendonStrain>0</FmaxTendonStrain>", 1))
    bad = config(tmp_path, g2392, model=f"'{broken}'", tendon_stiffness_from_model="true")
    with pytest.raises(TrialInputError, match="defines no tendon stiffness"):
        load_trial(bad)


def _rows_removed(src: Path, dst: Path, start_s: float, end_s: float) -> Path:
    table = read_storage(src)
    keep = (table.time_s < start_s) | (table.time_s > end_s)
    write_storage(dst, table.time_s[keep], (list(table.labels), table.values[keep]),
                  in_degrees=table.in_degrees, overwrite=True)
    return dst


def test_a_gap_in_the_time_stamps_is_refused_and_a_short_one_noted(tmp_path, g2392):
    """A quarter of a stride missing from an ID file was bridged by the spline without a word
    (the ankle moment off by 25 N m there). Gaps outside the window and its padding are not
    the solve's business."""
    ident = read_storage(g2392 / "Walking_ID.sto")
    step = float(np.median(np.diff(ident.time_s)))
    holed = _rows_removed(g2392 / "Walking_ID.sto", tmp_path / "holed.sto", 1.0, 1.25)
    with pytest.raises(TrialInputError) as caught:
        load_trial(config(tmp_path, g2392, moments=f"'{holed}'"))
    message = str(caught.value)
    assert "inverse-dynamics file" in message and "holed.sto" in message
    assert "has a gap in its time stamps" in message and "samples missing" in message
    assert "window_s that avoids the gap" in message
    # two samples missing: bridged, and noted
    short = _rows_removed(g2392 / "Walking_ID.sto", tmp_path / "short.sto", 1.0,
                          1.0 + 1.5 * step)
    with pytest.warns(UserWarning, match="short.sto.*has missing frames, bridged"):
        trial = load_trial(config(tmp_path, g2392, moments=f"'{short}'"))
    assert any("missing frames" in n for n in trial.metadata["notes"])
    # far outside the window (0.6 to 1.9 s): nothing said
    early = _rows_removed(g2392 / "Walking_ID.sto", tmp_path / "early.sto", 0.05, 0.3)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        trial = load_trial(config(tmp_path, g2392, moments=f"'{early}'"))
    assert not [w for w in said if "missing frames" in str(w.message)]
    assert not [n for n in trial.metadata["notes"] if "missing frames" in n]


def test_a_variable_step_file_is_not_judged_for_gaps():
    """A forward simulation's states come at steps of 1 to 60 ms: complete data, not gaps."""
    from types import SimpleNamespace

    from muscle_redundancy.input_checks import check_time_gaps

    steps = np.random.default_rng(0).uniform(0.001, 0.06, 200)
    variable = SimpleNamespace(time_s=np.concatenate([[0.0], np.cumsum(steps)]))
    notes: list[str] = []
    check_time_gaps(variable, "motion", "states.sto", None, notes)
    assert notes == []
    even = SimpleNamespace(time_s=np.delete(np.arange(0, 2, 0.01), [100, 101]))
    with pytest.warns(UserWarning, match="about 2 samples missing"):
        check_time_gaps(even, "motion", "q.mot", None, notes)
    # a gap inside a long padding (50 samples of 10 ms before the window) is checked
    from muscle_redundancy.problem.settings import Settings

    gap_early = SimpleNamespace(time_s=np.delete(np.arange(0, 2, 0.01), np.arange(40, 50)))
    with pytest.raises(TrialInputError, match="about 10 samples missing"):
        check_time_gaps(gap_early, "motion", "q.mot", (0.9, 1.5), [],
                        Settings(padding_samples=50))
    check_time_gaps(gap_early, "motion", "q.mot", (0.9, 1.5), [], Settings())
    # rounded time stamps (120 Hz to the millisecond: steps of 8 and 9 ms) are even: judged
    for rate, decimals in ((120, 3), (150, 3), (60, 3), (120, 4)):
        stamps = np.round(np.arange(0, 3, 1 / rate), decimals)
        holed = SimpleNamespace(time_s=stamps[(stamps < 1.0) | (stamps > 1.3)])
        with pytest.raises(TrialInputError, match="has a gap in its time stamps"):
            check_time_gaps(holed, "motion", "q.mot", (0.5, 2.5), [])
    short = SimpleNamespace(time_s=np.delete(np.arange(0, 0.1, 0.01), [4, 5]))
    with pytest.warns(UserWarning, match="missing frames"):  # one long step of seven
        check_time_gaps(short, "motion", "q.mot", None, [])


def _knee_changed(shared_dir: Path, tmp_path: Path, old: str, new: str) -> Path:
    d = shared_dir / "data" / "gait10dof18musc_walking"
    text = (d / "subject01.osim").read_text()
    start = text.index('<Coordinate name="knee_angle_r">')
    end = text.index("</Coordinate>", start)
    block = text[start:end]
    assert old in block
    model = tmp_path / "knee.osim"
    model.write_text(text[:start] + block.replace(old, new) + text[end:])
    return model


def _walk2d(shared_dir: Path, model: Path) -> TrialConfig:
    d = shared_dir / "data" / "gait10dof18musc_walking"
    return TrialConfig.from_dict({
        "model": str(model), "motion": str(d / "subject01_walk_IK.mot"),
        "moments": str(d / "subject01_walk_ID.sto"),
        "coordinates": ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"],
        "window_s": [0.6, 1.9], "cache_dir": str(model.parent / "cache")})


def test_a_chosen_coordinate_the_model_locks_is_refused_before_opensim(shared_dir, tmp_path):
    """It failed inside OpenSim's muscle analysis, with the advice to give a MuscleAnalysis
    folder instead."""
    model = _knee_changed(shared_dir, tmp_path, "<locked>false</locked>", "<locked>true</locked>")
    with pytest.raises(TrialInputError) as caught:
        load_trial(_walk2d(shared_dir, model))
    message = str(caught.value)
    assert "knee.osim" in message and "locks coordinate(s) 'knee_angle_r'" in message
    assert "unlock them in the model, or leave them out of 'coordinates'" in message
    assert "MuscleAnalysis" not in message


def test_a_clamped_coordinate_the_motion_leaves_is_noted(shared_dir, tmp_path):
    """OpenSim holds a clamped coordinate at its limit, and the lengths and moment arms there
    are the limit's; the solve went on without a word (objective 0.347 against 0.326)."""
    from muscle_redundancy.input_checks import check_posed_coordinates
    from muscle_redundancy.io.osim_model import read_osim_model

    clamped = _knee_changed(shared_dir, tmp_path, "<clamped>false</clamped>",
                            "<clamped>true</clamped>")
    text = clamped.read_text().replace("<range>-2.0943950999999998 0.17453293</range>",
                                       "<range>-0.5 0.17453293</range>", 1)
    clamped.write_text(text)
    config = _walk2d(shared_dir, clamped)
    motion = read_storage(config.motion)
    notes: list[str] = []
    with pytest.warns(UserWarning, match="clamps coordinate 'knee_angle_r' to -28.6 degrees to "
                      "10.0 degrees"):
        check_posed_coordinates(config, read_osim_model(clamped), motion, notes)
    assert len(notes) == 1  # within the window (0.6 to 1.9 s) and its margin:
    assert "but the motion reaches -69.4 degrees, 40.7 degrees below the lower limit" in notes[0]
    assert "unclamp it in the model" in notes[0]
    wide = _knee_changed(shared_dir, tmp_path, "<clamped>false</clamped>",
                         "<clamped>true</clamped>")  # the model's own range holds the walk
    quiet: list[str] = []
    check_posed_coordinates(config, read_osim_model(wide), motion, quiet)
    assert quiet == []
    # a filtered IK overshooting a limit by a hundredth of a degree is not worth a note
    knee = np.degrees(read_storage(config.motion).column("knee_angle_r")).max()
    text = wide.read_text().replace("<range>-2.0943950999999998 0.17453293</range>",
                                    f"<range>-2.0943950999999998 {np.radians(knee - 0.01)}"
                                    "</range>", 1)
    wide.write_text(text)
    check_posed_coordinates(config, read_osim_model(wide), motion, quiet)
    assert quiet == []


def test_tendons_the_model_makes_rigid_are_noted_when_solved_compliant(tmp_path, g2392):
    """ignore_tendon_compliance = true in the model was ignored without a word."""
    from muscle_redundancy.input_checks import model_parameter_notes
    from muscle_redundancy.problem.settings import Settings

    text = (g2392 / "subject1.osim").read_text()
    start = text.index('<Thelen2003Muscle name="soleus_r">')
    end = text.index("</Thelen2003Muscle>", start)
    block = text[start:end].replace("<max_isometric_force>",
                                    "<ignore_tendon_compliance>true</ignore_tendon_compliance>"
                                    "<max_isometric_force>", 1)
    model = tmp_path / "rigid_soleus.osim"
    model.write_text(text[:start] + block + text[end:])
    trial = load_trial(config(tmp_path, g2392, model=f"'{model}'",
                              coordinates="['knee_angle_r', 'ankle_angle_r']"))
    assert trial.metadata["model_rigid_tendon_muscles"] == ["soleus_r"]
    said = [n for n in model_parameter_notes(trial, Settings()) if "ignore_tendon" in n]
    assert len(said) == 1 and "gives soleus_r rigid tendons (ignore_tendon_compliance" in said[0]
    assert "formulation F3 gives every tendon its compliance" in said[0]
    assert not [n for n in model_parameter_notes(trial, Settings(formulation="rigid"))
                if "ignore_tendon" in n]
    assert not [n for n in model_parameter_notes(trial, Settings(), static_optimization=True)
                if "ignore_tendon" in n]
    # a RigidTendonMuscle is noted as well (was solved with a compliant tendon without a word)
    retyped = block.replace("<ignore_tendon_compliance>true</ignore_tendon_compliance>", "")
    retyped = retyped.replace("<Thelen2003Muscle ", "<RigidTendonMuscle ")
    model.write_text(text[:start] + retyped + "</RigidTendonMuscle>"
                     + text[end + len("</Thelen2003Muscle>"):])
    trial = load_trial(config(tmp_path, g2392, model=f"'{model}'",
                              coordinates="['knee_angle_r', 'ankle_angle_r']"))
    assert trial.metadata["model_rigid_tendon_muscles"] == ["soleus_r"]
    assert [n for n in model_parameter_notes(trial, Settings()) if "RigidTendonMuscle" in n]


def test_moments_in_newton_millimetres_are_refused_before_solving(tmp_path, g2392):
    table = read_storage(g2392 / "Walking_ID.sto")
    scaled = tmp_path / "id_Nmm.sto"
    write_storage(scaled, table.time_s, (list(table.labels), table.values * 1000),
                  in_degrees=table.in_degrees, overwrite=True)
    path = small_toml(tmp_path, g2392, moments=f"'{scaled}'",
                      settings={"formulation": "'F3'"})
    result = runner.invoke(app, ["solve", str(path), "--output", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    text = flat(result)
    assert "the problem is infeasible" in text and "'knee_angle_r'" in text
    assert "id_Nmm.sto" in text and "not N mm" in text
    assert not (tmp_path / "out").exists()


def test_a_reserve_that_carries_a_large_share_of_the_moment_is_noted():
    from types import SimpleNamespace

    import pandas as pd

    from muscle_redundancy.workflow import large_reserve_notes

    time = pd.Index([0.0, 0.1, 0.2], name="time")
    moments = pd.DataFrame({"hip": [10.0, -60.0, 20.0], "knee": [30.0, 40.0, 5.0]}, index=time)
    reserves = pd.DataFrame({"hip": [0.5, -12.0, 1.0], "knee": [0.3, 0.9, 0.1]}, index=time)
    notes = large_reserve_notes(SimpleNamespace(reserve_torques_Nm=reserves,
                                                moments_id_Nm=moments))
    assert len(notes) == 1  # the knee's 0.9 N m is below 1 N m (and 2 % of its moment)
    assert "'hip' reaches -12 N m at 0.1 s (20% of its largest moment, 60 N m)" in notes[0]
    small = reserves.assign(hip=[0.5, -5.0, 1.0])  # 8 % of the hip's moment: not noted
    assert large_reserve_notes(SimpleNamespace(reserve_torques_Nm=small,
                                               moments_id_Nm=moments)) == []
    # near an end the data leave unpadded, the note says so and gives the reserve away from
    # it; a zero moment's reserve is noted without a share (no division by zero)
    edge = reserves.assign(hip=[0.5, 0.4, -12.0])
    unpadded = {"window_s": [0.0, 0.2], "padded_window_s": [-0.05, 0.2]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (at_edge,) = large_reserve_notes(SimpleNamespace(
            reserve_torques_Nm=edge, moments_id_Nm=moments, info=unpadded, converged=True))
        assert "reaches -12 N m at 0.2 s" in at_edge
        assert "within 50 ms of an end of the window the data leave unpadded" in at_edge
        assert "(away from it, 0.5 N m)" in at_edge
        (zero,) = large_reserve_notes(SimpleNamespace(
            reserve_torques_Nm=reserves, moments_id_Nm=moments.assign(hip=0.0)))
    assert "reaches -12 N m at 0.1 s: the selected muscles" in zero
    assert large_reserve_notes(SimpleNamespace(reserve_torques_Nm=reserves, moments_id_Nm=moments,
                                               converged=False)) == []


def test_a_refused_input_file_gets_no_advice_to_avoid_opensim():
    """The worker's own refusals (a motion file it cannot read, a locked coordinate: its exit
    status 3) were followed by 'Alternatively give a precomputed MuscleAnalysis folder', which
    sent users away from the file to fix; an OpenSim failure still gets that advice."""
    import pickle

    from muscle_redundancy.io.muscle_analysis import MuscleAnalysisError
    from muscle_redundancy.workflow import _analysis_failed

    refused = MuscleAnalysisError("motion file q.mot: 21 column labels", input_error=True)
    assert "Alternatively" not in str(_analysis_failed(refused))
    assert "q.mot: 21 column labels" in str(_analysis_failed(refused))
    crashed = MuscleAnalysisError("RuntimeError: SimTK exception")
    assert "Alternatively give a precomputed MuscleAnalysis folder" in str(
        _analysis_failed(crashed))
    assert pickle.loads(pickle.dumps(refused)).input_error is True


def test_moments_offset_from_the_motion_by_part_of_a_sample_are_noted(tmp_path, g2392):
    """An ID file shifted by 30 ms against its IK solved without a word."""
    table = read_storage(g2392 / "Walking_ID.sto")
    step = float(np.median(np.diff(table.time_s)))
    shifted = tmp_path / "id_shifted.sto"
    write_storage(shifted, table.time_s + 0.5 * step, (list(table.labels), table.values),
                  in_degrees=table.in_degrees, overwrite=True)
    with pytest.warns(UserWarning, match="id_shifted.sto' are offset from the motion file's"):
        trial = load_trial(config(tmp_path, g2392, moments=f"'{shifted}'"))
    assert any("are they of the same trial?" in n for n in trial.metadata["notes"])
    whole = tmp_path / "id_whole.sto"  # a whole number of samples: nothing to say
    write_storage(whole, table.time_s + 2 * step, (list(table.labels), table.values),
                  in_degrees=table.in_degrees, overwrite=True)
    trial = load_trial(config(tmp_path, g2392, moments=f"'{whole}'"))
    assert not any("offset from the motion" in n for n in trial.metadata["notes"])


def test_swapped_motion_and_moments_files_are_said_to_look_swapped(tmp_path, g2392):
    swapped = config(tmp_path, g2392, motion=f"'{g2392 / 'Walking_ID.sto'}'",
                     moments=f"'{g2392 / 'Walking_IK.mot'}'")
    with pytest.raises(TrialInputError, match="columns of an inverse-dynamics file: check "
                       "'motion' and 'moments'"):
        load_trial(swapped)
    ik_as_id = config(tmp_path, g2392, moments=f"'{g2392 / 'Walking_IK.mot'}'")
    with pytest.raises(TrialInputError, match="it looks like a motion file; check 'motion' and "
                       "'moments'"):
        load_trial(ik_as_id)


def test_a_muscle_the_model_disables_is_noted_under_automatic_selection(tmp_path, g2392):
    text = (g2392 / "subject1.osim").read_text()
    for name in ("soleus_r", "soleus_l"):
        start = text.index(f'<Thelen2003Muscle name="{name}">')
        end = text.index("</Thelen2003Muscle>", start)
        block = text[start:end].replace("<isDisabled>false</isDisabled>",
                                        "<isDisabled>true</isDisabled>", 1)
        text = text[:start] + block + text[end:]
    model = tmp_path / "no_soleus.osim"
    model.write_text(text)
    with pytest.warns(UserWarning, match="disables soleus_r \\(appliesForce false"):
        trial = load_trial(config(tmp_path, g2392, model=f"'{model}'"))
    said = [n for n in trial.metadata["notes"] if "disables" in n]
    assert len(said) == 1 and "soleus_l" not in said[0]  # the right leg's coordinates
    assert "soleus_r" not in trial.muscle_names


def test_the_edge_notes_are_kept_in_the_summary(tmp_path, g2392):
    """The note that the window could not be padded was printed by `mrs solve` only: not in
    summary.json, mrs inspect, the report or a batch."""
    path = small_toml(tmp_path, g2392, window_s="[0.516, 1.2]")
    out = tmp_path / "edge"
    result = runner.invoke(app, ["solve", str(path), "--output", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    kept = [n for n in summary["solution_notes"] if "could not be padded" in n]
    assert len(kept) == 1 and "at its start" in kept[0]
    assert flat(result).count("could not be padded") == 1  # said once


def test_the_results_folder_is_said_absolute_and_a_static_optimizations_time_in_full(
        tmp_path, g2392, monkeypatch):
    """`results written to results/f4` (relative, from --output) beside an absolute path from
    the configuration's `output`; and a static optimization's line read 'IPOPT 0.0 s'."""
    path = small_toml(tmp_path, g2392)
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["solve", str(path), "--static-optimization", "--output", "so"])
    assert result.exit_code == 0, result.output
    text = flat(result)
    assert f"results written to {tmp_path / 'so'}" in text
    assert "IPOPT 0.0 s" not in text and " solve " in text


def test_the_solutions_notes_are_said_once_by_the_cli_and_by_solve_config(tmp_path, g2392):
    """The solution's notes (here reserves carrying a share of the moments the few muscles
    cannot give) are printed once by mrs solve, as before, and said by solve_config from
    Python as SolutionNote warnings (a review: solve_config kept them quiet)."""
    import warnings

    from muscle_redundancy.solving.solution_notes import SolutionNote
    from muscle_redundancy.workflow import solve_config

    path = small_toml(tmp_path, g2392, muscles="['med_gas_r']")
    out = tmp_path / "cli"
    result = runner.invoke(app, ["solve", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    notes = json.loads((out / "summary.json").read_text())["solution_notes"]
    assert notes and all(n.startswith("the reserve torque of") for n in notes), notes
    printed = flat(result)
    for note in notes:
        assert printed.count(" ".join(note.split())[:80]) == 1, note
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        solution = solve_config(path, output=tmp_path / "python")
    assert [str(w.message) for w in said if w.category is SolutionNote] == notes
    assert solution.info["solution_notes"] == notes


@pytest.mark.parametrize(
    "extra, message",
    [
        ({"window_s": [float("nan"), 1.0]}, "the start and the end must be finite numbers"),
        ({"window_s": [0.0, float("inf")]}, "the start and the end must be finite numbers"),
        ({"moment_arm_threshold_m": float("inf")}, "moment_arm_threshold_m must be a finite"),
        ({"muscle_analysis_max_rate_hz": float("inf")}, "muscle_analysis_max_rate_hz must be"),
        ({"filter": {"cutoff_hz": float("inf")}}, "a cutoff must be a positive finite number"),
        ({"filter": {"moments_hz": float("nan")}}, "a cutoff must be a positive finite number"),
    ],
)
def test_a_non_finite_number_in_a_configuration_is_refused_by_name(extra, message):
    """A helper's check: window_s = [nan, 1] said 'the start must be before the end', and an
    infinite window end, moment-arm threshold, posing rate or filter cutoff was accepted."""
    base = {"model": "m.osim", "motion": "q.mot", "moments": "id.sto", "coordinates": ["a"]}
    with pytest.raises(TrialInputError, match=re.escape(message)):
        TrialConfig.from_dict({**base, **extra})


def test_cli_inspect_a_muscle_analysis_folder(g2392, tmp_path):
    """A user test: mrs inspect refused the MuscleAnalysis folder the README names as an
    input ('not a muscle_redundancy results folder'). Now it summarizes it: muscles, frames,
    the coordinates with moment arms and the muscles crossing each (the ankle: the 12 leg
    muscles below the knee)."""
    folder = g2392 / "muscle_analysis"
    result = runner.invoke(app, ["inspect", str(folder)])
    assert result.exit_code == 0, result.output
    text = flat(result)
    assert "92 muscles, 87 frames, 0.516667 to 1.95 s, 60 Hz" in text
    assert "moment arms for 5 coordinates" in text and "(80 more: --all)" in text
    assert re.search(r"ankle_angle_r\s*│\s*12\s*│", result.output)
    length_only = tmp_path / "ma"
    length_only.mkdir()
    (length_only / "run_MuscleAnalysis_Length.sto").write_bytes(
        next(folder.glob("*_MuscleAnalysis_Length.sto")).read_bytes())
    refused = runner.invoke(app, ["inspect", str(length_only)])
    assert refused.exit_code == 2 and "no MomentArm files" in flat(refused)


def test_cli_inspect_a_table_of_loads_and_an_uneven_one(tmp_path):
    """A user test: an inverse-dynamics table was told 'as a motion, its angles would be read
    as radians', and an unevenly sampled file got one rate as if even."""
    loads = tmp_path / "id.mot"
    loads.write_text("id\nversion=1\nnRows=3\nnColumns=3\ninDegrees=no\nendheader\n"
                     "time\tknee_angle_r_moment\tground_force_vx\n"
                     "0.0\t1\t2\n0.01\t1\t2\n0.02\t1\t400\n")
    text = flat(runner.invoke(app, ["inspect", str(loads)]))
    assert "2 columns (plus time)" in text and "100 Hz;" in text
    assert "no column is an angle by its name" in text and "radians" not in text
    uneven = tmp_path / "q.mot"
    uneven.write_text("q\nversion=1\nnRows=4\nnColumns=2\ninDegrees=yes\nendheader\n"
                      "time\tknee_angle_r\n0.0\t1\n0.01\t2\n0.02\t3\n0.1\t4\n")
    text = flat(runner.invoke(app, ["inspect", str(uneven)]))
    assert "1 column (plus time)" in text
    assert "uneven: steps of 0.01 to 0.08 s, mean rate 30 Hz" in text
    assert "angles in degrees (inDegrees=yes)" in text
