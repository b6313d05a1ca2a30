"""Batch solving on Dask (muscle_redundancy.batch): manifests, resume, failures, crashed workers.

The slow tests solve the five treadmill strides of ``gait2392_ultrasound`` (ankle and knee, 7
muscles, trapezoidal, 40 intervals, 0.4 s of stance each) on a local cluster of 2 workers, with
the muscle geometry computed by OpenSim in a subprocess. The strides' IK files have no
``inDegrees`` header line although their angles are in degrees (and read as radians they give
nonsense geometry), so the base configuration says ``motion_in_degrees = true``.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from muscle_redundancy.batch import (
    BATCH_MARKER,
    ManifestError,
    batch_command,
    check_results,
    load_manifest,
    solve_many,
)
from muscle_redundancy.io.config import TrialConfig, TrialInputError

MUSCLES = [
    "med_gas_r",
    "lat_gas_r",
    "soleus_r",
    "tib_ant_r",
    "vas_lat_r",
    "bifemsh_r",
    "per_long_r",
]
STRIDES = (1, 2, 3, 4, 5)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def strides(shared_dir: Path, tmp_path_factory, opensim_required) -> dict:
    """The shared stride files (their IK has no inDegrees line: motion_in_degrees = true in the
    base configuration), a stance window per stride, a geometry cache shared by the tests."""
    from muscle_redundancy.io.storage import read_storage

    data = shared_dir / "data" / "gait2392_ultrasound"
    folder = tmp_path_factory.mktemp("ultrasound")
    trials = {}
    for n in STRIDES:
        start = float(read_storage(data / f"trial_{n}_IK.mot").time_s[0])
        trials[n] = {
            "motion": str(data / f"trial_{n}_IK.mot"),
            "moments": str(data / f"trial_{n}_ID.mot"),
            "window_s": [round(start + 0.6, 3), round(start + 1.0, 3)],
        }
    return {
        "model": str(data / "model.osim"),
        "data": data,
        "folder": folder,
        "cache": str(folder / "cache"),
        "trials": trials,
    }


def _base_toml(strides: dict, mesh_intervals: int = 40) -> str:
    return (
        "[base]\n"
        f"model = '{strides['model']}'\n"
        f"cache_dir = '{strides['cache']}'\n"
        "motion_in_degrees = true\n"
        "coordinates = ['ankle_angle_r', 'knee_angle_r']\n"
        f"muscles = {MUSCLES!r}\n"
        "settings.transcription = 'trapezoidal'\n"
        f"settings.mesh_intervals = {mesh_intervals}\n"
        "settings.fiber_length_bounds = { lower = 0.2, upper = 1.8 }\n"
    )


def _trial_toml(name: str, trial: dict, **extra) -> str:
    text = (
        f"\n[[trials]]\nname = '{name}'\nmotion = '{trial['motion']}'\n"
        f"moments = '{trial['moments']}'\nwindow_s = {trial['window_s']!r}\n"
    )
    for key, value in extra.items():
        text += f"{key} = {json.dumps(value)}\n"
    return text


def _stamp(folder: Path) -> tuple:
    """What changes if a results folder is written again."""
    marker = json.loads((folder / BATCH_MARKER).read_text())
    return (
        folder.stat().st_mtime_ns,
        (folder / "summary.json").stat().st_mtime_ns,
        marker["finished"],
        marker["worker"],
    )


# ----------------------------------------------------------------------------- slow: real strides
@pytest.mark.slow
@pytest.mark.opensim
def test_five_strides_and_a_broken_trial_then_resume(strides, tmp_path, capsys):
    root = tmp_path / "results"
    text = f"output_root = '{root}'\n" + _base_toml(strides)
    for n in STRIDES:
        text += _trial_toml(f"stride_{n}", strides["trials"][n])
    broken = dict(strides["trials"][2], moments=str(strides["folder"] / "missing_ID.mot"))
    text += _trial_toml("broken", broken)
    manifest = tmp_path / "strides.toml"
    manifest.write_text(text)

    assert batch_command(manifest, workers=2) == 1  # the broken trial fails the batch
    printed = capsys.readouterr().out
    assert "stride_5" in printed and "missing_ID.mot" in printed

    data = json.loads((root / "batch_summary.json").read_text())
    rows = {r["trial"]: r for r in data["trials"]}
    assert list(rows) == [f"stride_{n}" for n in STRIDES] + ["broken"]
    for n in STRIDES:
        row = rows[f"stride_{n}"]
        assert row["status"] == "converged", row
        assert row["iterations"] > 0 and row["objective"] > 0
        assert row["max_reserve_Nm"] < 5
        done, why = check_results(
            root / f"stride_{n}", load_manifest(manifest).trials[n - 1].config
        )
        assert done, why
        # the batch writes each solved trial's report (issue: figures and reports)
        assert (root / f"stride_{n}" / "report.pdf").stat().st_size > 0
        # the row's note has the solve's notes on its results too
        said = json.loads((root / f"stride_{n}" / "summary.json").read_text())
        for note in said.get("solution_notes", []):
            assert note[:500] in (row["note"] or ""), (note, row["note"])
    assert rows["broken"]["status"] == "input error"
    assert "missing_ID.mot" in rows["broken"]["error"]
    assert not (root / "broken").exists()
    assert len({rows[f"stride_{n}"]["worker"] for n in STRIDES}) == 2  # both workers used
    header = (root / "batch_summary.csv").read_text().splitlines()[0]
    assert header.startswith(
        "trial,status,converged,iterations,objective,max_reserve_Nm,wall_time_s"
    )
    # Nothing half-written is left beside the results.
    assert sorted(p.name for p in root.iterdir()) == sorted(
        [f"stride_{n}" for n in STRIDES] + ["batch_summary.csv", "batch_summary.json"]
    )

    before = {n: _stamp(root / f"stride_{n}") for n in STRIDES}
    again = solve_many(manifest, workers=2, progress=False)
    assert again.n_skipped == 5 and again.n_solved == 0 and again.n_failed == 1
    assert again.row("broken")["status"] == "input error"  # redone, fails again
    assert again.exit_code == 1
    for n in STRIDES:
        assert again.row(f"stride_{n}")["status"] == "skipped"
        assert _stamp(root / f"stride_{n}") == before[n], "a finished trial was solved again"

    # A changed setting for one trial: only that one is solved again.
    manifest.write_text(
        text.replace(
            f"name = 'stride_3'\nmotion = '{strides['trials'][3]['motion']}'",
            f"name = 'stride_3'\nsettings.mesh_intervals = 30\n"
            f"motion = '{strides['trials'][3]['motion']}'",
        )
    )
    third = solve_many(manifest, workers=2, progress=False)
    assert third.row("stride_3")["status"] == "converged", third.row("stride_3")
    assert "configuration changed (settings)" in third.row("stride_3")["note"]
    assert third.n_skipped == 4
    assert _stamp(root / "stride_3") != before[3]
    assert (
        json.loads((root / "stride_3" / "config.json").read_text())["settings"]["mesh_intervals"]
        == 30
    )


@pytest.mark.slow
@pytest.mark.opensim
def test_worker_killed_mid_trial_is_reported_and_resumed(strides, tmp_path):
    root = tmp_path / "results"
    # The victim is solved on a finer Radau mesh (a few seconds) so it is surely still running.
    text = f"output_root = '{root}'\n" + _base_toml(strides)
    text += _trial_toml(
        "victim",
        strides["trials"][1],
        **{"settings.transcription": "radau", "settings.mesh_intervals": 120},
    )
    text += _trial_toml("stride_2", strides["trials"][2])
    text += _trial_toml("stride_4", strides["trials"][4])
    manifest = tmp_path / "crash.toml"
    manifest.write_text(text)

    killed: dict = {}

    def kill_the_victim():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            for staging in root.glob(".victim.*.partial"):
                info = staging / "worker.json"
                if info.is_file():
                    try:
                        pid = json.loads(info.read_text())["pid"]
                    except (ValueError, KeyError):
                        continue  # being written
                    time.sleep(0.3)  # well inside the trial (OpenSim geometry, NLP, IPOPT)
                    os.kill(pid, signal.SIGKILL)
                    killed.update(pid=pid, staging=staging)
                    return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_the_victim, daemon=True)
    killer.start()
    summary = solve_many(manifest, workers=2, progress=False)
    killer.join(5)
    assert killed, "the victim's worker was never seen running"

    victim = summary.row("victim")
    assert victim["status"] == "crashed", victim
    assert "worker process running this trial died" in victim["error"]
    assert summary.row("stride_2")["status"] == "converged", summary.rows
    assert summary.row("stride_4")["status"] == "converged", summary.rows
    assert summary.exit_code == 1
    # The killed trial left no folder that looks finished: only its hidden staging folder.
    assert not (root / "victim").exists()
    assert killed["staging"].exists() and killed["staging"].name.startswith(".")
    trials = load_manifest(manifest).trials
    assert not check_results(root / "victim", trials[0].config)[0]

    before = _stamp(root / "stride_2")
    rerun = solve_many(manifest, workers=2, progress=False)
    assert rerun.row("victim")["status"] == "converged", rerun.row("victim")
    assert rerun.row("stride_2")["status"] == "skipped", (summary.rows, rerun.rows)
    assert rerun.row("stride_4")["status"] == "skipped", (summary.rows, rerun.rows)
    assert rerun.exit_code == 0
    assert _stamp(root / "stride_2") == before
    assert check_results(root / "victim", trials[0].config)[0]
    assert not killed["staging"].exists()  # the stale staging folder was cleaned
    assert not [p for p in root.iterdir() if p.name.startswith(".")]


# ----------------------------------------------------------------------------- fast: manifests
BASE = """
model = "model.osim"
motion = "default_IK.mot"
moments = "default_ID.mot"
coordinates = ["ankle_angle_r", "knee_angle_r"]
output = "ignored_by_a_batch"
[settings]
transcription = "trapezoidal"
mesh_intervals = 40
"""


def test_toml_manifest_base_file_overrides_and_outputs(tmp_path):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "base.toml").write_text(BASE)
    (tmp_path / "cfg" / "full.toml").write_text(
        BASE.replace('motion = "default_IK.mot"', 'motion = "full_IK.mot"')
    )
    manifest = tmp_path / "m.toml"
    manifest.write_text("""
base = "cfg/base.toml"
[[trials]]
name = "a"
motion = "a_IK.mot"
moments = "a_ID.mot"
window_s = [1.0, 1.5]
settings.mesh_intervals = 50
settings.solver.tolerance = 1e-4
[[trials]]
motion = "b_IK.mot"
[[trials]]
config = "cfg/full.toml"
output = "elsewhere/full"
[[trials]]
name = "d"
"filter.cutoff_hz" = 8
overrides."soleus_r".tendon_stiffness = 20
""")
    m = load_manifest(manifest)
    assert m.output_root == tmp_path / "m_results"
    a, b, full, d = m.trials
    assert (a.name, b.name, full.name, d.name) == ("a", "b_IK", "full", "d")
    assert a.config.model == tmp_path / "cfg" / "model.osim"  # relative to the base file
    assert a.config.motion == tmp_path / "a_IK.mot"  # relative to the manifest
    assert a.config.window_s == (1.0, 1.5)
    assert a.config.settings.mesh_intervals == 50
    assert a.config.settings.solver.tolerance == 1e-4
    assert a.config.settings.transcription == "trapezoidal"  # merged, not replaced
    assert b.config.settings.mesh_intervals == 40
    assert b.config.moments == tmp_path / "cfg" / "default_ID.mot"
    assert full.config.motion == tmp_path / "cfg" / "full_IK.mot"
    assert a.output == tmp_path / "m_results" / "a"
    assert full.output == tmp_path / "elsewhere" / "full"
    assert d.config.filter.cutoff_hz == 8
    assert d.config.overrides == {"soleus_r": {"tendon_stiffness": 20}}
    assert load_manifest(manifest, output_root=tmp_path / "x").trials[0].output == (
        tmp_path / "x" / "a"
    )
    # The payload shipped to a worker is plain JSON and rebuilds the same configuration.
    payload = json.loads(json.dumps(a.payload()))
    assert TrialConfig.model_validate(payload["config"]).settings.mesh_intervals == 50


def test_a_trial_setting_one_mesh_setting_clears_the_bases_other(tmp_path):
    """A base with mesh_intervals = 40 and a trial giving settings.mesh_interval_s was refused
    ("give either mesh_intervals or mesh_interval_s, not both"), with no way in TOML to unset
    the base's; the trial's now replaces it. A trial giving both is still refused."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "by_length.toml").write_text(BASE.replace("mesh_intervals = 40",
                                                          "mesh_interval_s = 0.02"))
    manifest = tmp_path / "m.toml"
    manifest.write_text("""
base = "base.toml"
[[trials]]
name = "dotted"
settings.mesh_interval_s = 0.01
[[trials]]
name = "table"
[trials.settings]
mesh_interval_s = 0.01
[[trials]]
name = "full"
config = "by_length.toml"
settings.mesh_intervals = 60
[[trials]]
name = "kept"
""")
    dotted, table, full, kept = (t.config.settings for t in load_manifest(manifest).trials)
    assert (dotted.mesh_intervals, dotted.mesh_interval_s) == (None, 0.01)
    assert (table.mesh_intervals, table.mesh_interval_s) == (None, 0.01)
    assert (full.mesh_intervals, full.mesh_interval_s) == (60, None)
    assert (kept.mesh_intervals, kept.mesh_interval_s) == (40, None)

    csv = tmp_path / "m.csv"
    csv.write_text("name,base,settings.mesh_interval_s\ns1,base.toml,0.01\ns2,base.toml,\n")
    s1, s2 = (t.config.settings for t in load_manifest(csv).trials)
    assert (s1.mesh_intervals, s1.mesh_interval_s) == (None, 0.01)
    assert (s2.mesh_intervals, s2.mesh_interval_s) == (40, None)

    inline = tmp_path / "inline.toml"
    inline.write_text("[base]\n" + BASE.split("[settings]")[0] + "settings.mesh_intervals = 40\n"
                      "[[trials]]\nname = 'x'\nsettings.mesh_interval_s = 0.01\n")
    (x,) = load_manifest(inline).trials
    assert (x.config.settings.mesh_intervals, x.config.settings.mesh_interval_s) == (None, 0.01)

    both = tmp_path / "both.toml"
    both.write_text('base = "base.toml"\n[[trials]]\nname = "b"\n'
                    "settings.mesh_intervals = 50\nsettings.mesh_interval_s = 0.01\n")
    with pytest.raises(ManifestError, match="not both"):
        load_manifest(both)


def test_toml_manifest_of_config_files_and_inline_base(tmp_path):
    (tmp_path / "one.toml").write_text(BASE.replace("default", "one"))
    (tmp_path / "two.toml").write_text(BASE.replace("default", "two"))
    manifest = tmp_path / "list.toml"
    manifest.write_text('output_root = "out"\ntrials = ["one.toml", "two.toml"]\n')
    m = load_manifest(manifest)
    assert [t.name for t in m.trials] == ["one", "two"]
    assert m.trials[1].config.motion == tmp_path / "two_IK.mot"
    assert m.trials[0].output == tmp_path / "out" / "one"

    inline = tmp_path / "inline.toml"
    inline.write_text(
        "[base]\n"
        + BASE.split("[settings]")[0]
        + "settings.formulation = 'F2'\n[[trials]]\nname = 'x'\n"
    )
    (trial,) = load_manifest(inline).trials
    assert trial.config.settings.formulation.value == "F2"
    assert trial.config.model == tmp_path / "model.osim"


def test_csv_manifest(tmp_path):
    (tmp_path / "base.toml").write_text(BASE)
    manifest = tmp_path / "trials.csv"
    manifest.write_text(
        "# a comment line\n"
        "name,base,motion,moments,window_s,settings.mesh_intervals,muscles\n"
        "s1,base.toml,s1_IK.mot,s1_ID.mot,2.9 3.3,30,soleus_r med_gas_r\n"
        "s2,base.toml,s2_IK.mot,s2_ID.mot,,,\n"
    )
    s1, s2 = load_manifest(manifest).trials
    assert s1.config.window_s == (2.9, 3.3) and s1.config.settings.mesh_intervals == 30
    assert s1.config.muscles == ["soleus_r", "med_gas_r"]
    assert s2.config.window_s is None and s2.config.settings.mesh_intervals == 40
    assert s2.config.motion == tmp_path / "s2_IK.mot"
    assert s2.output == tmp_path / "trials_results" / "s2"


@pytest.mark.parametrize(
    "text, expected",
    [
        ("trails = []\n", "unknown top-level key 'trails' (did you mean trials?)"),
        ("[[trials]]\nname = 'x'\nwindw_s = [1, 2]\n", "trial 1 ('x'): unknown key 'windw_s'"),
        (
            "[[trials]]\nname = 'x'\nmotion = 'a.mot'\n",
            "trial 1 ('x'): missing 'model', 'moments', 'coordinates'. Give a 'base'",
        ),
        ("base = 'no_such_base.toml'\n[[trials]]\nname = 'x'\n", "base configuration file"),
        (
            "[[trials]]\nname = 'x'\nbase = 'base.toml'\nsettings.formulation = 'F9'\n",
            "trial 1 ('x') is invalid:\n  field 'settings.formulation'",
        ),
        (
            "base = 'base.toml'\n[[trials]]\nname = 'x'\n[[trials]]\nname = 'x'\n",
            "trial 2 ('x'): the same name 'x' as trial 1",
        ),
        ("base = 'base.toml'\n[[trials]]\nname = '../up'\n", "cannot be a folder name"),
        (
            "base = 'base.toml'\noutput_root = 'res'\n[[trials]]\nname = 'walk'\n"
            "[[trials]]\nname = 'so'\noutput = 'res/walk/so'\n",
            "trial 2 ('so'): its results folder",
        ),
        (
            "base = 'base.toml'\noutput_root = 'res'\n[[trials]]\nname = 'a'\n"
            "[[trials]]\nname = 'b'\noutput = 'alias/a'\n",
            "are the same folder",
        ),
        (
            "base = 'base.toml'\noutput_root = 'res'\n[[trials]]\nname = 'batch_summary.csv'\n",
            "trial 1 ('batch_summary.csv'): its results folder",
        ),
        (
            "base = 'base.toml'\noutput_root = 'res'\n[[trials]]\nname = 'a'\n"
            "output = 'res/batch_summary.json/a'\n",
            "the file where the batch writes its summary (batch_summary.json)",
        ),
        (
            "base = 'base.toml'\noutput_root = 'res/all'\n[[trials]]\nname = 'a'\n"
            "output = 'res'\n",
            "holds the batch's output root",
        ),
        ("[[trials]\n", "is not valid TOML"),
        ("output_root = 'r'\n", "lists no trials"),
    ],
)
def test_manifest_errors_name_the_file_and_trial(tmp_path, text, expected):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "res").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "res")  # the same folder under another name
    manifest = tmp_path / "bad_manifest.toml"
    manifest.write_text(text)
    with pytest.raises(ManifestError) as info:
        load_manifest(manifest)
    message = str(info.value)
    assert f"manifest {str(manifest)!r}" in message
    assert expected in message


@pytest.mark.parametrize(
    "header, expected",
    [
        ("name,base,motoin", "bad CSV header: unknown column 'motoin' (did you mean motion?)"),
        ("name,base,settings.x,name", "bad CSV header: repeated column(s) ['name']"),
    ],
)
def test_csv_header_errors_name_the_file(tmp_path, header, expected):
    manifest = tmp_path / "bad.csv"
    manifest.write_text(header + "\na,base.toml,a.mot,a\n")
    with pytest.raises(ManifestError) as info:
        load_manifest(manifest)
    assert f"manifest {str(manifest)!r}" in str(info.value)
    assert expected in str(info.value)


def test_csv_row_without_base_names_the_trial(tmp_path):
    manifest = tmp_path / "rows.csv"
    manifest.write_text("name,motion\nfirst,a.mot\n")
    with pytest.raises(ManifestError, match=r"rows.csv', trial 1 \('first'\): missing 'model'"):
        load_manifest(manifest)


def test_batch_command_bad_manifest_exit_code_2(tmp_path, capsys):
    manifest = tmp_path / "m.toml"
    manifest.write_text("[[trials]]\nname = 'x'\n")
    assert batch_command(manifest, workers=1) == 2
    assert "m.toml" in capsys.readouterr().out
    assert batch_command(tmp_path / "absent.toml") == 2


# ----------------------------------------------------------------------------- fast: resume
def _fake_results(folder: Path, config: TrialConfig, converged=True, marker=True) -> None:
    """A results folder as a batch worker leaves it (without solving)."""
    from muscle_redundancy.batch import input_digests

    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(
        json.dumps(
            {
                "converged": converged,
                "iterations": 7,
                "objective": 0.5,
                "max_reserve_torque_Nm": 0.1,
                "input_notes": ["a note on the data"],
                "solution_notes": ["a large reserve"],
            }
        )
    )
    (folder / "config.json").write_text(config.with_changes({"output": str(folder)}).to_json())
    if marker:
        (folder / BATCH_MARKER).write_text(
            json.dumps({"input_digests": input_digests(config), "wall_time_s": 1.0, "worker": "w"})
        )


def _fake_manifest(folder: Path, base_extra: str = "", trials: str = "") -> Path:
    """m.toml over placeholder input files: a base with one coordinate, trial 'a', then
    ``trials`` (more TOML)."""
    for name in ("model.osim", "a_IK.mot", "a_ID.mot"):
        (folder / name).write_text(name)
    manifest = folder / "m.toml"
    manifest.write_text(
        "[base]\nmodel = 'model.osim'\ncoordinates = ['knee_angle_r']\n" + base_extra
        + "[[trials]]\nname = 'a'\nmotion = 'a_IK.mot'\nmoments = 'a_ID.mot'\n" + trials
    )
    return manifest


@pytest.fixture()
def fake_trial(tmp_path):
    manifest = _fake_manifest(tmp_path)
    return manifest, load_manifest(manifest).trials[0]


def test_check_results(fake_trial, tmp_path):
    _, trial = fake_trial
    folder = tmp_path / "r"
    assert check_results(folder, trial.config) == (False, "no results yet")
    _fake_results(folder, trial.config)
    assert check_results(folder, trial.config) == (True, "complete results found")
    # The output folder and the geometry cache do not matter.
    moved = trial.config.with_changes({"output": "/elsewhere", "cache_dir": "/tmp/c"})
    assert check_results(folder, moved)[0]
    # Nor how many processes solved the independent parts (same results).
    for workers in (1, 2, "auto"):
        scheduled = trial.config.with_changes({"settings.parallel_workers": workers})
        assert check_results(folder, scheduled)[0]
    threads = trial.config.with_changes({"settings.solver.linear_algebra_threads": 2})
    assert check_results(folder, threads)[0]  # nor the BLAS threads inside MUMPS
    allocator = trial.config.with_changes({"settings.solver.reuse_freed_memory": False})
    assert check_results(folder, allocator)[0]  # nor how the allocator served MUMPS
    interpreted = trial.config.with_changes({"settings.solver.compiled_derivatives": False})
    assert check_results(folder, interpreted)[0]  # nor compiled or interpreted derivatives
    changed = trial.config.with_changes({"settings.mesh_intervals": 33})
    assert check_results(folder, changed) == (False, "configuration changed (settings)")
    # The uF weight matters for F3 (the default formulation) ...
    weight = trial.config.with_changes({"settings.extra_control_weight": 0.0})
    assert check_results(folder, weight) == (False, "configuration changed (settings)")
    # ... not for a formulation without uF / uv (results written with the old default 0)
    rigid = trial.config.with_changes({"settings.formulation": "rigid"})
    _fake_results(tmp_path / "rigid", rigid.with_changes({"settings.extra_control_weight": 0.0}))
    assert check_results(tmp_path / "rigid", rigid)[0]
    f1 = trial.config.with_changes({"settings.formulation": "F1"})
    _fake_results(tmp_path / "f1", f1.with_changes({"settings.extra_control_weight": 0.5}))
    assert check_results(tmp_path / "f1", f1)[0]
    (tmp_path / "a_ID.mot").write_text("edited")
    assert check_results(folder, trial.config) == (False, "input file(s) changed: moments")


def test_a_resumed_batch_sees_an_edit_of_the_models_forceset_file(fake_trial, tmp_path):
    """The muscles of <ForceSet file="forces.xml"/> are read from that file: editing it must
    solve the trial again, as editing the model does."""
    _, trial = fake_trial
    (tmp_path / "model.osim").write_text('<Model><ForceSet file="forces.xml"/></Model>')
    (tmp_path / "forces.xml").write_text("<ForceSet>FM0 1000</ForceSet>")
    folder = tmp_path / "r"
    _fake_results(folder, trial.config)
    assert check_results(folder, trial.config) == (True, "complete results found")
    (tmp_path / "forces.xml").write_text("<ForceSet>FM0 2000</ForceSet>")
    assert check_results(folder, trial.config) == (
        False, "input file(s) changed: model file forces.xml")
    (tmp_path / "a_ID.mot").write_text("a_ID.mot")
    (folder / "NOT_CONVERGED.txt").write_text("x")
    assert "did not converge" in check_results(folder, trial.config)[1]


def test_results_from_before_the_minimum_padding_are_solved_again(fake_trial, tmp_path):
    """A config.json written before settings.padding_min_s existed was padded by exactly
    padding_samples (5 ms of 1 kHz data): it is not taken for the new default's results."""
    _, trial = fake_trial
    folder = tmp_path / "old"
    _fake_results(folder, trial.config)
    written = json.loads((folder / "config.json").read_text())
    del written["settings"]["padding_min_s"]
    (folder / "config.json").write_text(json.dumps(written))
    assert check_results(folder, trial.config) == (False, "configuration changed (settings)")
    exact = trial.config.with_changes({"settings.padding_min_s": 0.0})
    assert check_results(folder, exact) == (True, "complete results found")


def test_results_from_before_the_corrector_setting_are_solved_again(fake_trial, tmp_path):
    """A config.json written before settings.solver.corrector existed was solved without
    IPOPT's corrector: it is not taken for the results of the new default (auto)."""
    _, trial = fake_trial
    folder = tmp_path / "old"
    _fake_results(folder, trial.config)
    written = json.loads((folder / "config.json").read_text())
    del written["settings"]["solver"]["corrector"]
    (folder / "config.json").write_text(json.dumps(written))
    assert check_results(folder, trial.config) == (False, "configuration changed (settings)")
    without = trial.config.with_changes({"settings.solver.corrector": "none"})
    assert check_results(folder, without) == (True, "complete results found")


def test_the_printed_summary_points_at_the_trials_notes(tmp_path):
    """Notes on a solved trial's inputs or results live in batch_summary.csv's note column;
    the printed summary says which trials have them (not the skipped ones' reasons)."""
    from rich.console import Console

    from muscle_redundancy.batch import BatchSummary

    rows = [
        {"trial": "a", "status": "converged", "note": "storage file 'a.mot': dropped 1 row(s)"},
        {"trial": "b", "status": "converged", "note": None},
        {"trial": "c", "status": "skipped", "note": "complete results found"},
        {"trial": "d", "status": "not converged", "note": "a large reserve"},
    ]
    summary = BatchSummary(rows=rows, output_root=tmp_path, wall_time_s=1.0,
                           csv_path=tmp_path / "batch_summary.csv",
                           json_path=tmp_path / "batch_summary.json")
    console = Console(record=True, width=200)
    summary.print(console)
    text = console.export_text()
    assert "notes on the inputs or results of 2 solved trial(s), a, d" in text
    assert "the 'note' column of batch_summary.csv" in text
    rows[0]["note"] = rows[3]["note"] = None
    console = Console(record=True, width=200)
    summary.print(console)
    assert "notes on" not in console.export_text()


def test_half_written_folders_do_not_look_finished(fake_trial, tmp_path):
    _, trial = fake_trial
    # Killed after solve_config's rename but before the batch marker (never happens with the
    # batch's staging, but a folder written by `mrs solve` looks like this).
    _fake_results(tmp_path / "no_marker", trial.config, marker=False)
    assert "no batch_trial.json" in check_results(tmp_path / "no_marker", trial.config)[1]
    _fake_results(tmp_path / "no_config", trial.config)
    (tmp_path / "no_config" / "config.json").unlink()
    assert "config.json" in check_results(tmp_path / "no_config", trial.config)[1]
    _fake_results(tmp_path / "bad_summary", trial.config)
    (tmp_path / "bad_summary" / "summary.json").write_text('{"converged": tr')
    assert "summary.json" in check_results(tmp_path / "bad_summary", trial.config)[1]


def test_finished_batch_skips_without_a_cluster_and_cleans_stale_staging(fake_trial):
    manifest, trial = fake_trial
    _fake_results(trial.output, trial.config)
    stale = trial.output.parent / f".{trial.name}.abc123.partial"
    (stale / "result").mkdir(parents=True)
    (stale / "result" / "summary.json").write_text('{"converged": true}')
    old = trial.output.parent / f".{trial.name}.old-1-2"
    old.mkdir()
    other = trial.output.parent / ".someone_else.partial"
    other.mkdir()
    # Nothing to solve: the (unreachable) scheduler is never contacted.
    summary = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False)
    assert summary.row("a")["status"] == "skipped"
    assert summary.row("a")["iterations"] == 7
    # the notes of its solve are carried over (were: only why it was skipped)
    note = summary.row("a")["note"]
    assert note.startswith("complete results found")
    assert note.endswith("; a note on the data; a large reserve")
    assert summary.exit_code == 0 and summary.n_skipped == 1
    assert not stale.exists() and not old.exists()
    assert other.exists()  # not this batch's
    written = json.loads((summary.output_root / "batch_summary.json").read_text())
    assert written["counts"] == {"skipped": 1} and written["all_succeeded"] is True


def test_an_output_root_that_is_a_file_is_an_input_error(fake_trial, tmp_path):
    manifest, _ = fake_trial
    (tmp_path / "a_file").write_text("mine")
    for root, message in ((tmp_path / "a_file", "is a file; name a folder"),
                          (tmp_path / "a_file" / "x", "cannot make the batch's output root")):
        with pytest.raises(TrialInputError, match=message):
            solve_many(manifest, output_root=root, scheduler="tcp://127.0.0.1:9",
                       progress=False)
    assert (tmp_path / "a_file").read_text() == "mine"


def test_mrs_batch_command_line_bad_manifest(tmp_path):
    from typer.testing import CliRunner

    from muscle_redundancy.cli import app

    manifest = tmp_path / "broken.toml"
    manifest.write_text("[[trial]]\nnonsense = 1\n")
    result = CliRunner().invoke(app, ["batch", str(manifest), "--workers", "1"])
    assert result.exit_code == 2
    assert "broken.toml" in result.output


def test_mrs_batch_passes_its_options_on(tmp_path, monkeypatch):
    """--no-report reaches the batch (it was once dropped, and every trial got a report)."""
    from typer.testing import CliRunner

    import muscle_redundancy.batch as batch_module
    from muscle_redundancy.cli import app

    seen = []
    monkeypatch.setattr(batch_module, "batch_command", lambda *a, **k: seen.append(k) or 0)
    manifest = tmp_path / "m.toml"
    runner = CliRunner()
    assert runner.invoke(app, ["batch", str(manifest), "--no-report", "--force"]).exit_code == 0
    assert runner.invoke(app, ["batch", str(manifest), "-w", "3"]).exit_code == 0
    assert seen[0]["report"] is False and seen[0]["force"] is True
    assert seen[1]["report"] is True and seen[1]["workers"] == 3 and seen[1]["force"] is False


def test_ctrl_c_keeps_the_rows_of_trials_that_had_finished(fake_trial, monkeypatch):
    """A trial that finished while the batch was being interrupted has its results: its row
    says so, not 'cancelled' (only trials still running or waiting are cancelled)."""
    import rich.progress
    from distributed import Client

    import muscle_redundancy.batch as batch_module

    manifest, _ = fake_trial
    text = manifest.read_text()
    second = "[[trials]]\nname = 'b'\nmotion = 'a_IK.mot'\nmoments = 'a_ID.mot'\n"
    manifest.write_text(text + second)

    def finished_at_once(payload):
        return batch_module._row(payload["name"], "converged", payload["output"], converged=True,
                                 iterations=3)

    monkeypatch.setattr(batch_module, "run_trial", finished_at_once)
    cluster = dict(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=":0")
    with Client(**cluster) as client:
        real_update = rich.progress.Progress.update

        def interrupted(self, *args, **kwargs):
            if kwargs.get("advance"):  # the first trial counted: Ctrl-C once both are done
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline and not (
                    len(client.futures) == 2
                    and all(f.status == "finished" for f in client.futures.values())
                ):
                    time.sleep(0.02)
                raise KeyboardInterrupt
            return real_update(self, *args, **kwargs)

        monkeypatch.setattr(rich.progress.Progress, "update", interrupted)
        with pytest.raises(KeyboardInterrupt):
            solve_many(manifest, scheduler=client, progress=False)
    written = json.loads((manifest.parent / "m_results" / "batch_summary.json").read_text())
    statuses = {row["trial"]: row["status"] for row in written["trials"]}
    assert statuses == {"a": "converged", "b": "converged"}
    assert written["interrupted"] is True


def test_ctrl_c_counts_a_trial_whose_folder_was_written_in_this_batch(fake_trial, monkeypatch):
    """Workers that go down with Ctrl-C take their answers with them: a trial whose results
    folder was completed during this batch is counted from the folder; one with only older
    results (solved again with force) is cancelled."""
    import rich.progress
    from distributed import Client

    import muscle_redundancy.batch as batch_module

    manifest, _ = fake_trial
    extra = "".join(
        f"[[trials]]\nname = '{name}'\nmotion = 'a_IK.mot'\nmoments = 'a_ID.mot'\n"
        for name in ("b", "c")
    )
    manifest.write_text(manifest.read_text() + extra)
    trials = {t.name: t for t in load_manifest(manifest).trials}
    _fake_results(trials["c"].output, trials["c"].config)  # from an earlier batch
    long_ago = time.time() - 3600
    for path in trials["c"].output.iterdir():
        os.utime(path, (long_ago, long_ago))
    release = manifest.parent / "release"  # files, not events: the task is pickled
    b_marker = trials["b"].output / BATCH_MARKER
    b_output, b_config = trials["b"].output, trials["b"].config

    def solving(payload):
        name = payload["name"]
        if name == "a":
            return batch_module._row(name, "converged", payload["output"], converged=True)
        if name == "b":
            _fake_results(b_output, b_config)
        deadline = time.monotonic() + 30
        while not release.exists() and time.monotonic() < deadline:  # running at Ctrl-C
            time.sleep(0.02)
        return batch_module._row(name, "converged", payload["output"], converged=True)

    monkeypatch.setattr(batch_module, "run_trial", solving)
    cluster = dict(processes=False, n_workers=1, threads_per_worker=3, dashboard_address=":0")
    with Client(**cluster) as client:
        real_update = rich.progress.Progress.update

        def interrupted(self, *args, **kwargs):
            if kwargs.get("advance"):
                deadline = time.monotonic() + 30
                while not b_marker.exists() and time.monotonic() < deadline:
                    time.sleep(0.02)
                raise KeyboardInterrupt
            return real_update(self, *args, **kwargs)

        monkeypatch.setattr(rich.progress.Progress, "update", interrupted)
        try:
            with pytest.raises(KeyboardInterrupt):
                solve_many(manifest, scheduler=client, progress=False, force=True)
        finally:
            release.write_text("go")
    summary = json.loads((manifest.parent / "m_results" / "batch_summary.json").read_text())
    rows = {row["trial"]: row for row in summary["trials"]}
    assert rows["a"]["status"] == "converged"
    assert rows["b"]["status"] == "converged"
    assert "finished as the batch was interrupted" in rows["b"]["note"]
    assert rows["c"]["status"] == "cancelled"


# A batch script run as `mrs batch` is: its own session (a terminal's job), its trials fake
# (no solve), trial 'b' still running when the test sends SIGINT to the whole process group, as
# a terminal's Ctrl-C does. The fake trial is defined in the script's __main__, so Dask ships
# it to the worker by value.
_CTRL_C_SCRIPT = """
import json, os, signal, sys, time
from pathlib import Path

import muscle_redundancy.batch as batch
from muscle_redundancy.io.config import TrialConfig


def fake_run_trial(payload):
    name, final = payload["name"], Path(payload["output"])
    config = TrialConfig.model_validate(payload["config"])
    converged = name != "b"
    if name == "b":
        (final.parent / "b_running").write_text("")
        time.sleep(2.0)  # SIGINT comes meanwhile; the trial goes on to write its folder
    staging = final.parent / f".{name}.test.partial"
    staging.mkdir(parents=True)
    summary = {"converged": converged, "status": "Solve_Succeeded" if converged
               else "Maximum_Iterations_Exceeded", "iterations": 5, "objective": 0.25,
               "max_reserve_torque_Nm": 0.5}
    (staging / "summary.json").write_text(json.dumps(summary))
    if not converged:
        (staging / "NOT_CONVERGED.txt").write_text("NOT CONVERGED")
    effective = config.with_changes({"output": str(final)})
    (staging / "config.json").write_text(effective.to_json())
    (staging / batch.BATCH_MARKER).write_text(json.dumps(
        {"input_digests": batch.input_digests(config), "wall_time_s": 2.0, "worker": "w"}))
    os.replace(staging, final)
    return batch._row(name, "converged" if converged else "not converged", final,
                      converged=converged, iterations=5)


if __name__ == "__main__":
    # Python's own SIGINT handler, as in a terminal (a test run in the background of a shell
    # ignores SIGINT, and its children would inherit that)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    batch.run_trial = fake_run_trial
    sys.exit(batch.batch_command(sys.argv[1], workers=1, report=False))
"""


def _ctrl_c_while_b_runs(tmp_path):
    """Run the batch of fake trials a, b, c on 1 local worker; SIGINT to its process group
    while b runs. Returns (exit code, what it printed, the written summary's rows by trial)."""
    import subprocess
    import sys

    import muscle_redundancy.batch as batch_module

    manifest = _fake_manifest(
        tmp_path,
        trials="".join(
            f"[[trials]]\nname = '{name}'\nmotion = 'a_IK.mot'\nmoments = 'a_ID.mot'\n"
            for name in ("b", "c")
        ),
    )
    script = tmp_path / "batch_script.py"
    script.write_text(_CTRL_C_SCRIPT)
    running = tmp_path / "m_results" / "b_running"
    # the package under test, wherever the script (and its workers) run from
    package = str(Path(batch_module.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [package, *filter(None, [os.environ.get("PYTHONPATH")])]))
    with open(tmp_path / "printed.txt", "w+") as printed:
        run = subprocess.Popen([sys.executable, str(script), str(manifest)], cwd=tmp_path,
                               env=env, stdout=printed, stderr=subprocess.STDOUT,
                               start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            while not running.exists() and time.monotonic() < deadline and run.poll() is None:
                time.sleep(0.05)
            assert running.exists(), "trial b never ran"
            os.killpg(run.pid, signal.SIGINT)  # the batch and its workers, as Ctrl-C
            code = run.wait(timeout=60)
        finally:
            if run.poll() is None:
                os.killpg(run.pid, signal.SIGKILL)
                run.wait()
        printed.seek(0)
        text = printed.read()
    summary_file = tmp_path / "m_results" / "batch_summary.json"
    assert summary_file.exists(), text
    summary = json.loads(summary_file.read_text())
    assert summary["interrupted"] is True
    return code, text, {row["trial"]: row for row in summary["trials"]}


def test_ctrl_c_on_the_batch_prints_no_worker_tracebacks(tmp_path):
    """Ctrl-C signals the local workers too: each printed about 30 lines of traceback
    (CancelledError ... KeyboardInterrupt) before the summary. They leave it to the batch, which
    prints its summary and one line on how to resume."""
    code, printed, _ = _ctrl_c_while_b_runs(tmp_path)
    assert code == 130, printed
    assert "Traceback" not in printed and "KeyboardInterrupt" not in printed, printed
    assert printed.rstrip().splitlines()[-1] == "interrupted: rerun the same command to resume"


def test_ctrl_c_counts_a_trial_that_completed_its_folder_as_the_workers_stopped(tmp_path):
    """A trial running at Ctrl-C goes on until the workers are stopped and may complete its
    results folder meanwhile: the summary was made before, and listed it 'cancelled' although
    its folder was complete (a rerun skipped it as done). Now the folders are read once the
    workers are stopped: such a trial is listed as finished, converged or not as its
    summary.json says; only the trial that had not started is cancelled."""
    code, printed, rows = _ctrl_c_while_b_runs(tmp_path)
    assert code == 130, printed
    assert rows["a"]["status"] == "converged"
    b = rows["b"]
    assert (b["status"], b["converged"], b["iterations"]) == ("not converged", False, 5), b
    assert b["error"].startswith("IPOPT: Maximum_Iterations_Exceeded after 5 iterations. "), b
    assert b["note"].startswith("finished as the batch was interrupted"), b
    assert rows["c"]["status"] == "cancelled" and rows["c"]["error"] == "interrupted"
    assert (tmp_path / "m_results" / "b" / "summary.json").exists()


def test_an_output_root_of_another_manifest_is_refused(fake_trial, tmp_path):
    """A second manifest pointed at the first one's output root would replace its summary and
    its trials of the same names: refused, naming the other manifest; the first manifest may
    run there again."""
    manifest, trial = fake_trial
    _fake_results(trial.output, trial.config)
    first = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False)
    assert first.n_skipped == 1
    other = tmp_path / "other.toml"
    other.write_text(manifest.read_text().replace("[base]", "output_root = 'm_results'\n[base]"))
    with pytest.raises(TrialInputError, match="holds the results of another manifest") as e:
        solve_many(other, scheduler="tcp://127.0.0.1:9", progress=False)
    assert str(manifest) in str(e.value)
    again = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False)
    assert again.n_skipped == 1
    written = json.loads((first.output_root / "batch_summary.json").read_text())
    assert written["manifest"] == str(manifest)


def test_a_resumed_batch_writes_the_reports_its_earlier_run_did_not(fake_trial, monkeypatch):
    """Solved earlier with --no-report, then run again with reports: the trial is not solved
    again, its report is made from its results (and only where there is none)."""
    import muscle_redundancy.report as report_module

    manifest, trial = fake_trial
    _fake_results(trial.output, trial.config)
    made = []

    def fake_report(folder, *args, **kwargs):
        made.append(Path(folder))
        (Path(folder) / "report.pdf").write_bytes(b"%PDF")

    monkeypatch.setattr(report_module, "report_command", fake_report)
    summary = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False, report=True)
    assert made == [trial.output] and summary.n_skipped == 1 and summary.n_converged == 0
    note = summary.row("a")["note"]  # why skipped, the solve's notes, the report
    assert note.startswith("complete results found; ") and note.endswith("; its report written now")
    again = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False, report=True)
    assert made == [trial.output]
    assert again.row("a")["note"] == "complete results found; a note on the data; a large reserve"

    def broken_report(folder, *args, **kwargs):
        raise ValueError("no tables")

    (trial.output / "report.pdf").unlink()
    monkeypatch.setattr(report_module, "report_command", broken_report)
    third = solve_many(manifest, scheduler="tcp://127.0.0.1:9", progress=False, report=True)
    assert third.exit_code == 0
    assert third.row("a")["note"].endswith("report not written: ValueError: no tables")


def test_a_script_without_the_main_guard_gets_one_clear_message(tmp_path):
    """Each spawned Dask worker imports the script again and, unguarded, called solve_many:
    about 480 lines of Dask tracebacks ('Nanny failed to start'). Now each worker stops with
    the remedy, and the script's own error names it."""
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(
        "from muscle_redundancy.batch import solve_many\n"
        "solve_many([{'name': 't', 'model': 'm.osim', 'motion': 'q.mot', 'moments': 'id.sto',"
        " 'coordinates': ['a']}], output_root='out', workers=1, progress=False)\n"
    )
    run = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode != 0
    assert 'call it under `if __name__ == "__main__":`' in run.stderr  # the worker's message
    assert "move the call under it" in run.stderr.splitlines()[-1]  # the script's error
    assert len(run.stderr.splitlines()) < 40, run.stderr
    assert not (tmp_path / "out" / "t").exists()


def test_an_empty_settings_table_in_a_trial_keeps_the_bases(tmp_path):
    """A trial's [trials.settings] with everything commented out kept nothing of
    [base.settings] for a while (an empty table cleared its section); an empty overrides table
    still clears the base's overrides."""
    manifest = _fake_manifest(
        tmp_path,
        "[base.settings]\nformulation = 'rigid'\nmesh_intervals = 40\n"
        "[base.overrides.soleus_r]\ntendon_stiffness = 20\n",
        "[trials.settings]\n# formulation = 'F3'\n"
        "[[trials]]\nname = 'b'\nmotion = 'a_IK.mot'\nmoments = 'a_ID.mot'\n"
        "overrides = {}\n",
    )
    a, b = load_manifest(manifest).trials
    assert (a.config.settings.formulation.value, a.config.settings.mesh_intervals) == ("rigid", 40)
    assert a.config.overrides and b.config.overrides == {}
    assert b.config.settings.mesh_intervals == 40


def test_a_csv_row_with_fewer_cells_than_the_header_is_refused(tmp_path):
    """A user test: a row without its last cell (the window) was taken, and the trial solved
    the whole recording; an empty cell between commas still takes the base's value."""
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "base.toml").write_text(BASE)  # no window: all the data
    short = tmp_path / "short.csv"
    short.write_text("name,base,motion,window_s\n"
                     "s1,cfg/base.toml,a_IK.mot,1.0 1.5\n"
                     "s2,cfg/base.toml,b_IK.mot\n")
    with pytest.raises(ManifestError, match=r"short.csv', trial 2") as info:
        load_manifest(short)
    assert "3 cells but the header has 4 columns" in str(info.value)
    assert "missing window_s" in str(info.value)
    empty = tmp_path / "empty.csv"
    empty.write_text("name,base,motion,window_s\n"
                     "s1,cfg/base.toml,a_IK.mot,1.0 1.5\n"
                     "s2,cfg/base.toml,b_IK.mot,\n")
    s1, s2 = load_manifest(empty).trials
    assert s1.config.window_s == (1.0, 1.5) and s2.config.window_s is None
