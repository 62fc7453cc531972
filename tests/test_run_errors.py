"""Tests of ladrc_jax.run_errors: the errors and disturbance measured on a run, against the
law and the inverse dynamics written out in NumPy and the planner's velocities."""

import numpy as np
from helpers import nominal_run

import ladrc_jax as lj
from ladrc_jax import run_errors as rerr


def test_reference_disturbance_is_the_rollouts_disturbance_when_tracking():
    """f* from the reference and the model agrees with the rollout's f_true up to the small
    tracking errors (Table 1 gains on the default arm), and with f = qdd - b0 u computed by
    NumPy from the reference and the inverse dynamics."""
    arm, ref, lad, out = nominal_run()
    f_star = np.asarray(rerr.reference_disturbance(arm, lad.b0, ref))
    k = 500
    q, qd, qdd = (np.asarray(x[k]) for x in (ref.q, ref.qd, ref.qdd))
    u = np.asarray(lj.mass_matrix(arm, q)) @ qdd + np.asarray(lj.bias_forces(arm, q, qd))
    np.testing.assert_allclose(f_star[k], qdd - np.asarray(lad.b0) * u, rtol=1e-12)
    late = np.asarray(ref.t) >= 0.5  # after the start transient of this fast plan
    scale = np.abs(np.asarray(out.f_true)[late]).max(axis=0)
    assert np.all(np.abs(f_star - np.asarray(out.f_true))[late].max(axis=0) < 0.05 * scale)


def test_observer_errors_are_measured_against_the_estimate_the_law_used():
    """z = truth - xi tilde, with the truth (q, qd, f_true) of each step, is the estimate that
    law (23) turned into that step's torque: written out in NumPy from the planned reference,
    it reproduces the rollout's u at every step (a shifted or sign-flipped xi would not)."""
    _, ref, lad, out = nominal_run()
    xi = np.asarray(rerr.observer_errors(out))
    assert xi.shape == (len(out.t), 2, 3)
    z = np.stack([np.asarray(out.q), np.asarray(out.qd), np.asarray(out.f_true)], -1) - xi
    wc, b0 = np.asarray(lad.wc), np.asarray(lad.b0)
    q_r, qd_r, qdd_r = (np.asarray(x) for x in (ref.q, ref.qd, ref.qdd))
    u = (qdd_r + wc**2 * (q_r - z[..., 0]) + 2 * wc * (qd_r - z[..., 1]) - z[..., 2]) / b0
    np.testing.assert_allclose(u, np.asarray(out.u), rtol=1e-9, atol=1e-9)
    # the observer converges: after the start transient z3 is within 10 % of f
    late = np.asarray(out.t) >= 0.5
    f = np.abs(np.asarray(out.f_true)[late]).max(axis=0)
    assert np.all(np.abs(xi[late, :, 2]).max(axis=0) < 0.1 * f)


def test_tracking_errors_match_the_planned_velocity():
    """The velocity error recovered from q_ref by central differences agrees with the
    planner's analytic qd_r to 0.1 % of the velocity scale (O(dt^2) where the plan is smooth,
    larger at the corners, where its jerk jumps); the angle error is exactly q_ref - q."""
    _, ref, _, out = nominal_run()
    e = np.asarray(rerr.tracking_errors(out))
    np.testing.assert_array_equal(e[..., 0], np.asarray(out.q_ref - out.q))
    want = np.asarray(ref.qd) - np.asarray(out.qd)
    inner = slice(1, -1)  # np.gradient is one-sided (first order) at the two ends
    scale = np.abs(np.asarray(ref.qd)).max()
    assert np.abs(e[inner, :, 1] - want[inner]).max() < 1e-3 * scale
    k = np.asarray(out.t).searchsorted(1.0)
    at = np.asarray(rerr.tracking_error_at(out, 1.0))
    np.testing.assert_array_equal(at, np.abs(e[k]))
