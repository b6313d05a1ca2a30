"""Messages on the user's inputs that name what to change: a filter cutoff the data's sampling
cannot carry names the file and the configuration key (and a time column that looks like
milliseconds); a per-muscle override of a muscle that is not solved is noted; '~' in the
command line's paths is the home folder, as in the configuration.

Bad files are modified copies of the shared gait2392 data written into pytest's tmp_path (its
MuscleAnalysis folder: no OpenSim needed).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from muscle_redundancy.io.config import TrialConfig
from muscle_redundancy.io.storage import read_storage, write_storage
from muscle_redundancy.workflow import TrialInputError, load_trial
from test_workflow_errors import toml_text

COORDS = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]


@pytest.fixture()
def g2392(shared_dir: Path) -> Path:
    return shared_dir / "data" / "gait2392_walking"


def write_config(tmp_path: Path, d: Path, extra: str = "", **fields: str) -> Path:
    """test_workflow_errors' gait2392 configuration on three coordinates, plus ``extra``
    TOML at its end."""
    path = tmp_path / "trial.toml"
    path.write_text(toml_text(d, **{"coordinates": str(COORDS), **fields}) + extra)
    return path


def load(path: Path):
    return load_trial(TrialConfig.from_toml(path))


# ----------------------------------------------------------------------------- filter cutoffs
@pytest.mark.parametrize(
    "section, key",
    [
        ("[filter]\ncutoff_hz = 40\n", "filter.cutoff_hz (or filter.moments_hz"),
        ("[filter]\nmoments_hz = 40\n", "filter.moments_hz below 30 Hz"),
    ],
)
def test_a_cutoff_above_the_nyquist_frequency_names_the_file_and_the_key(
    tmp_path, g2392, section, key
):
    with pytest.raises(TrialInputError) as error:
        load(write_config(tmp_path, g2392, section))
    message = str(error.value)
    assert "moments file" in message and "Walking_ID.sto" in message
    assert "sampled at 60 Hz" in message and key in message
    assert "not be in seconds" not in message


def test_a_geometry_cutoff_names_the_muscle_analysis_and_its_key(tmp_path, g2392):
    with pytest.raises(TrialInputError) as error:
        load(write_config(tmp_path, g2392, "[filter]\nlengths_hz = 40\n"))
    message = str(error.value)
    assert "muscle-tendon lengths" in message and "muscle_analysis" in message
    assert "filter.lengths_hz below 30 Hz" in message


def test_a_time_column_in_milliseconds_is_said_to_be_perhaps_not_seconds(tmp_path, g2392):
    table = read_storage(g2392 / "Walking_ID.sto")
    moments = write_storage(
        tmp_path / "ID_ms.sto", table.time_s * 1000, (list(table.labels), table.values)
    )
    with pytest.raises(TrialInputError) as error:
        load(write_config(tmp_path, g2392, moments=f"'{moments}'"))
    message = str(error.value)
    assert "ID_ms.sto" in message and "sampled at 0.06 Hz" in message
    assert "time column may not be in seconds" in message


# ----------------------------------------------------------------------------- '~' in paths
def test_tilde_in_the_command_lines_paths_is_the_home_folder(tmp_path, g2392, monkeypatch):
    from typer.testing import CliRunner

    from muscle_redundancy.cli import app

    home, work = tmp_path / "home", tmp_path / "work"
    (home / "data").mkdir(parents=True)
    work.mkdir()
    shutil.copy(g2392 / "subject1.osim", home / "data" / "model.osim")  # resolve() keeps it
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    write_config(home, g2392, coordinates="['ankle_angle_r']")
    runner = CliRunner()
    quick = ["--static-optimization", "--muscle", "soleus_r,tib_ant_r,med_gas_r"]
    result = runner.invoke(
        app,
        ["solve", "~/trial.toml", "--output", "~/results/t2", "--model", "~/data/model.osim"]
        + quick,
    )
    assert result.exit_code == 0, result.output
    assert (home / "results" / "t2" / "summary.json").is_file()
    assert TrialConfig.load(home / "results" / "t2" / "config.json").model == (
        home / "data" / "model.osim"
    )
    result = runner.invoke(app, ["solve", "~/trial.toml", "--set", "output=~/results/t3"] + quick)
    assert result.exit_code == 0, result.output
    assert (home / "results" / "t3" / "summary.json").is_file()
    assert not (work / "~").exists()
    result = runner.invoke(app, ["inspect", "~/results/t2"])
    assert result.exit_code == 0 and "converged" in result.output, result.output
    result = runner.invoke(app, ["inspect", "~/data/model.osim"])
    assert result.exit_code == 0 and "enabled muscles" in result.output, result.output


# ----------------------------------------------------------------------------- overrides
def test_an_override_of_a_muscle_not_solved_is_noted_with_the_name(tmp_path, g2392):
    overrides = (
        '[overrides.soleus_l]\ntendon_stiffness = 20\n'
        '[overrides."*gas_l"]\nmax_isometric_force = 500\n'
        '[overrides."soleus_r|tib_ant_l"]\ntendon_stiffness = 30\n'
        '[overrides."*gas*"]\ntendon_stiffness = 25\n'  # changes solved muscles: no note
    )
    with pytest.warns(UserWarning) as caught:
        trial = load(write_config(tmp_path, g2392, overrides))
    notes = [n for n in trial.metadata["notes"] if "override" in n]
    assert [str(w.message) for w in caught if "override" in str(w.message)] == notes
    assert len(notes) == 3
    assert notes[0].startswith("muscle override 'soleus_l' is not used for soleus_l: it is not ")
    assert "med_gas_l, lat_gas_l: they are not among the solved muscles" in notes[1]
    assert "is not used for tib_ant_l:" in notes[2] and "; close: tib_ant_r)" in notes[2]
    assert "; close: soleus_r)" in notes[0]
    assert "(_r / _l)" in notes[0]
    kt = {m.name: m.tendon_stiffness for m in trial.muscles}
    assert kt["soleus_r"] == 30 and kt["med_gas_r"] == 25 and "soleus_l" not in kt


def test_an_override_of_no_muscle_of_the_model_stays_an_error_naming_the_close_ones(
    tmp_path, g2392
):
    with pytest.raises(TrialInputError, match="'soleus_x' matches no muscle.*soleus_r"):
        load(write_config(tmp_path, g2392, "[overrides.soleus_x]\ntendon_stiffness = 20\n"))


def test_one_kilohertz_data_stamped_in_milliseconds_gets_the_hint_too():
    """1 kHz data stamped in ms read as 1 Hz, just above the first threshold (below 1 Hz):
    the message advised a cutoff below 0.5 Hz."""
    import numpy as np

    from muscle_redundancy.io.preprocessing import lowpass

    time_ms = np.arange(0.0, 2000.0, 1.0)
    with pytest.raises(TrialInputError, match="time column may not be in seconds"):
        lowpass(time_ms, np.sin(time_ms / 300.0)[:, None], 6.0, 4, what="inverse-dynamics "
                "moments", source="id.sto", setting="filter.moments_hz")
