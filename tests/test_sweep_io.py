"""Sweep result files: the npz round trip is exact, the CSV names every column, writing is
atomic, and the field table describes every field."""

import os

import numpy as np
import pytest
from helpers import synthetic_sweep

from tuning import sweep_io as sio


def test_every_field_has_a_shape_and_a_description():
    assert set(sio.FIELD_DOCS) == set(sio.FIELDS)
    assert sio.field_shape("obs_err_max") == (2, 3) and sio.field_shape("rms_error_m") == ()
    assert sio.field_shape("b_range") == (2, 2)


def test_npz_round_trip_is_exact_and_csv_names_every_column(tmp_path):
    r = synthetic_sweep({"wo": [200.0, 1200.0], "wc": [10.0, 20.0, 40.0]})  # infs included
    p = sio.save_npz(r, tmp_path / "r.npz")
    back = sio.load_npz(p)
    assert back.dims == ("wo", "wc") and back.shape == (2, 3) and back.attrs == r.attrs
    assert back.extra_dims == {k: tuple(v) for k, v in r.extra_dims.items()}
    for k, v in r.data.items():
        np.testing.assert_array_equal(back.data[k], v)
    sio.save_csv(r, tmp_path / "r.csv")
    lines = (tmp_path / "r.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert len(lines) == 7 and head[:2] == ["wo", "wc"]
    assert len(head) == 2 + sum(int(np.prod(sio.field_shape(k))) for k in sio.FIELDS)
    row = dict(zip(head, lines[5].split(","), strict=True))  # point (1, 1), row-major
    assert (float(row["wo"]), float(row["wc"])) == (1200.0, 20.0)
    assert float(row["sigma_j2_i3"]) == pytest.approx(r.data["sigma"][1, 1, 1, 2], rel=1e-15)
    assert row["rms_error_m"] == "inf" and row["b_range_j2_minmax1"] == "60.0"
    assert sorted(os.listdir(tmp_path)) == ["r.csv", "r.npz"]  # no temporary files left


def test_points_are_row_major_over_a_grid_and_the_coordinates_of_a_list():
    r = synthetic_sweep({"wo": [1.0, 2.0], "wc": [3.0, 4.0, 5.0]})
    pts = r.points()
    assert pts["wo"].tolist() == [1, 1, 1, 2, 2, 2] and pts["wc"].tolist() == [3, 4, 5] * 2
    listed = sio.SweepResult(("point",), {"wo": np.array([7.0, 8.0])},
                             {"rms_error_m": np.zeros(2)}, {})
    assert listed.shape == (2,) and listed.points()["wo"].tolist() == [7.0, 8.0]
