import jax
import numpy as np
import pytest
from helpers import SHORT_PLAN

import ladrc_jax as lj

ARM = lj.ArmParams()


def test_quintic_boundary_conditions_general_t0_tf():
    t0, tf = 0.7, 2.3
    c = lj.quintic_coefficients(t0, tf, 0.1, -0.25, v0=0.3, a0=-1.0, vf=0.2, af=0.5)
    p = np.polynomial.Polynomial(c)
    for t, want in ((t0, (0.1, 0.3, -1.0)), (tf, (-0.25, 0.2, 0.5))):
        got = (p(t), p.deriv(1)(t), p.deriv(2)(t))
        np.testing.assert_allclose(got, want, atol=1e-10)
    with pytest.raises(ValueError, match="tf=1.0"):
        lj.quintic_coefficients(1.0, 1.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def ref():
    return lj.octagon_reference(ARM, dt=1e-3)


@pytest.fixture(scope="module")
def moving_start():
    """The default plan without the start ramp: the escape leaves A at the paper's rate."""
    return lj.octagon_reference(ARM, dt=1e-3, plan=lj.OctagonPlan(start_ramp=0.0))


def test_cartesian_path_visits_a_then_octagon_vertices(ref):
    plan = lj.OctagonPlan()
    t = np.asarray(ref.t)
    x = np.asarray(ref.x)
    np.testing.assert_allclose(x[0], [0.0, -0.5], atol=1e-15)
    verts = plan.vertices()
    np.testing.assert_allclose(verts[0], [0.0, -0.4], atol=1e-15)
    for k, tc in enumerate(plan.corner_times()):
        i = int(np.argmin(np.abs(t - tc)))
        np.testing.assert_allclose(x[i], verts[k % 8], atol=1e-12)
        np.testing.assert_allclose(ref.xd[i], 0.0, atol=1e-9)  # rest-to-rest
    # the sides have equal length: a regular octagon
    sides = np.linalg.norm(np.roll(verts, -1, 0) - verts, axis=1)
    np.testing.assert_allclose(sides, 2 * plan.radius * np.sin(np.pi / 8))


def test_path_derivatives_are_consistent(ref):
    dt = 1e-3
    np.testing.assert_allclose(np.gradient(ref.x, dt, axis=0)[1:-1], ref.xd[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(ref.xd, dt, axis=0)[1:-1], ref.xdd[1:-1], atol=2e-3)


def test_clik_agrees_with_analytic_inverse_kinematics(ref):
    after = np.asarray(ref.t) >= 0.5  # the escape from the singular start is over by then
    q_ik = lj.inverse_kinematics(ARM, ref.x, elbow=1)
    assert np.max(np.abs(np.asarray(q_ik - ref.q)[after])) < 1e-6
    # and the tip of the joint reference is the Cartesian plan (eq. 15 pulls it there)
    err = np.abs(np.asarray(lj.forward_kinematics(ARM, ref.q) - ref.x))
    assert err[after].max() < 1e-7


def test_singular_start_escape(moving_start):
    """The escape starts at the paper's rate (theta2_dot = c2, theta1_dot from the x row at A)
    and stays on the theta2 > 0 branch that c2 > 0 picks."""
    q, qd = np.asarray(moving_start.q), np.asarray(moving_start.qd)
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(qd[0], [-ARM.l2 / (ARM.l1 + ARM.l2), 1.0], rtol=1e-12)
    assert np.all(q[1:, 1] > 0)


def test_reference_acceleration_has_no_jump(ref):
    """Default plan: max |qdd_r(k+1) - qdd_r(k)| < 1 rad/s^2 per 1 ms step; the paper's
    escape as printed jumps by 40.6 rad/s^2 where theta2 leaves |theta2| <= 0.05."""
    assert np.abs(np.diff(np.asarray(ref.qdd), axis=0)).max() < 1.0
    paper = lj.octagon_reference(ARM, dt=1e-3, escape="paper",
                                 plan=lj.OctagonPlan(start_ramp=0.0))
    jump = np.abs(np.diff(np.asarray(paper.qdd), axis=0))
    assert 40.0 < jump.max() < 41.5
    k = int(np.argmax(jump.max(axis=1)))
    assert abs(paper.q[k, 1]) <= 0.05 < abs(paper.q[k + 1, 1])


def test_blend_keeps_the_y_row_and_hands_over_to_clik(moving_start):
    """The reference tip leaves the path by at most 0.05 mm during the escape and follows it
    after the blend (0.15 s) as CLIK does; escape and paper agree at A."""
    ref = moving_start
    err = np.linalg.norm(np.asarray(lj.forward_kinematics(ARM, ref.q) - ref.x), axis=1)
    assert err.max() < 5e-5
    assert err[150:].max() < 1e-7
    q_ik = np.asarray(lj.inverse_kinematics(ARM, ref.x, elbow=1))
    assert np.abs(q_ik - np.asarray(ref.q))[150:].max() < 1e-7


def test_joint_references_are_derivatives_of_each_other(ref):
    """Finite differences of q and qd against qd and qdd, the escape included."""
    dt = 1e-3
    q, qd, qdd = (np.asarray(a) for a in (ref.q, ref.qd, ref.qdd))
    np.testing.assert_allclose(np.gradient(q, dt, axis=0)[1:-1], qd[1:-1], atol=2e-4)
    np.testing.assert_allclose(np.gradient(qd, dt, axis=0)[1:-1], qdd[1:-1], atol=5e-2)


def test_singular_band_is_modulo_two_pi():
    """A start at theta2 = 2 pi is as singular as theta2 = 0: same escape, 2 pi higher."""
    P, V, A = lj.planner.path_tables(
        lambda t: lj.trajectories._circle_path(t, _approach(), 0.3, 1.0,
                                               np.array([0.0, -0.3]), 0.1, -np.pi / 2, np.pi),
        800, 1e-3)
    for esc in ("blend", "paper"):
        r0 = lj.clik_reference(ARM, 1e-3, P, V, A, q0=np.zeros(2), escape=esc)
        r2 = lj.clik_reference(ARM, 1e-3, P, V, A, q0=np.array([0.0, 2 * np.pi]), escape=esc)
        np.testing.assert_allclose(r2.q[:, 1] - 2 * np.pi, r0.q[:, 1], atol=1e-9)
        np.testing.assert_allclose(r2.qdd, r0.qdd, atol=1e-6)


def _approach():
    coef = np.stack([lj.quintic_coefficients(0.0, 0.3, a, b) for a, b in ((0.0, 0.0),
                                                                          (-0.5, -0.4))], -1)
    return coef[None], np.zeros(1), np.array([0.3])


def test_reference_length_and_dt():
    r = lj.octagon_reference(ARM, dt=2e-3, plan=SHORT_PLAN)
    assert r.t.shape == (int(round((2.7 + SHORT_PLAN.start_ramp / 2) / 2e-3)) + 1,)
    np.testing.assert_allclose(np.diff(r.t), 2e-3)
    assert all(a.shape == (r.t.shape[0], 2) for a in (r.q, r.qd, r.qdd, r.x, r.xd, r.xdd))


@pytest.mark.parametrize("plan,pattern", [
    (lj.OctagonPlan(center=(0.0, -0.35), radius=0.2), "max radius"),
    (lj.OctagonPlan(center=(0.0, -0.15), radius=0.1), "min radius"),
    (lj.OctagonPlan(radius=-0.1), "plan.radius"),
    (lj.OctagonPlan(segment_time=0.0), "plan.segment_time"),
])
def test_unreachable_or_singular_paths_are_refused(plan, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.octagon_reference(ARM, plan=plan)


@pytest.mark.parametrize("kw,pattern", [({"dt": 0.0}, "dt=0.0"), ({"dt": -1e-3}, "dt="),
                                        ({"alpha": -1.0}, "alpha="), ({"c2": 0.0}, "c2=0"),
                                        ({"escape": "jump"}, "escape='jump'"),
                                        ({"blend_time": 0.001}, "blend_time=0.001")])
def test_bad_planner_arguments(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.octagon_reference(ARM, **kw)


def test_kinematics_gradient_in_link_length_matches_differences():
    """jax.grad of the end-effector position with respect to l2 equals central differences
    (and is the unit vector along link 2, which is what l2 scales)."""
    q = np.array([0.2, 1.0])
    x = lambda l2: lj.forward_kinematics(ARM._replace(l2=l2), q)  # noqa: E731
    g = np.asarray(jax.jacfwd(x)(0.2))
    h = 1e-6
    fd = (np.asarray(x(0.2 + h)) - np.asarray(x(0.2 - h))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    assert np.linalg.norm(g) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("plan,pattern", [
    (lj.OctagonPlan(center=(np.nan, -0.3)), r"plan\.center=\[nan\]"),
    (lj.OctagonPlan(center=(0.0, -0.3, 0.0)), r"plan\.center: shape \(3,\)"),
    (lj.OctagonPlan(start_angle=np.nan), r"plan\.start_angle=nan"),
    (lj.OctagonPlan(hold_time=np.inf), r"plan\.hold_time=inf"),
    (lj.OctagonPlan(radius=np.inf), r"plan\.radius=inf"),
])
def test_non_finite_plans_are_refused(plan, pattern):
    with pytest.raises(lj.InputError, match=pattern):
        lj.octagon_reference(ARM, plan=plan)


@pytest.mark.parametrize("c2", [np.nan, np.inf])
def test_non_finite_escape_rate_is_refused(c2):
    with pytest.raises(lj.InputError, match="c2="):
        lj.octagon_reference(ARM, c2=c2)


def test_every_allowed_dt_plans_and_too_many_steps_are_refused_up_front():
    from ladrc_jax.limits import MAX_STEPS
    from ladrc_jax.planner import clik_alpha

    plan = lj.OctagonPlan(approach_time=0.1, segment_time=0.1, hold_time=0.0)
    r = lj.octagon_reference(ARM, dt=0.05, plan=plan)  # the default CLIK gain obeys alpha dt < 1
    assert r.t.shape == (int(round(plan.duration() / 0.05)) + 1,) and clik_alpha(0.05) * 0.05 < 1
    assert np.all(np.isfinite(r.q))
    with pytest.raises(lj.InputError, match=rf"needs 9\.625e\+09 steps; allowed at most"
                                            rf" {MAX_STEPS:,}"):
        lj.octagon_reference(ARM, dt=1e-9)


def test_check_reference_names_field_shape_and_non_finite_values():
    from ladrc_jax.planner import check_reference

    r = lj.octagon_reference(ARM, dt=0.01, plan=lj.OctagonPlan(approach_time=0.1,
                                                               segment_time=0.1, hold_time=0.0))
    assert check_reference(r) is r
    with pytest.raises(lj.InputError, match=r"Reference\.x=\[nan\]"):
        check_reference(r._replace(x=r.x.at[3, 0].set(np.nan)))
    with pytest.raises(lj.InputError, match=r"Reference\.qd: shape \(5, 2\)"):
        check_reference(r._replace(qd=r.qd[:5]))
    with pytest.raises(lj.InputError, match=r"Reference\.t: shape \(0,\)"):
        check_reference(lj.Reference(*(a[:0] for a in r)))


def test_ramped_escape_starts_at_rest():
    """ramp_time > 0: the reference leaves A from rest, its derivatives stay consistent and
    it joins the inverse kinematics after the blend."""
    dt = 2e-4  # the short plan leaves A fast: a fine step keeps the difference error small
    r = lj.octagon_reference(ARM, dt=dt, plan=SHORT_PLAN._replace(start_ramp=0.0),
                             ramp_time=0.05, blend_time=0.15)
    q, qd, qdd = (np.asarray(a) for a in (r.q, r.qd, r.qdd))
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.gradient(q, dt, axis=0)[1:-1], qd[1:-1], atol=1e-4)
    # (the path's jerk steps at the end of the 0.3 s approach leg: 0.054 of difference error)
    np.testing.assert_allclose(np.gradient(qd, dt, axis=0)[1:-1], qdd[1:-1], atol=0.1)
    err = np.linalg.norm(np.asarray(lj.forward_kinematics(ARM, r.q) - r.x), axis=1)
    assert err[750:].max() < 1e-7


def _warp_by_quadrature(t, T):
    """sigma(t), sigma'(t) of the start ramp from the septic step by the trapezoidal rule
    on a fine grid, independent of ``time_warp``."""
    s = np.linspace(0.0, 1.0, 200_001)
    rate = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    area = np.concatenate([[0.0], np.cumsum((rate[1:] + rate[:-1]) / 2 * np.diff(s))]) * T
    inside = t < T
    sigma = np.where(inside, np.interp(np.minimum(t, T), s * T, area), t - T + area[-1])
    return sigma, np.where(inside, np.interp(np.minimum(t, T) / T, s, rate), 1.0)


def test_time_warp_against_quadrature_and_its_lag():
    T = 0.25
    t = np.linspace(0.0, 0.6, 6001)
    sigma, rate, d2 = (np.asarray(a) for a in lj.time_warp(t, T))
    want, want_rate = _warp_by_quadrature(t, T)
    np.testing.assert_allclose(sigma, want, atol=1e-12)
    np.testing.assert_allclose(rate, want_rate, atol=1e-12)
    np.testing.assert_allclose(d2[1:-1], np.gradient(rate, t)[1:-1], atol=2e-4)
    assert sigma[0] == rate[0] == d2[0] == 0.0
    np.testing.assert_allclose(t[-1] - sigma[-1], T / 2, atol=1e-12)  # the lag
    assert lj.OctagonPlan(start_ramp=T).lag() == T / 2
    with pytest.raises(ValueError, match="start_ramp=-0.1"):
        lj.time_warp(t, -0.1)
    with pytest.raises(ValueError, match=r"plan\.start_ramp=-0.1"):
        lj.octagon_reference(ARM, plan=lj.OctagonPlan(start_ramp=-0.1))


def test_default_start_is_at_rest_without_a_step(ref):
    """The default reference leaves A at rest, its acceleration starts at 0 and never steps
    by 1 rad/s^2 in one 1 ms step (finite differences: the test above, on the same ``ref``)."""
    q, qd, qdd = (np.asarray(a) for a in (ref.q, ref.qd, ref.qdd))
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(qdd[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(ref.xd[0]), 0.0, atol=1e-15)
    assert np.abs(np.diff(qdd, axis=0)).max() < 1.0


def test_default_start_stays_on_the_planned_path(ref, moving_start):
    """The warped reference is the plan at sigma(t): its Cartesian path is the planned path
    at the quadrature sigma, its tip (forward kinematics) within 0.05 mm of it during the
    escape and 1e-7 m after, and from sigma = blend_time on it is the unwarped reference
    delayed by the lag T_s / 2, to round-off."""
    plan = lj.OctagonPlan()
    coef, t0, t1 = lj.planner._segment_tables(ARM, plan)
    t = np.asarray(ref.t)
    sigma, _ = _warp_by_quadrature(t, plan.start_ramp)
    p, _, _ = lj.planner.cartesian_path(sigma, coef, t0, t1)
    np.testing.assert_allclose(np.asarray(ref.x), np.asarray(p), atol=1e-12)
    tip = np.asarray(lj.forward_kinematics(ARM, ref.q))
    err = np.linalg.norm(tip - np.asarray(p), axis=1)
    handover = int(np.argmax(sigma >= 0.15 - 1e-12))
    assert err.max() < 5e-5 and err[handover:].max() < 1e-7
    lag = int(round(plan.lag() / 1e-3))
    for f in ("q", "qd", "qdd"):
        np.testing.assert_allclose(np.asarray(getattr(ref, f))[handover:],
                                   np.asarray(getattr(moving_start, f))[handover - lag:],
                                   atol=1e-9)
    assert ref.t.shape[0] == moving_start.t.shape[0] + lag


def test_the_start_no_longer_sets_ladrc_maximum_error(ref, moving_start):
    """Table 1 LADRC, nominal, the default plan's first 1.2 s (A to the first vertex): from
    rest (the default start ramp) the largest error lies after the first 0.2 s; with the
    escape leaving A at the paper's rate (start_ramp=0) the start sets it, 10x the rest."""
    from ladrc_jax.study import START_WINDOW_S, start_split

    lad, _ = lj.paper_gains("simulation")
    split = {}
    for name, r in (("rest", ref), ("moving", moving_start)):
        out = lj.simulate(ARM, lad, lj.Reference(*(a[:1200] for a in r)), lj.scenario("nominal"))
        e = np.linalg.norm(np.asarray(out.x) - np.asarray(out.x_ref), axis=-1)  # independent
        split[name] = start_split(out)
        after = np.asarray(out.t) >= START_WINDOW_S
        assert split[name]["max_error_after_start_m"] == pytest.approx(e[after].max())
    assert split["rest"]["max_error_after_start_m"] >= split["rest"]["max_error_start_m"]
    assert split["moving"]["max_error_start_m"] > 5 * split["moving"]["max_error_after_start_m"]
