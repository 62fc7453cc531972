"""Sweep axes: parsing, the checks on names, values and combinations, the table of points and
how one point's values set the gains and the scenario."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import theory as th
from tuning.sweep_axes import Axis, apply_point, as_axes, parse_axis, points_table


def test_parse_axis_spacing_and_lists():
    a = parse_axis("wo=50:1500:5")
    np.testing.assert_allclose(a.values, np.geomspace(50, 1500, 5))
    assert parse_axis("payload=0:1.5:4").values.tolist() == [0.0, 0.5, 1.0, 1.5]
    np.testing.assert_allclose(parse_axis("wo=lin:100:300:3").values, [100, 200, 300])
    assert parse_axis("dt=0.0005,0.001").values.tolist() == [0.0005, 0.001]


@pytest.mark.parametrize("spec, match", [("w=1:2:3", "name"), ("wo=1:2:x", "N="),
                                         ("wo=-1:2:3", "log"), ("wo", "NAME="),
                                         ("wc=0,1", "range"), ("dt=0.1", "range"),
                                         ("wo=a,b", "numbers"), ("payload=-1,0", "range"),
                                         ("u_max=1,nan", "not NaN"),
                                         ("wc=1:inf:3", "finite numbers")])
def test_parse_axis_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_axis(spec)


def test_a_range_whose_points_overflow_is_refused_without_a_numpy_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(lj.InputError, match=r"u_max=\[nan, inf, 1e\+308\]"):
            parse_axis("u_max=-1e308:1e308:3")
    assert parse_axis("u_max=5,inf").values.tolist() == [5.0, np.inf]  # no limit: allowed


def test_axis_conflicts():
    with pytest.raises(ValueError, match="together"):
        as_axes({"wo": [100.0], "wo1": [100.0]})
    with pytest.raises(ValueError, match="wo_wc and wo"):
        as_axes(["wo_wc=2,4", "wo=100"])
    with pytest.raises(ValueError, match="once"):
        as_axes([("wc", [1.0]), ("wc", [2.0])])
    with pytest.raises(ValueError, match="one length"):
        points_table(as_axes({"wo": [100.0, 200.0], "wc": [10.0]}), "list")


def test_grid_is_the_cartesian_product_in_the_given_order_and_list_zips():
    axes = as_axes({"wo": [100.0, 200.0, 300.0], "wc": [5.0, 7.0]})
    table, dims, coords, shape = points_table(axes, "grid")
    assert dims == ("wo", "wc") and shape == (3, 2) and table.shape == (6, 2)
    # row-major over (wo, wc): wc varies fastest
    assert table[:2].tolist() == [[100.0, 5.0], [100.0, 7.0]] and table[-1].tolist() == [300, 7]
    assert coords["wc"].tolist() == [5.0, 7.0]
    table, dims, _, shape = points_table([Axis("wo", np.array([1.0, 2.0])),
                                          Axis("wc", np.array([3.0, 4.0]))], "list")
    assert dims == ("point",) and shape == (2,) and table.tolist() == [[1, 3], [2, 4]]
    with pytest.raises(ValueError, match="mode='cube'"):
        points_table(axes, "cube")


def test_apply_point_tied_per_joint_and_ratios():
    lad, _ = lj.paper_gains("simulation")
    arm, s = lj.ArmParams(), lj.scenario("nominal")
    g, s2 = apply_point(arm, lad, s, {"wc1": jnp.asarray(7.0), "wo_wc": jnp.asarray(4.0),
                                     "payload": jnp.asarray(0.5),
                                     "b0_ratio2": jnp.asarray(2.0)})
    assert np.asarray(g.wc).tolist() == [7.0, 30.0]
    np.testing.assert_allclose(g.wo, [28.0, 120.0])
    b = th.true_input_gains(lj.plant_arm(arm, s2), (np.pi / 2,))[0]
    np.testing.assert_allclose(g.b0, [20.0, 2 * float(b[1])])
    assert float(s2.payload) == 0.5
    tied, s3 = apply_point(arm, lad, s, {"wo": jnp.asarray(90.0), "noise2": jnp.asarray(1e-4)})
    assert np.asarray(tied.wo).tolist() == [90.0, 90.0]
    np.testing.assert_allclose(s3.noise_std, [float(np.asarray(s.noise_std)[0]), 1e-4])
