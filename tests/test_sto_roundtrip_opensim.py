"""`.sto` files written by Solution.write are read back by OpenSim's own TimeSeriesTable
(in a subprocess: opensim and casadi cannot share a process) and by our read_storage, with equal
values."""

from __future__ import annotations

import json
import os
import subprocess
import textwrap

import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.io.muscle_analysis import opensim_available, opensim_python
from muscle_redundancy.io.solution_files import MOCO_SOLUTION, TABLES
from muscle_redundancy.io.storage import read_storage
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solve import solve

pytestmark = pytest.mark.opensim

READER = textwrap.dedent(
    """
    import json, sys
    import opensim as osim
    out = {}
    for path in sys.argv[1:]:
        table = osim.TimeSeriesTable(path)
        labels = list(table.getColumnLabels())
        times = list(table.getIndependentColumn())
        columns = []
        for j in range(table.getNumColumns()):
            column = table.getDependentColumnAtIndex(j)
            columns.append([column[i] for i in range(column.size())])
        values = [list(row) for row in zip(*columns)]
        key = "reserve_controls"
        note = table.getTableMetaDataAsString(key) if table.hasTableMetaDataKey(key) else None
        out[path] = {"labels": labels, "time": times, "values": values, key: note}
    json.dump(out, sys.stdout)
    """
)


def _in_opensim(script: str, files) -> dict:
    """What ``script`` prints as JSON, run by OpenSim's Python on ``files``."""
    proc = subprocess.run(
        [opensim_python(), "-c", script, *map(str, files)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    if not opensim_available():
        reason = f"opensim cannot be imported by {opensim_python()}"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    trial = make_example().trial
    solution = solve(trial, Settings(formulation="F3", mesh_intervals=30))
    folder = tmp_path_factory.mktemp("roundtrip") / "results"
    solution.write(folder)
    return folder


def test_opensim_reads_our_sto_files(written):
    files = [written / name for name in (*TABLES, "moments_Nm.sto", MOCO_SOLUTION)]
    tables = _in_opensim(READER, files)
    for path in files:
        theirs = tables[str(path)]
        ours = read_storage(path)
        assert tuple(theirs["labels"]) == ours.labels, path.name
        assert np.array_equal(np.array(theirs["time"]), ours.time_s), path.name
        values = np.array(theirs["values"], dtype=float)
        assert values.shape == ours.values.shape, path.name
        assert np.array_equal(values, ours.values), path.name  # shortest round-trip floats
        assert np.isfinite(values).all()
    moco = tables[str(written / MOCO_SOLUTION)]
    assert any(label.endswith("/activation") for label in moco["labels"])
    assert moco["reserve_controls"].startswith("normalized: reserve torque (N m) / reserve_scale")


TRAJECTORY = textwrap.dedent(
    """
    import json, sys
    import opensim as osim
    out = {}
    for path in sys.argv[1:]:
        trajectory = osim.MocoTrajectory(path)
        out[path] = {
            "states": list(trajectory.getStateNames()),
            "controls": list(trajectory.getControlNames()),
            "times": trajectory.getNumTimes(),
            "soleus": list(trajectory.getStateMat("/forceset/soleus_r/activation")),
        }
    json.dump(out, sys.stdout)
    """
)


def test_moco_reads_our_moco_solution_as_a_trajectory(written, tmp_path):
    """moco_solution.sto opens as a MocoTrajectory (to visualize it, or as a guess): states are
    the activations and, with compliant tendons, the normalized tendon forces; controls the
    excitations and reserves."""
    rigid = solve(make_example().trial, Settings(formulation="rigid", mesh_intervals=30))
    rigid_folder = rigid.write(tmp_path / "rigid")
    files = [written / MOCO_SOLUTION, rigid_folder / MOCO_SOLUTION]
    read = _in_opensim(TRAJECTORY, files)
    compliant, rigid_read = read[str(files[0])], read[str(files[1])]
    muscles = list(read_storage(written / "activations.sto").labels)
    assert compliant["states"] == [
        f"/forceset/{m}/{s}" for m in muscles for s in ("activation", "normalized_tendon_force")
    ]
    assert rigid_read["states"] == [f"/forceset/{m}/activation" for m in muscles]
    for trajectory in (compliant, rigid_read):
        assert trajectory["controls"][: len(muscles)] == [f"/forceset/{m}" for m in muscles]
        reserves = trajectory["controls"][len(muscles) :]
        assert reserves and all(c.startswith("/forceset/reserve_") for c in reserves)
    activations = read_storage(written / "activations.sto")
    assert compliant["times"] == len(activations.time_s)
    np.testing.assert_array_equal(compliant["soleus"], activations.column("soleus_r"))
