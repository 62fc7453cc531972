"""The analysis report's worst points: over the stable points of the envelope only, per joint,
with the point the figures show (the command-line analyze tests check whole reports)."""

import numpy as np

from ladrc_jax import analysis as an

SHAPE = (2, 3, 2)  # payload, theta2, joint


def _margins(stable):
    rng = np.random.default_rng(1)
    m = {f: rng.uniform(1.0, 10.0, SHAPE) for f in an.WORST_FIELDS}
    m["stable"] = np.asarray(stable, bool)
    m["radius"] = rng.uniform(0.5, 1.5, SHAPE)
    return m


def test_worst_values_come_from_stable_points_only_and_say_where():
    stable = np.ones(SHAPE, bool)
    stable[1, 2, 0] = False
    m = _margins(stable)
    m["phase_margin_deg"][1, 2, 0] = -50.0  # unstable: not the worst margin
    m["ms"][0, 1, 1] = 99.0
    w = an.masked_worst(m)
    pm = np.where(stable, m["phase_margin_deg"], np.inf).reshape(-1, 2).min(axis=0)
    np.testing.assert_array_equal(w["phase_margin_deg"][0], pm)
    assert w["ms"][0][1] == 99.0 and w["ms"][1][1].tolist() == [0, 1]
    down = np.where(stable, m["gain_margin_down_db"], -np.inf).reshape(-1, 2).max(axis=0)
    np.testing.assert_array_equal(w["gain_margin_down_db"][0], down)  # "max" field
    for f, (value, where) in w.items():
        for j in range(2):
            assert value[j] == m[f][where[j][0], where[j][1], j]
    assert an.figure_point(m, w, 1) == (0, 1)  # the largest Ms


def test_a_joint_with_no_stable_point_has_nan_worsts_and_shows_its_largest_radius():
    stable = np.ones(SHAPE, bool)
    stable[..., 1] = False
    m = _margins(stable)
    m["radius"][1, 0, 1] = 7.0
    w = an.masked_worst(m)
    assert all(np.isnan(w[f][0][1]) and np.isfinite(w[f][0][0]) for f in an.WORST_FIELDS)
    assert w["radius"][0][1] == 7.0
    assert an.figure_point(m, w, 1) == (1, 0)
