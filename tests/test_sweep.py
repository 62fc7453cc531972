"""Tests of tuning.sweep: per-point statistics, theorem checks, sharding and its cache (axes,
analysis, files and figures have their own test modules)."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import SWEEP_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax import theory as th
from tuning import sweep as sw

# approach at the default 1 s: a faster approach makes the singular start violent
KW = dict(plan=SHORT, chunk_size=64, progress=False)


# ---------------------------------------------------------------- per-point statistics


@pytest.fixture(scope="module")
def two_points():
    res = sw.sweep({"wo": [150.0, 600.0], "wc": [20.0, 40.0]}, mode="list",
                   jacobian_samples=2, steady_start=0.5, **KW)
    return res


def test_statistics_match_simulate_and_theory(two_points):
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT)
    lad, _ = lj.paper_gains("simulation")
    d = two_points.data
    for p, (wo, wc) in enumerate([(150.0, 20.0), (600.0, 40.0)]):
        g = lad._replace(wo=np.array([wo, wo]), wc=np.array([wc, wc]))
        out = lj.simulate(arm, g, ref, lj.scenario("nominal", plan=SHORT))
        m = lj.tracking_metrics(out)
        for k in ("rms_error_m", "max_error_m", "rms_joint_rad", "rms_torque_Nm"):
            assert d[k][p] == pytest.approx(m[k], rel=1e-9)
        np.testing.assert_allclose(d["obs_err_max"][p], th.steady_observer_error(out, 0.5),
                                   rtol=1e-7)
        t_r = float(th.theorem1_restart(0.5, wo))
        np.testing.assert_allclose(d["delta"][p], th.disturbance_rate(out, t_r), rtol=1e-7)
        np.testing.assert_allclose(d["xi_sum0"][p], th.initial_error_sum(out), rtol=1e-7)
        np.testing.assert_allclose(d["xi_start"][p], th.observer_error_at(out, t_r), rtol=1e-7)
        np.testing.assert_allclose(d["e_start"][p][:, 0], th.tracking_error_at(out, 0.5)[:, 0],
                                   rtol=1e-7)
        np.testing.assert_allclose(d["delta_apriori"][p], th.reference_disturbance_rate(
            arm, g.b0, ref, lj.scenario("nominal", plan=SHORT), t_r), rtol=1e-12)
        t5 = 0.5 + float(th.theorem2_time(wc))
        np.testing.assert_allclose(d["track_err_T5"][p][:, 0],
                                   np.asarray(th.steady_tracking_error(out, t5))[:, 0],
                                   rtol=1e-7)
        np.testing.assert_allclose(d["track_err_max"][p][:, 0],
                                   np.asarray(th.steady_tracking_error(out, 0.5))[:, 0],
                                   rtol=1e-7)
        np.testing.assert_allclose(d["rho_linear"][p], th.stability_radius(g, arm, 1e-3),
                                   rtol=1e-8)
        np.testing.assert_allclose(d["sigma"][p], th.theorem1_bound(
            g.wo, d["delta"][p], d["xi_start"][p]), rtol=1e-12)
        np.testing.assert_allclose(d["lambda_steady"][p], th.tracking_bound(
            g.wc, d["sigma"][p], d["e_start"][p], 0.0), rtol=1e-12)
    assert np.all(d["rho_loop"] < 1) and not np.any(d["diverged"])


# ---------------------------------------------------------------- theorems in the regime


@pytest.fixture(scope="module")
def regime_grid():
    # regime: zoh observer, nominal scenario, b0 ~ b (default arm), float64, t >= T1, wo T <= 0.6
    return sw.sweep({"wo": np.geomspace(60, 600, 5), "wc": [8.0, 25.0]},
                    jacobian_samples=0, steady_start=0.5, **KW)


def test_theorem1_bound_holds_and_error_falls_with_wo(regime_grid):
    d = regime_grid.data
    assert not np.any(d["diverged"])
    chk = sw.theorem1_check(regime_grid)
    assert chk["all_below_fraction"] == 1.0
    err = d["obs_err_max"]  # (wo, wc, joint, i)
    assert np.all(np.diff(err, axis=0) < 0)
    # fitted slopes ordered like eq. (38)'s -3, -2, -1 (on this short, fast plan delta
    # itself varies with wo, so only the ordering and rough size are asserted)
    wo = regime_grid.coords["wo"]
    for j in range(2):
        s = [sw.loglog_slope(wo, err[:, 1, j, i]) for i in range(3)]
        assert s[0] < -2.5 and s[0] + 0.5 < s[1] < s[2] - 0.5 and -1.5 < s[2] < -0.4


@pytest.fixture(scope="module")
def grid32():
    # the issue-free regime (tuning.sweep.REGIME) on a 32 x 32 (wo, wc) grid, float64
    return sw.sweep({"wo": np.geomspace(50, 600, 32), "wc": np.geomspace(5, 200, 32)},
                    jacobian_samples=0, steady_start=0.5, plan=SHORT, chunk_size=256,
                    progress=False)


def test_theorems_hold_at_every_point_of_a_32x32_regime_grid(grid32, tmp_path):
    """Measured observer and tracking errors below the Theorem 1 and 2 bounds at all 1024
    points: Theorem 1 restarted at t_r = 0.5 s - T1 (corrected eq. 38, measured and a-priori
    delta), Theorem 2 restarted at 0.5 s (free response of e(0.5 s) plus the L1 bound), and
    eq. (55) as printed with e_s taken at 0.5 s, for t >= 0.5 s + T4."""
    d = grid32.data
    assert sw.in_regime(grid32).all()
    assert sw.in_regime(sw.load_npz(sw.save_npz(grid32, tmp_path / "g.npz"))).all()
    for err, bound in (("obs_err_max", "sigma"), ("obs_err_max", "sigma_apriori"),
                       ("track_err_max", "lambda_steady"), ("track_err_T5", "lambda_paper")):
        bad = np.argwhere(np.any(d[err] > d[bound], axis=(-2, -1)))
        assert bad.size == 0, f"{err} > {bound} at (wo, wc) indices {bad.tolist()[:5]}"
    for check in (sw.theorem1_check(grid32), sw.theorem2_check(grid32)):
        assert check["n_points"] == 1024 and check["all_below_fraction"] == 1.0
        assert np.all(np.asarray(check["max_ratio"]) <= 1.0)


def test_tracking_error_falls_with_wc_at_fixed_ratio():
    res = sw.sweep({"wc": [6.0, 12.0, 24.0, 48.0], "wo_wc": [10.0]}, jacobian_samples=0,
                   steady_start=0.5, **KW)
    e1 = res.data["track_err_max"][:, 0, :, 0]
    assert np.all(np.diff(e1, axis=0) < 0)
    assert np.all(e1 <= res.data["lambda_paper"][:, 0, :, 0])
    a = sw.attribute(res, 0, res.data["track_err_max"][..., 1, 0])
    assert a["monotone_fraction"] == 1.0 and a["counts"] == {}


def test_stability_prediction_matches_divergence_away_from_boundary():
    # default arm with b0 = 0.2 b: the boundary crosses the (wo, wc) plane for both ESOs;
    # three points deep in the stable region (small wc), three deep in the unstable one
    wo = np.array([100.0, 400.0, 250.0, 400.0, 100.0, 1500.0])
    wc = np.array([5.0, 10.0, 8.0, 150.0, 100.0, 8.0])
    want = np.array([False, False, False, True, True, True])
    for eso in ("zoh", "euler"):
        res = sw.sweep({"wo": wo, "wc": wc, "b0_ratio": np.full(6, 0.2)}, mode="list",
                       eso=eso, jacobian_samples=2, **KW)
        np.testing.assert_array_equal(res.data["rho_linear"].max(-1) >= 1, want)
        np.testing.assert_array_equal(res.data["diverged"] > 0.5, want)
        np.testing.assert_array_equal(res.data["rho_loop"] >= 1, want)


def test_grid_shape_and_points(regime_grid):
    assert regime_grid.dims == ("wo", "wc") and regime_grid.shape == (5, 2)
    pts = regime_grid.points()
    assert pts["wo"].shape == (10,) and pts["wc"][:2].tolist() == [8.0, 25.0]
    assert regime_grid.data["obs_err_max"].shape == (5, 2, 2, 3)


# ---------------------------------------------------------------- devices


def test_results_identical_on_one_and_two_devices():
    """Also covers chunking and padding: on one device the 6 points run as chunks of 4 and
    2 (+2 padding), on two devices as one chunk of 8 (+2 padding)."""
    code = textwrap.dedent("""
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np
        import ladrc_jax as lj
        from tuning import sweep as sw
        assert len(jax.devices()) == 2
        plan = lj.OctagonPlan(approach_time=1.0, segment_time=0.3, hold_time=0.0)
        kw = dict(plan=plan, chunk_size=4, jacobian_samples=2, progress=False)
        axes = {"wo": [80.0, 300.0, 900.0], "wc": [10.0, 40.0]}
        one = sw.sweep(axes, devices=jax.devices()[:1], **kw)
        two = sw.sweep(axes, **kw)
        assert two.attrs["n_devices"] == 2 and one.attrs["n_devices"] == 1
        for k in one.data:
            np.testing.assert_array_equal(one.data[k], two.data[k], err_msg=k)
        print("IDENTICAL")
    """)
    # added to the suite's XLA_FLAGS (tests/conftest.py: compile fast), not instead of them
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "IDENTICAL" in r.stdout


def test_repeated_sweep_reuses_its_compiled_functions(monkeypatch):
    """A second sweep with the same context (arm, gains, plan, scenario, options) and other
    grid values runs the programs built by the first; a changed context builds anew."""
    from tuning import cache

    builds, real = [], sw._point_fns
    monkeypatch.setattr(sw, "_point_fns", lambda *a: builds.append(a) or real(*a))
    cache.clear()  # whatever ran before, the first sweep here must build
    kw = dict(KW, jacobian_samples=0)
    first = sw.sweep({"wc": [10.0, 20.0]}, **kw)
    second = sw.sweep({"wc": [30.0, 40.0]}, **kw)
    assert len(builds) == 1
    assert not np.allclose(first.data["rms_error_m"], second.data["rms_error_m"])
    sw.sweep({"wc": [30.0, 40.0]}, **dict(kw, scenario="payload"))
    assert len(builds) == 2
