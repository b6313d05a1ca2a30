"""The OpenSim worker's own pieces that need no OpenSim: its motion reader agrees with the
package's reader (``storage.read_storage``), which runs first, on how a file's columns are
separated."""

from __future__ import annotations

import numpy as np
import pytest

from muscle_redundancy.io.opensim_worker import read_motion
from muscle_redundancy.io.storage import read_storage

HEADER = "Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\n"


@pytest.mark.parametrize(
    "separator, end",
    [
        ("\t", ""),
        ("\t\t", ""),  # double tabs (an export of a spreadsheet, a hand edit)
        ("\t", "\t"),  # a trailing tab
        ("\t \t", " "),  # tabs with spaces between
        ("   ", ""),  # runs of spaces, no tab
    ],
    ids=["tabs", "double-tabs", "trailing-tab", "tab-space-tab", "spaces"],
)
def test_the_worker_reads_the_columns_as_the_package_does(tmp_path, separator, end):
    rows = [["time", "knee_angle_r", "ankle_angle_r"], ["0", "10.5", "-2"], ["0.01", "11", "-3"]]
    path = tmp_path / "motion.mot"
    path.write_text(HEADER + "".join(separator.join(row) + end + "\n" for row in rows))
    table = read_storage(path)
    labels, data, in_degrees = read_motion(str(path))
    assert labels == list(table.labels) == ["knee_angle_r", "ankle_angle_r"]
    assert np.array_equal(data[:, 0], table.time_s)
    assert np.array_equal(data[:, 1:], table.values)
    assert in_degrees is table.in_degrees is True


def test_a_tab_separated_label_may_hold_a_space_in_both_readers(tmp_path):
    path = tmp_path / "motion.mot"
    path.write_text(HEADER + "time\tknee angle\tankle_angle_r\n0\t1\t2\n0.01\t1\t2\n")
    assert read_motion(str(path))[0] == list(read_storage(path).labels)
    assert read_storage(path).labels == ("knee angle", "ankle_angle_r")
