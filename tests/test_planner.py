"""The octagon plan (``ladrc_jax.planner``): quintic legs, the path through A and the
vertices, its checks, and the default start from rest."""

import numpy as np
import pytest
from helpers import SHORT_PLAN, TINY_PLAN, octagon_at_rest, octagon_moving_start, warp_by_quadrature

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
    return octagon_at_rest()


@pytest.fixture(scope="module")
def moving_start():
    return octagon_moving_start()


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


def test_reference_length_and_dt():
    r = lj.octagon_reference(ARM, dt=2e-3, plan=SHORT_PLAN)
    assert r.t.shape == (int(round((2.7 + SHORT_PLAN.start_ramp / 2) / 2e-3)) + 1,)
    np.testing.assert_allclose(np.diff(r.t), 2e-3)
    assert all(a.shape == (r.t.shape[0], 2) for a in (r.q, r.qd, r.qdd, r.x, r.xd, r.xdd))


@pytest.mark.parametrize(
    "plan,pattern",
    [
        (lj.OctagonPlan(center=(0.0, -0.35), radius=0.2), "max radius"),
        (lj.OctagonPlan(center=(0.0, -0.15), radius=0.1), "min radius"),
        (lj.OctagonPlan(radius=-0.1), "plan.radius"),
        (lj.OctagonPlan(segment_time=0.0), "plan.segment_time"),
    ],
)
def test_unreachable_or_singular_paths_are_refused(plan, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.octagon_reference(ARM, plan=plan)


@pytest.mark.parametrize(
    "plan,pattern",
    [
        (lj.OctagonPlan(center=(np.nan, -0.3)), r"plan\.center=\[nan\]"),
        (lj.OctagonPlan(center=(0.0, -0.3, 0.0)), r"plan\.center: shape \(3,\)"),
        (lj.OctagonPlan(start_angle=np.nan), r"plan\.start_angle=nan"),
        (lj.OctagonPlan(hold_time=np.inf), r"plan\.hold_time=inf"),
        (lj.OctagonPlan(radius=np.inf), r"plan\.radius=inf"),
    ],
)
def test_non_finite_plans_are_refused(plan, pattern):
    with pytest.raises(lj.InputError, match=pattern):
        lj.octagon_reference(ARM, plan=plan)


def test_every_allowed_dt_plans_and_too_many_steps_are_refused_up_front():
    from ladrc_jax.clik import clik_alpha
    from ladrc_jax.limits import MAX_STEPS

    plan = TINY_PLAN
    r = lj.octagon_reference(ARM, dt=0.05, plan=plan)  # the default CLIK gain obeys alpha dt < 1
    assert r.t.shape == (int(round(plan.duration() / 0.05)) + 1,) and clik_alpha(0.05) * 0.05 < 1
    assert np.all(np.isfinite(r.q))
    with pytest.raises(
        lj.InputError,
        match=rf"needs 9\.625e\+09 steps; allowed at most"
        rf" {MAX_STEPS:,}",
    ):
        lj.octagon_reference(ARM, dt=1e-9)


def test_start_ramp_delays_the_plan_by_the_lag():
    """Every time of the plan moves by the warp's lag T_s / 2; a negative T_s is refused."""
    plan, still = lj.OctagonPlan(start_ramp=0.25), lj.OctagonPlan(start_ramp=0.0)
    assert plan.lag() == 0.125
    np.testing.assert_allclose(plan.corner_times() - still.corner_times(), 0.125)
    assert plan.duration() - still.duration() == pytest.approx(0.125)
    with pytest.raises(ValueError, match=r"plan\.start_ramp=-0.1"):
        lj.octagon_reference(ARM, plan=lj.OctagonPlan(start_ramp=-0.1))


def test_default_start_is_at_rest_without_a_step(ref):
    """The default reference leaves A at rest, its acceleration starts at 0 and never steps
    by 1 rad/s^2 in one 1 ms step (finite differences of the same reference:
    ``test_clik.test_joint_references_are_derivatives_of_each_other``)."""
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
    sigma, _ = warp_by_quadrature(t, plan.start_ramp)
    p, _, _ = lj.planner.cartesian_path(sigma, coef, t0, t1)
    np.testing.assert_allclose(np.asarray(ref.x), np.asarray(p), atol=1e-12)
    tip = np.asarray(lj.forward_kinematics(ARM, ref.q))
    err = np.linalg.norm(tip - np.asarray(p), axis=1)
    handover = int(np.argmax(sigma >= 0.15 - 1e-12))
    assert err.max() < 5e-5 and err[handover:].max() < 1e-7
    lag = int(round(plan.lag() / 1e-3))
    for f in ("q", "qd", "qdd"):
        np.testing.assert_allclose(
            np.asarray(getattr(ref, f))[handover:],
            np.asarray(getattr(moving_start, f))[handover - lag :],
            atol=1e-9,
        )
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
