"""CLIK and the singular-start escape (``ladrc_jax.clik``) against the analytic inverse
kinematics, finite differences of the reference and the paper's escape rates."""

import numpy as np
import pytest
from helpers import SHORT_PLAN, TINY_PLAN, octagon_at_rest, octagon_moving_start

import ladrc_jax as lj

ARM = lj.ArmParams()


def test_clik_agrees_with_analytic_inverse_kinematics():
    ref = octagon_at_rest()
    after = np.asarray(ref.t) >= 0.5  # the escape from the singular start is over by then
    q_ik = lj.inverse_kinematics(ARM, ref.x, elbow=1)
    assert np.max(np.abs(np.asarray(q_ik - ref.q)[after])) < 1e-6
    # and the tip of the joint reference is the Cartesian plan (eq. 15 pulls it there)
    err = np.abs(np.asarray(lj.forward_kinematics(ARM, ref.q) - ref.x))
    assert err[after].max() < 1e-7


def test_singular_start_escape():
    """The escape starts at the paper's rate (theta2_dot = c2, theta1_dot from the x row at A)
    and stays on the theta2 > 0 branch that c2 > 0 picks."""
    ref = octagon_moving_start()
    q, qd = np.asarray(ref.q), np.asarray(ref.qd)
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(qd[0], [-ARM.l2 / (ARM.l1 + ARM.l2), 1.0], rtol=1e-12)
    assert np.all(q[1:, 1] > 0)


def test_reference_acceleration_has_no_jump():
    """Default plan: max |qdd_r(k+1) - qdd_r(k)| < 1 rad/s^2 per 1 ms step; the paper's
    escape as printed jumps by 40.6 rad/s^2 where theta2 leaves |theta2| <= 0.05."""
    ref = octagon_at_rest()
    assert np.abs(np.diff(np.asarray(ref.qdd), axis=0)).max() < 1.0
    paper = lj.octagon_reference(ARM, dt=1e-3, escape="paper", plan=lj.OctagonPlan(start_ramp=0.0))
    jump = np.abs(np.diff(np.asarray(paper.qdd), axis=0))
    assert 40.0 < jump.max() < 41.5
    k = int(np.argmax(jump.max(axis=1)))
    assert abs(paper.q[k, 1]) <= 0.05 < abs(paper.q[k + 1, 1])


def test_blend_keeps_the_y_row_and_hands_over_to_clik():
    """The reference tip leaves the path by at most 0.05 mm during the escape and follows it
    after the blend (0.15 s) as CLIK does; escape and paper agree at A."""
    ref = octagon_moving_start()
    err = np.linalg.norm(np.asarray(lj.forward_kinematics(ARM, ref.q) - ref.x), axis=1)
    assert err.max() < 5e-5
    assert err[150:].max() < 1e-7
    q_ik = np.asarray(lj.inverse_kinematics(ARM, ref.x, elbow=1))
    assert np.abs(q_ik - np.asarray(ref.q))[150:].max() < 1e-7


def test_joint_references_are_derivatives_of_each_other():
    """Finite differences of q and qd against qd and qdd, the escape included."""
    ref = octagon_at_rest()
    dt = 1e-3
    q, qd, qdd = (np.asarray(a) for a in (ref.q, ref.qd, ref.qdd))
    np.testing.assert_allclose(np.gradient(q, dt, axis=0)[1:-1], qd[1:-1], atol=2e-4)
    np.testing.assert_allclose(np.gradient(qd, dt, axis=0)[1:-1], qdd[1:-1], atol=5e-2)


def test_singular_band_is_modulo_two_pi():
    """A start at theta2 = 2 pi is as singular as theta2 = 0: same escape, 2 pi higher."""
    P, V, A = lj.planner.path_tables(
        lambda t: lj.trajectories._circle_path(
            t, _approach(), 0.3, 1.0, np.array([0.0, -0.3]), 0.1, -np.pi / 2, np.pi
        ),
        800,
        1e-3,
    )
    for esc in ("blend", "paper"):
        r0 = lj.clik_reference(ARM, 1e-3, P, V, A, q0=np.zeros(2), escape=esc)
        r2 = lj.clik_reference(ARM, 1e-3, P, V, A, q0=np.array([0.0, 2 * np.pi]), escape=esc)
        np.testing.assert_allclose(r2.q[:, 1] - 2 * np.pi, r0.q[:, 1], atol=1e-9)
        np.testing.assert_allclose(r2.qdd, r0.qdd, atol=1e-6)


def _approach():
    coef = np.stack(
        [lj.quintic_coefficients(0.0, 0.3, a, b) for a, b in ((0.0, 0.0), (-0.5, -0.4))], -1
    )
    return coef[None], np.zeros(1), np.array([0.3])


@pytest.mark.parametrize(
    "kw,pattern",
    [
        ({"dt": 0.0}, "dt=0.0"),
        ({"dt": -1e-3}, "dt="),
        ({"alpha": -1.0}, "alpha="),
        ({"c2": 0.0}, "c2=0"),
        ({"escape": "jump"}, "escape='jump'"),
        ({"blend_time": 0.001}, "blend_time=0.001"),
    ],
)
def test_bad_clik_arguments(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.octagon_reference(ARM, **kw)


@pytest.mark.parametrize("c2", [np.nan, np.inf])
def test_non_finite_escape_rate_is_refused(c2):
    with pytest.raises(lj.InputError, match="c2="):
        lj.octagon_reference(ARM, c2=c2)


def test_ramped_escape_starts_at_rest():
    """ramp_time > 0: the reference leaves A from rest, its derivatives stay consistent and
    it joins the inverse kinematics after the blend."""
    dt = 2e-4  # the short plan leaves A fast: a fine step keeps the difference error small
    r = lj.octagon_reference(
        ARM, dt=dt, plan=SHORT_PLAN._replace(start_ramp=0.0), ramp_time=0.05, blend_time=0.15
    )
    q, qd, qdd = (np.asarray(a) for a in (r.q, r.qd, r.qdd))
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.gradient(q, dt, axis=0)[1:-1], qd[1:-1], atol=1e-4)
    # (the path's jerk steps at the end of the 0.3 s approach leg: 0.054 of difference error)
    np.testing.assert_allclose(np.gradient(qd, dt, axis=0)[1:-1], qdd[1:-1], atol=0.1)
    err = np.linalg.norm(np.asarray(lj.forward_kinematics(ARM, r.q) - r.x), axis=1)
    assert err[750:].max() < 1e-7


@pytest.mark.parametrize("start_ramp", [0.0, 0.2])
def test_references_of_nearby_lengths_share_one_program_and_keep_their_samples(
    start_ramp, monkeypatch, no_value_cache
):
    """Two plan lengths in one power-of-two bucket compile the path tables and
    ``_reference`` once each, and each reference is bit for bit the one of a run of exactly
    its own length (the steps past n are dropped; every step depends only on the ones
    before)."""
    plans = [TINY_PLAN._replace(start_ramp=start_ramp, hold_time=h) for h in (0.0, 0.02)]
    programs = (lj.clik._reference, lj.planner._octagon_tables)
    before = [f._cache_size() for f in programs]
    padded = [lj.octagon_reference(ARM, dt=1e-3, plan=p) for p in plans]
    assert all(f._cache_size() - b <= 1 for f, b in zip(programs, before, strict=True))
    n = [r.t.shape[0] for r in padded]
    assert n[0] < n[1] and lj.clik._padded_length(n[0], 0) == lj.clik._padded_length(n[1], 0)
    monkeypatch.setattr(lj.clik, "_padded_length", lambda n, kb: n)
    monkeypatch.setattr(lj.planner, "padded_steps", lambda n: n)
    for p, got in zip(plans, padded, strict=True):
        want = lj.octagon_reference(ARM, dt=1e-3, plan=p)
        assert got.t.shape == want.t.shape
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_blend_to_the_last_sample_is_not_padded():
    """A blend reaching the reference's last sample ends it there (no CLIK after): run at
    its own length."""
    assert lj.clik._padded_length(100, 99) == 100
    assert lj.clik._padded_length(100, 98) == 128
    assert lj.clik._padded_length(100, 0) == 128
    assert lj.clik._padded_length(10, 0) == 64
