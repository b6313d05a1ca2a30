"""Tests of OpenSim storage file reading and writing."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from muscle_redundancy.io.storage import (
    ColumnFormatter,
    ColumnNotFoundError,
    StorageError,
    StorageTable,
    read_storage,
    short_label,
    write_storage,
)

GOOD_V1 = """\
test table
version=1
nRows=3
nColumns=3
inDegrees=yes
Some free text line.
endheader
time\tknee_angle_r\tankle_angle_r
0.0\t1.5\t-2.0
0.01\t1.6\t-2.1
0.02\t1.7\t-2.2
"""


def _write(tmp_path, text, name="table.sto"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "line, degrees, declared",
    [
        ("inDegrees=yes", True, True),
        ("InDegrees=Yes", True, True),
        ("INDEGREES=no", False, True),
        ("", False, False),
    ],
)
def test_the_degrees_flag_is_read_in_any_case(tmp_path, line, degrees, declared):
    """As OpenSim's worker reads it: the key and its value in any case."""
    table = read_storage(_write(tmp_path, GOOD_V1.replace("inDegrees=yes", line)))
    assert (table.in_degrees, table.in_degrees_declared) == (degrees, declared)


# --- real shared files ---------------------------------------------------------------------


def test_read_v1_with_free_text_header(shared_dir):
    path = shared_dir / "data/gait2392_walking/Walking_IK.mot"
    table = read_storage(path)
    assert table.name == "Coordinates"
    assert table.in_degrees is True
    assert table.header["version"] == "1"
    assert table.values.shape == (121, 23)
    assert table.labels[0] == "pelvis_tilt"
    assert "Angles are in degrees." in table.notes
    assert table.time_s[0] == pytest.approx(0.5)
    assert table.column("hip_flexion_r")[0] == pytest.approx(19.63342332)


def test_read_v3_full_path_labels(shared_dir):
    path = shared_dir / "data/rajagopal_walking_3d/coordinates.sto"
    with pytest.warns(UserWarning, match="nColumns=40"):
        table = read_storage(path)
    assert table.header["version"] == "3"
    assert table.in_degrees is False
    assert table.labels[6] == "/jointset/hip_r/hip_flexion_r/value"
    assert table.short_labels[6] == "hip_flexion_r"
    assert table.column("hip_flexion_r")[0] == pytest.approx(0.3965801380677928)
    assert np.array_equal(
        table.column("hip_flexion_r"), table.column("/jointset/hip_r/hip_flexion_r/value")
    )


def test_plain_and_full_path_files_agree(shared_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = read_storage(shared_dir / "data/rajagopal_walking_3d/coordinates.sto")
    assembled = read_storage(shared_dir / "data/rajagopal_walking_3d/coordinates_assembled.sto")
    # the assembled file has no name line: its name falls back to the file stem
    assert assembled.name == "coordinates_assembled"
    np.testing.assert_allclose(
        raw.column("hip_flexion_r"), assembled.column("hip_flexion_r"), atol=1e-8
    )
    # a full-path request also finds a plain-label column
    assert np.array_equal(
        assembled.column("/jointset/hip_r/hip_flexion_r/value"),
        assembled.column("hip_flexion_r"),
    )


def test_read_moco_solution(shared_dir):
    path = shared_dir / "reference/mocoinverse/walk2d_rigid_rra_mesh0.02_solution.sto"
    table = read_storage(path)
    assert table.header["status"] == "Solve_Succeeded"
    assert table.header["success"] == "true"
    assert "soleus_r/activation" in table.short_labels
    activation = table.column("soleus_r/activation")
    excitation = table.column("soleus_r")  # the control /forceset/soleus_r
    assert activation.shape == excitation.shape == table.time_s.shape
    assert np.all((activation >= 0) & (activation <= 1))
    assert "knee_angle_r_speed" in table.short_labels


def test_read_muscle_analysis_file(shared_dir):
    folder = shared_dir / "data/gait2392_walking/muscle_analysis"
    table = read_storage(folder / "Walking_IK_MuscleAnalysis_Length.sto")
    assert table.values.shape == (87, 92)
    assert "soleus_r" in table.labels
    assert np.all(table.column("soleus_r") > 0.2)


def test_read_ultrasound_old_header_trailing_tabs(shared_dir):
    table = read_storage(shared_dir / "data/gait2392_ultrasound/trial_1_US.mot")
    assert table.labels == ("med_gas_l",)
    assert table.values.shape == (121, 1)
    assert table.in_degrees_declared is False
    assert table.column("med_gas_l")[0] == pytest.approx(77.9461895340)


def test_rra_file_repeats_last_time(shared_dir):
    path = shared_dir / "data/gait10dof18musc_walking/subject_adjusted_Kinematics_q.sto"
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert path.name in message and "2.499" in message
    assert "drop_duplicate_times=True" in message
    with pytest.warns(UserWarning, match=path.name):
        table = read_storage(path, drop_duplicate_times=True)
    assert np.all(np.diff(table.time_s) > 0)
    assert table.values.shape == (2536, 10)


# --- short labels and columns --------------------------------------------------------------


@pytest.mark.parametrize(
    ("label", "short"),
    [
        ("/jointset/hip_r/hip_flexion_r/value", "hip_flexion_r"),
        ("/jointset/hip_r/hip_flexion_r/speed", "hip_flexion_r_speed"),
        ("/forceset/soleus_r/activation", "soleus_r/activation"),
        ("/forceset/soleus_r", "soleus_r"),
        ("lambda_cid31_p0", "lambda_cid31_p0"),
        ("hip_flexion_r", "hip_flexion_r"),
    ],
)
def test_short_label(label, short):
    assert short_label(label) == short


def test_missing_column_message(tmp_path):
    path = _write(tmp_path, GOOD_V1)
    table = read_storage(path)
    with pytest.raises(ColumnNotFoundError) as info:
        table.column("knee_angle_l")
    message = str(info.value)
    assert isinstance(info.value, KeyError)
    assert str(path) in message
    assert "'knee_angle_l'" in message
    assert "Close matches" in message and "knee_angle_r" in message
    assert "ankle_angle_r" in message  # available labels listed


def test_to_dataframe(tmp_path):
    table = read_storage(_write(tmp_path, GOOD_V1))
    frame = table.to_dataframe()
    assert isinstance(frame, pd.DataFrame)
    assert frame.index.name == "time"
    assert list(frame.columns) == ["knee_angle_r", "ankle_angle_r"]
    assert frame.loc[0.01, "ankle_angle_r"] == pytest.approx(-2.1)


# --- bad input -----------------------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "nope.sto"
    with pytest.raises(StorageError, match="nope.sto.*does not exist"):
        read_storage(path)


def test_empty_file(tmp_path):
    path = _write(tmp_path, "", "empty.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    assert "empty.sto" in str(info.value) and "is empty" in str(info.value)


@pytest.mark.parametrize(
    "encoding, said",
    [
        ("utf-16", "is UTF-16 text"),  # Excel's 'Unicode Text': little-endian, with a mark
        ("utf-16-be", "has NUL bytes"),  # no byte-order mark
        ("utf-32", "is UTF-32 text"),
    ],
)
def test_a_utf16_file_is_said_to_be_and_to_save_as_utf8(tmp_path, encoding, said):
    path = tmp_path / "unicode.mot"
    path.write_bytes(GOOD_V1.replace("\n", "\r\n").encode(encoding))
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "unicode.mot" in message and said in message and "save the file as UTF-8" in message
    assert "endheader" not in message


def test_a_utf8_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "bom.mot"
    path.write_bytes(GOOD_V1.encode("utf-8-sig"))
    assert read_storage(path).labels == ("knee_angle_r", "ankle_angle_r")


def test_no_endheader(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("endheader\n", ""), "noend.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    assert "noend.sto" in str(info.value) and "'endheader'" in str(info.value)


def test_no_time_column(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("time\t", "t\t"), "notime.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    assert "notime.sto" in str(info.value) and "'time'" in str(info.value)


def test_truncated_row(tmp_path):
    text = GOOD_V1.rstrip("\n").rsplit("\t", 1)[0] + "\n"  # last row loses its last value
    path = _write(tmp_path, text, "truncated.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "truncated.sto" in message and "line 11" in message and "too few" in message


def test_non_numeric_value(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("-2.1", "abc"), "text.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "text.sto" in message and "line 10" in message
    assert "'abc'" in message and "'ankle_angle_r'" in message


def test_nan_values(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("1.6", "NaN"), "nan.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "nan.sto" in message and "'knee_angle_r'" in message and "time 0.01" in message
    assert "ankle_angle_r" not in message


@pytest.mark.parametrize("text", ["inf", "-Infinity", "1e999"])
def test_infinite_values_are_refused_as_nan_values_are(tmp_path, text):
    """An inf in a used inverse-dynamics column reached SciPy's spline: a traceback, exit 1."""
    path = _write(tmp_path, GOOD_V1.replace("1.6", text), "inf.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "inf.sto" in message and "'knee_angle_r'" in message and "time 0.01" in message
    assert "infinite" in message
    read_storage(path, nan_checked_columns=["ankle_angle_r"])  # an unused column may hold it
    with pytest.raises(StorageError, match="the time stamp is inf"):
        read_storage(_write(tmp_path, GOOD_V1.replace("0.02\t", "inf\t"), "t.sto"))


def test_duplicate_time(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("0.02\t", "0.01\t"), "dup.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "dup.sto" in message and "0.01" in message and "drop_duplicate_times" in message
    with pytest.warns(UserWarning, match="dup.sto.*different"):
        table = read_storage(path, drop_duplicate_times=True)
    np.testing.assert_array_equal(table.time_s, [0.0, 0.01])
    np.testing.assert_array_equal(table.column("knee_angle_r"), [1.5, 1.6])  # later one dropped


def test_decreasing_time(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("0.02\t", "0.005\t"), "back.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path, drop_duplicate_times=True)
    message = str(info.value)
    assert "back.sto" in message and "0.005" in message and "increase" in message


def test_header_count_mismatch_is_a_warning(tmp_path):
    path = _write(tmp_path, GOOD_V1.replace("nRows=3", "nRows=5"), "count.sto")
    with pytest.warns(UserWarning, match="count.sto.*nRows=5.*3 data rows"):
        table = read_storage(path)
    assert table.values.shape == (3, 2)


def test_whitespace_separated(tmp_path):
    text = GOOD_V1.replace("\t", "   ")
    table = read_storage(_write(tmp_path, text, "spaces.mot"))
    assert table.labels == ("knee_angle_r", "ankle_angle_r")
    assert table.column("ankle_angle_r")[2] == pytest.approx(-2.2)


# --- writing -------------------------------------------------------------------------------


def test_round_trip_dict(tmp_path):
    rng = np.random.default_rng(0)
    time_s = np.linspace(0.0, 1.0, 51)
    columns = {
        "soleus_r": rng.random(51),
        "/jointset/hip_r/hip_flexion_r/value": rng.normal(size=51) * 1e-7,
        "big": rng.normal(size=51) * 1e12,
    }
    path = tmp_path / "out.sto"
    write_storage(path, time_s, columns, name="results", extra_header={"solver": "test"})
    table = read_storage(path)
    assert table.name == "results"
    assert table.header["solver"] == "test"
    assert table.header["nColumns"] == "4"
    assert table.in_degrees is False
    np.testing.assert_array_equal(table.time_s, time_s)
    for label, values in columns.items():
        np.testing.assert_array_equal(table.column(label), values)
    assert table.column("hip_flexion_r") is not None
    assert not list(tmp_path.glob(".*tmp"))  # no temporary file left behind


def test_values_written_as_shortest_round_trip_reprs(tmp_path):
    """The text of every value is repr(float): shortest digits that read back exactly."""
    tricky = [0.1, 1 / 3, -0.0, 1e-5, 1.5e-7, 1e16, 2.5e300, 5e-324, 1.7976931348623157e308,
              123456789.123, 42.0, -7.25, 0.30000000000000004]
    time_s = np.arange(len(tricky), dtype=float) / 7
    path = write_storage(tmp_path / "t.sto", time_s, {"x": np.array(tricky)})
    rows = path.read_text().split("endheader\n")[1].splitlines()[1:]
    assert [row.split("\t") for row in rows] == [
        [repr(float(t)), repr(v)] for t, v in zip(time_s, tricky, strict=True)
    ]
    np.testing.assert_array_equal(read_storage(path).column("x"), tricky)


def test_shared_formatter_formats_each_distinct_column_once(tmp_path):
    """Files written with one formatter are the files written alone; a column equal bit for bit
    to one seen before reuses its texts, a column that differs (even 0.0 against -0.0) does
    not."""
    rng = np.random.default_rng(1)
    time_s = np.linspace(0.0, 1.0, 40)
    a, b = rng.random(40), rng.normal(size=40) * 1e3
    zeros, negative_zeros = np.zeros(40), np.full(40, -0.0)
    tables = {"one.sto": {"a": a, "b": b, "z": zeros}, "two.sto": {"b": b, "nz": negative_zeros}}
    formatter = ColumnFormatter()
    for name, columns in tables.items():
        write_storage(tmp_path / name, time_s, columns, formatter=formatter)
        write_storage(tmp_path / f"alone_{name}", time_s, columns)
        assert (tmp_path / name).read_bytes() == (tmp_path / f"alone_{name}").read_bytes()
    assert formatter.column(b.copy()) is formatter.column(b)
    assert formatter.column(time_s) is formatter.column(np.linspace(0.0, 1.0, 40))
    assert formatter.column(negative_zeros) is not formatter.column(zeros)
    assert formatter.column(negative_zeros)[0] == "-0.0"
    assert len(formatter._texts) == 5  # time, a, b, zeros, negative zeros


def test_round_trip_labels_values(tmp_path):
    time_s = np.array([0.0, 0.5, 1.0])
    values = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    path = write_storage(tmp_path / "lv.mot", time_s, (["a", "b"], values), in_degrees=True)
    table = read_storage(path)
    assert table.in_degrees is True
    assert table.labels == ("a", "b")
    np.testing.assert_array_equal(table.values, values)


def test_write_refuses_overwrite(tmp_path):
    path = tmp_path / "exists.sto"
    write_storage(path, [0.0, 1.0], {"a": [1.0, 2.0]})
    with pytest.raises(FileExistsError) as info:
        write_storage(path, [0.0, 1.0], {"a": [3.0, 4.0]})
    assert "exists.sto" in str(info.value) and "overwrite=True" in str(info.value)
    np.testing.assert_array_equal(read_storage(path).column("a"), [1.0, 2.0])
    write_storage(path, [0.0, 1.0], {"a": [3.0, 4.0]}, overwrite=True)
    np.testing.assert_array_equal(read_storage(path).column("a"), [3.0, 4.0])


def test_write_refuses_bad_data(tmp_path):
    with pytest.raises(StorageError) as info:
        write_storage(tmp_path / "bad.sto", [0.0, 1.0], {"a": [1.0, np.nan]})
    assert "bad.sto" in str(info.value) and "'a'" in str(info.value)
    with pytest.raises(StorageError, match="not strictly increasing"):
        write_storage(tmp_path / "bad2.sto", [0.0, 0.0], {"a": [1.0, 2.0]})
    with pytest.raises(StorageError, match="'b' has 1 values"):
        write_storage(tmp_path / "bad3.sto", [0.0, 1.0], {"a": [1.0, 2.0], "b": [1.0]})
    assert not list(tmp_path.iterdir())


def test_table_shape_checked():
    with pytest.raises(StorageError, match="shape"):
        StorageTable(None, "x", ("a",), np.zeros(3), np.zeros((3, 2)))


def test_a_blank_cell_is_named(tmp_path):
    """A spreadsheet's empty cell in a tab-separated row: the message said the row was short
    ('the file may be truncated'), not which cell was empty."""
    lines = GOOD_V1.splitlines()
    row = next(k for k, line in enumerate(lines) if line.startswith("0.01"))
    fields = lines[row].split("\t")
    fields[1] = ""
    lines[row] = "\t".join(fields)
    path = _write(tmp_path, "\n".join(lines) + "\n", "blank.sto")
    with pytest.raises(StorageError) as info:
        read_storage(path)
    message = str(info.value)
    assert "blank.sto" in message and "blank in column(s) 'knee_angle_r'" in message
    spaces = _write(tmp_path, GOOD_V1.replace("0.01\t1.6\t-2.1", "0.01 1.6"), "short.sto")
    with pytest.raises(StorageError) as info:  # a short row without tabs: nothing to name
        read_storage(spaces)
    assert "blank in column" not in str(info.value) and "truncated" in str(info.value)
