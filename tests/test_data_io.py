"""CSV loading: the schema, round trips, and one test per kind of bad input."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass, DataError, load_csv, read_scenes
from predictor.data.synthetic import entering_and_leaving, random_plaza, write_csv

HEADER = "frame_id,agent_id,pos_x,pos_y,label,timestamp\n"


def write(tmp_path, text, name="rec.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def good_rows():
    return [
        "0,1,0.0,0.0,ped,0.0",
        "1,1,0.5,0.0,ped,0.5",
        "2,1,1.0,0.0,ped,1.0",
        "0,2,5.0,5.0,car,0.0",
        "1,2,6.0,5.0,car,0.5",
    ]


def csv_text(rows, header=HEADER):
    return header + "\n".join(rows) + "\n"


def test_minimal_file_loads(tmp_path):
    rec = load_csv(write(tmp_path, csv_text(good_rows())))
    assert rec.num_frames == 3 and rec.num_agents == 2
    assert rec.dt == pytest.approx(0.5)
    assert list(rec.agent_ids) == [1, 2]
    assert list(rec.agent_class) == [AgentClass.PEDESTRIAN, AgentClass.VEHICLE]
    assert rec.present.tolist() == [[True, True], [True, True], [True, False]]
    # causal backward differences; the first frame of an agent is unknown: 0
    np.testing.assert_allclose(rec.velocities[:, 0], [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(rec.velocities[:2, 1], [[0.0, 0.0], [2.0, 0.0]])
    assert rec.velocity_known.tolist() == [[False, False], [True, True], [True, False]]
    assert (rec.positions[2, 1] == 0).all() and (rec.velocities[2, 1] == 0).all()  # absent: 0, not NaN


def test_columns_any_order_and_case(tmp_path):
    text = "Label,Timestamp,POS_Y,pos_x,agent_id,frame_id\nped,0.0,0,0,1,0\nped,0.5,0,1,1,1\n"
    rec = load_csv(write(tmp_path, text))
    np.testing.assert_allclose(rec.positions[:, 0], [[0, 0], [1, 0]])


def test_round_trip_with_gaps(tmp_path):
    rec = entering_and_leaving()
    p = tmp_path / "synthetic.csv"
    write_csv(rec, p)
    back = load_csv(p)
    np.testing.assert_array_equal(back.present, rec.present)
    np.testing.assert_allclose(back.positions, rec.positions)
    np.testing.assert_allclose(back.velocities, rec.velocities)
    np.testing.assert_array_equal(back.agent_class, rec.agent_class)


def test_velocity_columns_are_checked_but_never_used(tmp_path):
    # HBS-style columns: the first frame repeats the second's value, which reads the future
    text = "frame_id,agent_id,pos_x,pos_y,label,timestamp,vel_x,vel_y\n0,1,0,0,ped,0,9,8\n1,1,1,0,ped,0.5,7,6\n"
    rec = load_csv(write(tmp_path, text))
    np.testing.assert_allclose(rec.velocities[:, 0], [[0, 0], [2, 0]])


def test_gaps_are_kept_as_absence(tmp_path):
    rows = ["0,1,0,0,ped,0", "1,1,1,0,ped,0.5", "4,1,4,0,ped,2.0", "5,1,5,0,ped,2.5", "2,2,0,0,ped,1.0",
            "3,2,0,0,ped,1.5"]
    rec = load_csv(write(tmp_path, csv_text(rows)))
    assert rec.present[:, 0].tolist() == [True, True, False, False, True, True]
    # a new presence run starts unknown (0), neither a jump over the gap nor a copy of the next frame
    np.testing.assert_allclose(rec.velocities[4, 0], [0.0, 0.0])
    np.testing.assert_allclose(rec.velocities[5, 0], [2.0, 0.0])
    assert rec.velocity_known[:, 0].tolist() == [False, True, False, False, False, True]


def test_missing_frames_leave_empty_slots(tmp_path):
    rows = ["0,1,0,0,ped,0", "1,1,1,0,ped,0.5", "3,1,3,0,ped,1.5"]
    rec = load_csv(write(tmp_path, csv_text(rows)))
    assert rec.num_frames == 4 and rec.frame_ids.tolist() == [0, 1, -1, 3]
    assert rec.present[:, 0].tolist() == [True, True, False, True]


def test_several_scenes(tmp_path):
    text = ("frame_id,agent_id,pos_x,pos_y,label,timestamp,scene_id\n0,1,0,0,ped,0,a\n1,1,1,0,ped,0.5,a\n"
            "0,1,5,5,car,0,b\n1,1,6,5,car,0.5,b\n")
    p = write(tmp_path, text)
    scenes = read_scenes(p)
    assert [s.scene_id for s in scenes] == ["a", "b"]
    assert scenes[1].agent_class.tolist() == [AgentClass.VEHICLE]
    assert load_csv(p, scene_id="b").positions[0, 0].tolist() == [5, 5]
    with pytest.raises(DataError, match="2 scenes"):
        load_csv(p)
    with pytest.raises(DataError, match="no scene 'c'"):
        load_csv(p, scene_id="c")


def test_label_map_extends_defaults(tmp_path):
    rows = ["0,1,0,0,scooter,0", "1,1,1,0,scooter,0.5", "0,2,0,0,ped,0"]
    rec = load_csv(write(tmp_path, csv_text(rows)), label_map={"scooter": "cyclist"})
    assert rec.agent_class.tolist() == [AgentClass.CYCLIST, AgentClass.PEDESTRIAN]


def test_random_plaza_round_trip_without_velocity(tmp_path):
    rec = random_plaza(seed=3)
    p = tmp_path / "plaza.csv"
    write_csv(rec, p, with_velocity=False)
    back = load_csv(p)
    occupied = np.nonzero(rec.present.any(1))[0]  # frames where nobody is present are not in the file
    first, last = occupied[0], occupied[-1] + 1
    assert back.times[0] == pytest.approx(rec.times[first])
    np.testing.assert_allclose(back.velocities, rec.velocities[first:last], atol=1e-9)


# ------------------------------------------------------------------ bad input: one test per case
def expect_error(tmp_path, text, match, *, line=None, column=None):
    """Load ``text`` as a CSV and check the DataError names the file, the line and the column."""
    p = write(tmp_path, text)
    with pytest.raises(DataError, match=match) as e:
        load_csv(p)
    exc = e.value
    assert exc.path == str(p) and str(p) in str(exc)
    if line is not None:
        assert exc.line == line and f"line {line}" in str(exc)
    if column is not None:
        assert exc.column == column and f"'{column}'" in str(exc)


def with_row(index, row):
    rows = good_rows()
    rows[index] = row
    return csv_text(rows)


def test_error_missing_file(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_csv(tmp_path / "nope.csv")


def test_error_empty_file(tmp_path):
    expect_error(tmp_path, "", "empty")


def test_error_header_only(tmp_path):
    expect_error(tmp_path, HEADER, "no data rows")


def test_error_missing_column(tmp_path):
    text = "frame_id,agent_id,pos_x,label,timestamp\n0,1,0,ped,0\n"
    expect_error(tmp_path, text, "missing required column 'pos_y'", line=1)


def test_error_misspelled_column(tmp_path):
    text = "frame_id,agent_id,pos_x,pos_yy,label,timestamp\n0,1,0,0,ped,0\n"
    expect_error(tmp_path, text, "found 'pos_yy': misspelled", line=1)


def test_error_non_numeric_position(tmp_path):
    expect_error(tmp_path, with_row(2, "2,1,abc,0.0,ped,1.0"), "expected a number, found 'abc'", line=4, column="pos_x")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN"])
def test_error_non_finite_position(tmp_path, bad):
    expect_error(tmp_path, with_row(1, f"1,1,0.5,{bad},ped,0.5"), "finite", line=3, column="pos_y")


def test_error_non_numeric_time(tmp_path):
    expect_error(tmp_path, with_row(0, "0,1,0.0,0.0,ped,noon"), "expected a number", line=2, column="timestamp")


def test_error_nan_time(tmp_path):
    expect_error(tmp_path, with_row(4, "1,2,6.0,5.0,car,nan"), "finite", line=6, column="timestamp")


def test_error_non_integer_frame(tmp_path):
    expect_error(tmp_path, with_row(1, "1.5,1,0.5,0.0,ped,0.5"), "integer", line=3, column="frame_id")


def test_error_duplicate_row(tmp_path):
    text = csv_text(good_rows() + ["1,1,0.6,0.0,ped,0.5"])
    expect_error(tmp_path, text, r"duplicate row for frame 1, agent 1 \(first at line 3\)", line=7)


def test_error_agent_with_two_labels(tmp_path):
    text = with_row(2, "2,1,1.0,0.0,car,1.0")
    expect_error(tmp_path, text, "agent 1 has two labels, 'ped' and 'car'", line=4, column="label")


def test_error_unknown_label(tmp_path):
    expect_error(tmp_path, with_row(3, "0,2,5.0,5.0,tram,0.0"), "unknown label 'tram'.*label_map", line=5,
                 column="label")


def test_error_non_uniform_timestamps(tmp_path):
    text = csv_text(["0,1,0,0,ped,0.0", "1,1,1,0,ped,0.5", "2,1,2,0,ped,1.2"])
    expect_error(tmp_path, text, r"timestamp 1.2 at frame 2 is .* off the uniform grid", line=4, column="timestamp")


def test_error_one_late_frame_is_named(tmp_path):
    rows = [f"{k},1,{k},0,ped,{0.5 * k + (0.02 if k == 7 else 0.0)}" for k in range(12)]  # 4 % of a frame late
    expect_error(tmp_path, csv_text(rows),
                 r"timestamp 3.52 at frame 7 is 4% of a frame off the uniform grid.*at most 1%", line=9)


def test_near_uniform_timestamps_are_accepted_with_a_fitted_dt(tmp_path):
    rng = np.random.default_rng(0)
    k = np.arange(40)
    t = 10.0 + 0.5004 * k + rng.uniform(-0.002, 0.002, k.size)  # a 1.998 Hz clock with 4 ms of jitter
    rows = [f"{i},1,{0.6 * i},0,ped,{float(ti)!r}" for i, ti in zip(k, t, strict=True)]
    # frames in between missing
    rows += [f"{i},2,0,{0.3 * i},ped,{float(ti)!r}" for i, ti in zip(k[::3], t[::3], strict=True)]
    rec = load_csv(write(tmp_path, csv_text(rows)))
    slope, intercept = np.polyfit(k, t, 1)  # least squares, as documented
    assert rec.dt == pytest.approx(slope, rel=1e-9) and rec.times[0] == pytest.approx(intercept, abs=1e-9)
    assert abs(rec.dt - 0.5004) < 2e-4 and rec.num_frames == 40
    np.testing.assert_allclose(np.diff(rec.times), rec.dt)
    assert rec.present[:, 1].tolist() == [i % 3 == 0 for i in k]
    np.testing.assert_allclose(rec.velocities[1:, 0, 0], 0.6 / rec.dt)


def test_exact_grid_keeps_exact_dt(tmp_path):
    rows = [f"{k},1,{k},0,ped,{0.5 * k}" for k in range(400) if k % 7 != 3]  # some frames missing
    rec = load_csv(write(tmp_path, csv_text(rows)))
    assert rec.dt == 0.5 and rec.num_frames == 400 and rec.times[-1] == 199.5


def test_error_negative_dt(tmp_path):
    text = csv_text(["0,1,0,0,ped,1.0", "1,1,1,0,ped,0.5"])
    expect_error(tmp_path, text, "dt must be positive", line=3, column="timestamp")


def test_error_zero_dt(tmp_path):
    text = csv_text(["0,1,0,0,ped,0.5", "1,1,1,0,ped,0.5"])
    expect_error(tmp_path, text, "dt must be positive", line=3, column="timestamp")


def test_error_frame_with_two_timestamps(tmp_path):
    text = csv_text(["0,1,0,0,ped,0.0", "0,2,1,0,ped,0.5", "1,1,1,0,ped,0.5"])
    expect_error(tmp_path, text, "frame 0 has two timestamps", line=3, column="timestamp")


def test_error_wrong_field_count(tmp_path):
    expect_error(tmp_path, with_row(0, "0,1,0.0,0.0,ped"), "expected 6 fields, found 5", line=2)


def test_error_velocity_half_given(tmp_path):
    text = "frame_id,agent_id,pos_x,pos_y,label,timestamp,vel_x\n0,1,0,0,ped,0,1\n"
    expect_error(tmp_path, text, "'vel_x' is given without 'vel_y'", line=1)


def test_error_bad_velocity(tmp_path):
    text = "frame_id,agent_id,pos_x,pos_y,label,timestamp,vel_x,vel_y\n0,1,0,0,ped,0,1,x\n"
    expect_error(tmp_path, text, "expected a number, found 'x'", line=2, column="vel_y")
