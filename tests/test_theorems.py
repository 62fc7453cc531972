"""Tests of ladrc_jax.theorems: the bounds of Theorems 1 and 2 against the error dynamics
solved by scipy and against rollouts, and the times T1, T4 they hold from."""

import numpy as np
import pytest
from helpers import SHORT_PLAN as SHORT
from helpers import SWEEP_PLAN, nominal_run

import ladrc_jax as lj
from ladrc_jax import run_errors as rerr
from ladrc_jax import theorems as thm


def _leso_A(alpha):
    a1, a2, a3 = alpha
    return np.array([[-a1, 1.0, 0.0], [-a2, 0.0, 1.0], [-a3, 0.0, 0.0]])


@pytest.mark.parametrize("alpha", [(3.0, 3.0, 1.0), (2.0, 2.0, 0.5)])
@pytest.mark.parametrize("wo", [50.0, 500.0, 1500.0])
def test_theorem1_time_is_where_eq31_starts_to_hold(alpha, wo):
    """T1: from it on every |[e^(wo A t)]_ij| <= wo^-3 (scipy expm); just before, not."""
    from scipy.linalg import expm

    t1 = float(thm.theorem1_time(wo, alpha))
    A = _leso_A(alpha)
    after = [np.abs(expm(wo * A * t)).max() for t in t1 + np.linspace(0, 40 / wo, 400)]
    assert max(after) <= wo**-3.0
    assert np.abs(expm(wo * A * (t1 - 0.02 / wo))).max() > wo**-3.0


@pytest.mark.parametrize("wc", [5.0, 30.0, 200.0])
def test_theorem2_time_is_where_eq49_starts_to_hold(wc):
    from scipy.linalg import expm

    t4 = float(thm.theorem2_time(wc))
    Ae = np.array([[0.0, 1.0], [-(wc**2), -2 * wc]])
    after = [np.abs(expm(Ae * t)).max() for t in t4 + np.linspace(0, 40 / wc, 400)]
    assert max(after) <= wc**-3.0
    assert np.abs(expm(Ae * (t4 - 0.01 / wc))).max() > wc**-3.0


def test_printed_eq38_fails_where_the_corrected_form_holds():
    """Error dynamics (25) with h = 0 from xi tilde(0) = (1e-3, 0, 0) (a sensor-sized z1
    error): for t >= T1 |xi tilde_3| exceeds the printed xi_sum(0)/wo^3 by orders of
    magnitude and stays below the proof's term (docs/model.md, "Theorem 1")."""
    from scipy.linalg import expm

    wo, xi0 = 100.0, np.array([1e-3, 0.0, 0.0])
    D = np.diag([1.0, wo, wo**2])  # xi tilde = D eps, eps(t) = e^(wo A t) eps(0)
    t1 = float(thm.theorem1_time(wo))
    A = _leso_A((3.0, 3.0, 1.0))
    xi = np.array(
        [D @ expm(wo * A * t) @ np.linalg.solve(D, xi0) for t in t1 + np.linspace(0, 20 / wo, 200)]
    )
    peak = np.abs(xi).max(axis=0)
    printed = np.asarray(thm.theorem1_bound(wo, 0.0, xi0, scaling="printed"))
    corrected = np.asarray(thm.theorem1_bound(wo, 0.0, xi0))
    assert peak[2] > 1e3 * printed[2] and peak[1] > 10 * printed[1]
    assert np.all(peak <= corrected)


def test_printed_lambda2_fails_for_an_admissible_observer_error():
    """Eq. (44) driven by |xi tilde_1| <= sigma_1 switching sign where the e2 impulse response
    (1 - wc s) e^(-wc s) does (scipy ODE solve): |e2(t)| far exceeds the printed
    lambda_2 = gamma / wc^3 and stays below ``tracking_bound``'s 2 gamma' / (e wc)."""
    from scipy.integrate import solve_ivp

    wc, sigma1, t_end = 30.0, 1e-4, 1.0
    sigma = np.array([sigma1, 0.0, 0.0])

    def rhs(t, e):
        xi1 = sigma1 * np.sign(1 - wc * (t_end - t))  # g = -k1 xi1
        return [e[1], -(wc**2) * (e[0] + xi1) - 2 * wc * e[1]]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], max_step=1e-4, rtol=1e-10, atol=1e-14)
    e2 = abs(sol.y[1, -1])
    printed = float(thm.theorem2_bound(wc, sigma)[1])
    implied = float(thm.tracking_bound(wc, sigma)[1])
    assert e2 > 100 * printed
    assert 0.95 * implied < e2 <= implied


@pytest.mark.slow  # ~30 s; test_printed_lambda2_fails_for_an_admissible_observer_error covers it
def test_printed_lambda2_fails_in_a_rollout():
    """Payload scenario, wc = 150 > wo = 30 (k1 sigma_1 dominates gamma'): for t >= t0 + T4
    |e2| exceeds eq. (55)'s printed lambda_2 while the observer errors stay below sigma and
    both errors below the restarted bound (docs/model.md, "Theorem 2")."""
    plan = SWEEP_PLAN
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=plan)
    lad, _ = lj.paper_gains("simulation")
    g = lad._replace(wc=np.array([150.0, 150.0]), wo=np.array([30.0, 30.0]))
    out = lj.simulate(arm, g, ref, lj.scenario("payload", plan=plan))
    t0 = 1.0
    t_r = thm.theorem1_restart(t0, g.wo)
    sig = thm.theorem1_bound(
        g.wo, rerr.disturbance_rate(out, float(t_r[0])), rerr.observer_error_at(out, t_r)
    )
    e_t0 = rerr.tracking_error_at(out, t0)
    assert np.all(np.asarray(rerr.steady_observer_error(out, t0)) <= np.asarray(sig))
    t5 = t0 + float(thm.theorem2_time(150.0))
    e5 = np.asarray(rerr.steady_tracking_error(out, t5))
    printed = np.asarray(thm.theorem2_bound(g.wc, sig, np.sum(e_t0, axis=-1)))
    assert np.all(e5[:, 1] > 1.2 * printed[:, 1]) and np.all(e5[:, 0] <= printed[:, 0])
    e = np.asarray(rerr.steady_tracking_error(out, t0))
    assert np.all(e <= np.asarray(thm.tracking_bound(g.wc, sig, e_t0, 0.0)))


def _restarted_bounds(out, lad, t_ss, arm, ref):
    """Theorem 1 restarted at t_r = t_ss - T1 and Theorem 2 restarted at t_ss."""
    t_r = thm.theorem1_restart(t_ss, lad.wo)
    delta = rerr.disturbance_rate(out, float(t_r[0]))
    sig = thm.theorem1_bound(lad.wo, delta, rerr.observer_error_at(out, t_r))
    sig_ref = thm.theorem1_bound(
        lad.wo,
        rerr.reference_disturbance_rate(arm, lad.b0, ref, lj.scenario("nominal", plan=SHORT), t_r),
        rerr.observer_error_at(out, t_r),
    )
    lam = thm.tracking_bound(lad.wc, sig, rerr.tracking_error_at(out, t_ss), 0.0)
    return delta, np.asarray(sig), np.asarray(sig_ref), np.asarray(lam)


def test_theorem1_holds_on_nominal_rollout():
    arm, ref, lad, out = nominal_run()
    # t_r = t_ss - T1 = 0.25 s (T1 = 50 ms at wo = 500): after the start transient of this
    # fast plan, which is when the a-priori delta (perfect tracking) describes the run
    t_ss = 0.3
    delta, sig, sig_ref, _ = _restarted_bounds(out, lad, t_ss, arm, ref)
    err = np.asarray(rerr.steady_observer_error(out, t_ss))
    assert np.all(np.isfinite(sig)) and np.all(np.asarray(delta) > 0)
    assert np.all(err <= sig) and np.all(err <= sig_ref)


def test_tracking_bound_holds_on_nominal_rollout():
    arm, ref, lad, out = nominal_run()
    t_ss = 0.2
    _, _, _, lam = _restarted_bounds(out, lad, t_ss, arm, ref)
    e = np.asarray(rerr.steady_tracking_error(out, t_ss))
    assert np.all(e[:, 0] <= lam[:, 0])


def _leso_response(wo, alpha, xi0, h, t):
    """xi tilde(t) (len(t), 3) of the error dynamics (25) for a constant rate h = df/dt:
    xi' = M xi + (0, 0, h), M the LESO error matrix with gains (a1 wo, a2 wo^2, a3 wo^3);
    exact (scipy expm): xi(t) = e^(M t) xi0 + M^-1 (e^(M t) - I) (0, 0, h)."""
    from scipy.linalg import expm

    a1, a2, a3 = alpha
    M = np.array([[-a1 * wo, 1.0, 0.0], [-a2 * wo**2, 0.0, 1.0], [-a3 * wo**3, 0.0, 0.0]])
    E = np.array([0.0, 0.0, h])
    return np.array(
        [expm(M * s) @ xi0 + np.linalg.solve(M, (expm(M * s) - np.eye(3)) @ E) for s in t]
    )


@pytest.mark.parametrize("alpha", [(3.0, 3.0, 1.0), (2.0, 2.0, 0.5)])
def test_theorem1_bound_holds_and_is_reached_by_a_constant_disturbance_rate(alpha):
    """For t >= T1 the solved error dynamics stay below sigma (corrected scaling) from an
    initial error; from rest, a constant rate delta drives xi tilde_2, xi tilde_3 to within
    a few % of sigma_2, sigma_3 (the nu delta / wo^(4-i) term is reached: nu = a1/a3 = a2/a3
    here). Both the measured errors and sigma fall as wo grows."""
    delta, xi0 = 1e4, np.array([1e-3, 0.5, 2.0])
    peaks, sigmas = [], []
    for wo in (100.0, 200.0, 400.0):
        t = float(thm.theorem1_time(wo, alpha)) + np.linspace(0.0, 40.0 / wo, 200)
        peak = np.abs(_leso_response(wo, alpha, xi0, delta, t)).max(axis=0)
        sigma = np.asarray(thm.theorem1_bound(wo, delta, xi0, alpha))
        assert np.all(peak <= sigma)
        steady = np.abs(_leso_response(wo, alpha, np.zeros(3), delta, t[-1:]))[0]
        sigma0 = np.asarray(thm.theorem1_bound(wo, delta, 0.0, alpha))
        assert np.all(steady <= sigma0) and np.all(steady[1:] > 0.95 * sigma0[1:])
        peaks.append(peak)
        sigmas.append(sigma)
    assert np.all(np.diff(peaks, axis=0) < 0) and np.all(np.diff(sigmas, axis=0) < 0)
    with pytest.raises(ValueError, match="scaling"):
        thm.theorem1_bound(100.0, delta, xi0, scaling="paper")


def _tracking_response(wc, pieces):
    """e(t_end) of the tracking error dynamics (44), e' = A_e e + (0, g), from e = 0, for g
    piecewise constant: ``pieces`` = [(duration s, g), ...]; exact (scipy expm)."""
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0], [-(wc**2), -2 * wc]])
    e = np.zeros(2)
    for tau, g in pieces:
        E = expm(A * tau)
        e = E @ e + np.linalg.solve(A, (E - np.eye(2)) @ np.array([0.0, g]))
    return e


def test_tracking_bounds_are_reached_and_fall_with_wc():
    """Observer errors at their bounds sigma drive (44) through g = -(k1 xi1 + k2 xi2 + xi3):
    held constant, |e1| settles at ``tracking_bound``'s first entry; switching sign where the
    e2 impulse response (1 - wc s) e^(-wc s) does, |e2| reaches its second. The measured
    errors, ``tracking_bound`` and the printed lambda_1 (above |e1|) all fall with wc."""
    sigma = np.asarray(thm.theorem1_bound(500.0, 1e4))
    e1s, e2s = [], []
    for wc in (10.0, 20.0, 40.0):
        gamma = wc**2 * sigma[0] + 2 * wc * sigma[1] + sigma[2]
        t_end = 40.0 / wc
        e1 = abs(_tracking_response(wc, [(t_end, -gamma)])[0])
        switch = t_end - 1.0 / wc  # the e2 response changes sign 1/wc before t_end
        e2 = abs(_tracking_response(wc, [(switch, gamma), (t_end - switch, -gamma)])[1])
        bound = np.asarray(thm.tracking_bound(wc, sigma))
        np.testing.assert_allclose([e1, e2], bound, rtol=1e-6)
        assert e1 <= float(thm.theorem2_bound(wc, sigma, 0.0)[0])
        e1s.append(e1)
        e2s.append(e2)
    assert np.all(np.diff(e1s) < 0) and np.all(np.diff(e2s) < 0)
    lam = np.asarray(thm.theorem2_bound(np.array([10.0, 20.0, 40.0]), sigma, 0.1))
    assert np.all(np.diff(lam, axis=0) < 0)
