"""Analysis of sweep results, on results with known values: slopes, monotonicity and the
attribution of its failures, the stability agreement, the theorem checks and the summary."""

import numpy as np
import pytest
from helpers import synthetic_sweep

from tuning import sweep_analysis as sa

WO = np.geomspace(100.0, 500.0, 5)  # wo T <= 0.6 at dt = 1 ms: all in the regime
WC = np.array([10.0, 20.0, 40.0])


def test_loglog_slope_recovers_a_power_law_and_skips_what_has_no_logarithm():
    x = np.geomspace(1.0, 100.0, 7)
    y = 3.0 * x**-2.5
    assert sa.loglog_slope(x, y) == pytest.approx(-2.5, abs=1e-12)
    y[2], y[4] = np.nan, -1.0  # dropped, not fitted
    assert sa.loglog_slope(x, y) == pytest.approx(-2.5, abs=1e-12)
    assert np.isnan(sa.loglog_slope([1.0, 2.0], [1.0, 0.0]))  # one usable point


def test_increases_marks_growth_along_an_axis_and_not_inf_to_inf():
    v = np.array([[1.0, 2.0, 2.0, np.inf, np.inf], [5.0, 4.0, 4.0 * (1 + 1e-12), 6.0, 7.0]])
    assert sa.increases(v, 1).tolist() == [[True, False, False, False],
                                           [False, False, True, True]]
    assert sa.increases(v, 0).tolist() == [[True, True, True, False, False]]


def test_observer_slopes_along_the_middle_line_are_the_exponents_of_eq_38():
    r = synthetic_sweep({"wo": WO, "wc": WC})
    idx, label = sa.slice_at_middle(r, "wo")
    assert idx == (slice(None), 1) and label == "wc=20"
    s = sa.observer_slopes(r, "wo", idx)
    np.testing.assert_allclose(s["slopes"], [[-3, -2, -1]] * 2, atol=1e-9)
    assert s["fit_range"] == pytest.approx([100.0, 500.0])


def test_theorem1_check_counts_the_points_below_the_bound_in_the_regime():
    r = synthetic_sweep({"wo": WO, "wc": WC})
    c = sa.theorem1_check(r)
    assert c["n_points"] == 15 and c["all_below_fraction"] == 1.0
    np.testing.assert_allclose(c["max_ratio"], 0.5)
    r.data["obs_err_max"][0, 0, 1, 2] = 3 * r.data["sigma"][0, 0, 1, 2]  # one error above
    c = sa.theorem1_check(r)
    assert c["all_below_fraction"] == pytest.approx(14 / 15)
    assert c["below_fraction"][1, 2] == pytest.approx(14 / 15) and c["max_ratio"][1, 2] == 3.0
    # outside the regime: a torque limit, a mismatched b0, wo T > 0.6
    assert sa.theorem1_check(synthetic_sweep({"wo": WO}, {"u_max": [5.0, 5.0]}))[
        "n_points"] == 0
    assert sa.in_regime(synthetic_sweep({"wo": WO}, b0_eff=np.full((5, 2), 40.0))).sum() == 0
    assert sa.in_regime(synthetic_sweep({"wo": WO}, {"dt": 5e-3})).sum() == 1


def test_squeeze_drops_single_value_axes():
    r = synthetic_sweep({"wo": WO, "payload": [0.5], "wc": WC})
    s = sa.squeeze(r)
    assert s.dims == ("wo", "wc") and s.data["obs_err_max"].shape == (5, 3, 2, 3)
    assert sa.grid_axes(r) == ["wo", "wc"]
    assert sa.wo_axis_name(s.dims) == "wo" and sa.wc_axis_name(("wo_wc", "wc2")) == "wc2"


def test_summary_of_a_grid():
    big = np.geomspace(125.0, 2000.0, 5)  # wo >= 1000 diverged (rho >= 1): 2 of 5 rows
    s = sa.summarise(synthetic_sweep({"wo": big, "wc": WC}))
    assert s["dims"] == ["wo", "wc"] and s["diverged_fraction"] == pytest.approx(6 / 15)
    assert s["stability"]["predicted_unstable_fraction"] == pytest.approx(6 / 15)
    assert s["stability"]["linear_vs_diverged_all"] == 1.0
    np.testing.assert_allclose(s["observer_slopes"]["slopes"], [[-3, -2, -1]] * 2, atol=1e-9)
    # the error falls with wc and with wo wherever the run did not diverge
    assert s["monotonicity"]["wc"]["rms_error_monotone_fraction"] == 1.0
    # wo T reaches 2: the one departure from the theorems' assumptions, named
    assert [o.split(" (")[0] for o in s["outside_assumptions"]] == ["wo T up to 2"]


def _synthetic(rms, sat=None, wo=None, wc=None, eso="zoh"):
    """A line of len(rms) points with the given RMS errors, saturation and bandwidths,
    b0 = b and a linear loop that decays at 2e-2 per step."""
    two = (len(rms), 2)
    return synthetic_sweep(
        {"a": np.arange(len(rms))}, {"eso": eso}, rms_error_m=rms,
        sat_fraction=np.zeros(two) if sat is None else sat,
        wo_eff=np.full(two, 500.0) if wo is None else wo,
        wc_eff=np.full(two, 20.0) if wc is None else wc,
        b0_eff=np.ones(two), b_range=np.ones(two + (2,)), rho_linear=np.full(two, 0.98))


def test_attribute_causes():
    sat = np.zeros((4, 2))
    sat[2] = 0.1
    r = _synthetic([3.0, 2.0, 2.5, 1.0], sat=sat)
    a = sa.attribute(r, 0)
    assert a["fails"].tolist() == [False, True, False]
    assert a["cause"].tolist() == ["", "saturation", ""]
    slow = _synthetic([3.0, 4.0], wo=np.full((2, 2), 50.0), wc=np.full((2, 2), 20.0))
    assert sa.attribute(slow, 0)["counts"] == {"observer too slow": 1}
    assert sa.attribute(_synthetic([3.0, 4.0], eso="euler"), 0)["counts"] == {
        "Euler discretisation": 1}
    assert sa.attribute(_synthetic([3.0, 4.0]), 0)["counts"] == {"unexplained": 1}
    fast = _synthetic([3.0, 4.0], wo=np.full((2, 2), 1500.0), wc=np.full((2, 2), 20.0))
    assert sa.attribute(fast, 0)["counts"] == {"sampling (wo T > 1)": 1}
    edge = _synthetic([3.0, 4.0])
    edge.data["rho_linear"][:] = 0.9999  # decays at 1e-4 per step, designed 2e-2
    assert sa.attribute(edge, 0)["counts"] == {"near stability boundary": 1}


def test_boundary_agreement_excludes_adjacent_cells():
    pred = np.zeros((6, 6), bool)
    pred[:, 3:] = True
    div = pred.copy()
    div[:, 2] = True  # disagreement only next to the boundary
    div[0, 0] = True  # one genuine disagreement
    ba = sa.boundary_agreement(pred, div)
    assert ba["n_cells"] == 24 and ba["agreement"] == pytest.approx(23 / 24)
    assert ba["adjacent"][:, 2:4].all() and not ba["adjacent"][:, [0, 1, 4, 5]].any()
