"""Tests of ladrc_jax.theory: linear loop, bounds of Theorems 1-2, loop Jacobian."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SHORT_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax import theory as th
from ladrc_jax.controllers import ladrc
from ladrc_jax.loop import PlantState, integrate

BARE = lj.ArmParams(armature=(0.0, 0.0))


# ---------------------------------------------------------------- linear loop
# numbers: docs/model.md, "Stability of the linear loop" (joint 2 of the bare arm, Table 1 gains)


def _continuous_loop(wc, wo, b0, b):
    """The continuous loop written out (state q, qd, z1, z2, z3; reference 0): plant
    q'' = b u, LESO (22) with gains (3 wo, 3 wo^2, wo^3), law (23)."""
    k = np.array([0.0, 0.0, -wc**2, -2 * wc, -1.0]) / b0  # u = k . x
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1] = b * k
    A[2, [0, 2, 3]] = 3 * wo, -3 * wo, 1.0
    A[3] = b0 * k
    A[3, [0, 2, 4]] += 3 * wo**2, -3 * wo**2, 1.0
    A[4, [0, 2]] = wo**3, -(wo**3)
    return A


@pytest.mark.parametrize("b", [525.0, 55.0, 20.0])
def test_continuous_eigenvalues_match_the_written_out_loop(b):
    ev = np.sort_complex(np.asarray(th.closed_loop_eigenvalues(30.0, 500.0, 55.0, b)))
    ref = np.sort_complex(np.linalg.eigvals(_continuous_loop(30.0, 500.0, 55.0, b)))
    np.testing.assert_allclose(ev, ref, rtol=1e-6, atol=1e-6)
    abscissa = float(th.spectral_abscissa(30.0, 500.0, 55.0, b))
    assert abscissa == pytest.approx(ref.real.max(), rel=1e-6, abs=1e-6)
    # b = b0: observer and controller poles only, all stable; b = 525 (bare joint 2): not
    assert (abscissa > 0) == (b == 525.0)


@pytest.mark.parametrize("eso, plant, rho", [("zoh", "exact", 1.106), ("euler", "exact", 1.21),
                                             ("euler", "semi_implicit", 0.976)])
def test_discrete_spectral_radius_matches_documented_table(eso, plant, rho):
    r = float(th.spectral_radius(30.0, 500.0, 55.0, 525.0, 1e-3, eso, plant=plant))
    assert r == pytest.approx(rho, abs=0.0015)


def test_b_equals_b0_separation_exact():
    wc, wo, b = 30.0, 500.0, 55.0
    A = np.asarray(th.linear_closed_loop(wc, wo, b, b))
    # characteristic polynomial exactly (s + wc)^2 (s + wo)^3
    want = np.polymul(np.poly([-wc] * 2), np.poly([-wo] * 3))
    np.testing.assert_allclose(np.poly(A), want, rtol=1e-9)
    ev = np.sort(np.asarray(th.closed_loop_eigenvalues(wc, wo, b, b)).real)
    np.testing.assert_allclose(ev, [-wo] * 3 + [-wc] * 2, rtol=1e-4)


def test_discrete_b_equals_b0_zoh_poles():
    # ZOH current observer with b = b0 and an exact plant: poles exp(-wo T) (x3) and the
    # discretised controller poles; the radius is exp(-wo T) or the controller's
    wc, wo, b, T = 20.0, 400.0, 55.0, 1e-3
    ev = np.asarray(th.closed_loop_eigenvalues(wc, wo, b, b, T, "zoh"))
    beta = np.exp(-wo * T)
    assert np.sum(np.abs(ev - beta) < 2e-3) == 3


def _double_integrator_jacobian(wc, wo, b0, b, dt, eso, integrator):
    """Jacobian of one step of ladrc_jax.controllers.ladrc around y'' = b u (state with u)."""
    gains = lj.LADRCGains(jnp.array([wc]), jnp.array([wo]), jnp.array([b0]))
    ctrl = ladrc(dt, eso)
    params, c0 = ctrl.init(gains, jnp.zeros(1))
    act = lambda u: (u, jnp.zeros_like(u, bool))
    ref = (jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))
    p0 = PlantState(jnp.zeros(1), jnp.zeros(1))
    x0, unravel = jax.flatten_util.ravel_pytree((p0, c0))

    def f(x):
        p, c = unravel(x)
        c2, u, _ = ctrl.step(params, c, p.q, ref, act)
        p2 = integrate(lambda q, qd: b * u, p, dt, integrator, 1)
        return jax.flatten_util.ravel_pytree((p2, c2))[0]

    return np.asarray(jax.jacfwd(f)(x0))


@pytest.mark.parametrize("eso", ["zoh", "euler", "euler_delayed"])
@pytest.mark.parametrize("integrator, plant", [("rk4", "exact"), ("euler", "euler"),
                                               ("semi_implicit", "semi_implicit")])
def test_linear_loop_matches_controller_code(eso, integrator, plant):
    """Same eigenvalues as the library's own controller step (plus 0 for the stored u)."""
    args = (30.0, 500.0, 55.0, 300.0, 1e-3)
    J = _double_integrator_jacobian(*args, eso, integrator)
    ev_code = np.linalg.eigvals(J)
    ev_code = np.sort_complex(ev_code[np.argsort(np.abs(ev_code))[1:]])  # drop the 0
    assert np.min(np.abs(np.linalg.eigvals(J))) < 1e-8
    ev = np.sort_complex(np.asarray(th.closed_loop_eigenvalues(*args, eso, plant=plant)))
    np.testing.assert_allclose(np.poly(ev_code), np.poly(ev), atol=1e-8)


def test_linear_loop_jit_vmap():
    wo = jnp.linspace(100.0, 800.0, 5)
    f = jax.jit(jax.vmap(lambda w: th.spectral_radius(30.0, w, 55.0, 525.0, 1e-3, "zoh")))
    r = np.asarray(f(wo))
    direct = [float(th.spectral_radius(30.0, float(w), 55.0, 525.0, 1e-3)) for w in wo]
    np.testing.assert_allclose(r, direct, rtol=1e-12)


def test_bad_arguments():
    with pytest.raises(ValueError, match="eso"):
        th.linear_closed_loop(1.0, 2.0, 3.0, 3.0, 1e-3, eso="rk4")
    with pytest.raises(ValueError, match="plant"):
        th.linear_closed_loop(1.0, 2.0, 3.0, 3.0, 1e-3, plant="midpoint")
    with pytest.raises(ValueError, match="dt"):
        th.spectral_radius(1.0, 2.0, 3.0, 3.0)


def test_stability_radius_arm():
    lad, _ = lj.paper_gains("simulation")
    default = np.asarray(th.stability_radius(lad, lj.ArmParams(), 1e-3, "zoh"))
    bare = np.asarray(th.stability_radius(lad, BARE, 1e-3, "zoh"))
    assert default.shape == (2,) and np.all(default < 1)
    assert bare[0] < 1 < bare[1]  # joint 2 of the bare arm: b0 = 55 against b = 500-870
    assert bool(th.is_stable(lad, lj.ArmParams(), 1e-3)) and not bool(th.is_stable(lad, BARE,
                                                                                    1e-3))
    # worst case over theta2 is at least the value at any one sample
    one = np.asarray(th.stability_radius(lad, BARE, 1e-3, "zoh", theta2=(1.0,)))
    assert np.all(one <= bare + 1e-12)


# ---------------------------------------------------------------- Hurwitz


def test_routh_hurwitz():
    assert bool(th.routh_hurwitz([1.0, 3.0, 3.0, 1.0]))
    assert not bool(th.routh_hurwitz([1.0, 1.0, 1.0, 2.0]))  # a1 a2 < a3
    assert not bool(th.routh_hurwitz([1.0, -1.0, 2.0]))
    rng = np.random.default_rng(0)
    c = np.concatenate([np.ones((200, 1)), rng.uniform(-0.5, 3, (200, 4))], axis=1)
    want = [bool(np.all(np.roots(ci).real < 0)) for ci in c]
    assert np.asarray(th.routh_hurwitz(c)).tolist() == want
    assert 10 < sum(want) < 190
    lad, _ = lj.paper_gains("simulation")
    h = th.hurwitz_checks(lad)
    assert np.all(h["observer"]) and np.all(h["controller"]) and bool(h["alpha"])


# ---------------------------------------------------------------- Theorem 1 and 2


def test_observer_constants():
    nu, mu = th.observer_constants((3.0, 3.0, 1.0))
    assert float(nu) == 3.0 and float(mu) == 4.0


def test_theorem1_bound_values_and_monotone():
    wo = np.array([100.0, 200.0, 400.0])
    xi0 = np.array([1e-3, 0.5, 2.0])
    s = np.asarray(th.theorem1_bound(wo, 1e4, xi0, scaling="printed"))
    assert s.shape == (3, 3)
    w = wo[0]
    delta_terms = np.array([3e4 / w**3 + 4e4 / w**6, 3e4 / w**2 + 4e4 / w**5,
                            3e4 / w + 4e4 / w**4])
    np.testing.assert_allclose(s[0], xi0.sum() / w**3 + delta_terms)
    c = np.asarray(th.theorem1_bound(wo, 1e4, xi0))  # corrected: the proof's scaling
    init = [sum(xi0[j - 1] * w ** (i - j - 3) for j in (1, 2, 3)) for i in (1, 2, 3)]
    np.testing.assert_allclose(c[0], np.array(init) + delta_terms)
    assert np.all(np.diff(s, axis=0) < 0) and np.all(np.diff(c, axis=0) < 0)
    with pytest.raises(ValueError, match="scaling"):
        th.theorem1_bound(wo, 1e4, xi0, scaling="paper")


def _leso_A(alpha):
    a1, a2, a3 = alpha
    return np.array([[-a1, 1.0, 0.0], [-a2, 0.0, 1.0], [-a3, 0.0, 0.0]])


@pytest.mark.parametrize("alpha", [(3.0, 3.0, 1.0), (2.0, 2.0, 0.5)])
@pytest.mark.parametrize("wo", [50.0, 500.0, 1500.0])
def test_theorem1_time_is_where_eq31_starts_to_hold(alpha, wo):
    """T1: from it on every |[e^(wo A t)]_ij| <= wo^-3 (scipy expm); just before, not."""
    from scipy.linalg import expm

    t1 = float(th.theorem1_time(wo, alpha))
    A = _leso_A(alpha)
    after = [np.abs(expm(wo * A * t)).max() for t in t1 + np.linspace(0, 40 / wo, 400)]
    assert max(after) <= wo**-3.0
    assert np.abs(expm(wo * A * (t1 - 0.02 / wo))).max() > wo**-3.0


@pytest.mark.parametrize("wc", [5.0, 30.0, 200.0])
def test_theorem2_time_is_where_eq49_starts_to_hold(wc):
    from scipy.linalg import expm

    t4 = float(th.theorem2_time(wc))
    Ae = np.array([[0.0, 1.0], [-wc**2, -2 * wc]])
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
    t1 = float(th.theorem1_time(wo))
    A = _leso_A((3.0, 3.0, 1.0))
    xi = np.array([D @ expm(wo * A * t) @ np.linalg.solve(D, xi0)
                   for t in t1 + np.linspace(0, 20 / wo, 200)])
    peak = np.abs(xi).max(axis=0)
    printed = np.asarray(th.theorem1_bound(wo, 0.0, xi0, scaling="printed"))
    corrected = np.asarray(th.theorem1_bound(wo, 0.0, xi0))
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
        return [e[1], -wc**2 * (e[0] + xi1) - 2 * wc * e[1]]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], max_step=1e-4, rtol=1e-10, atol=1e-14)
    e2 = abs(sol.y[1, -1])
    printed = float(th.theorem2_bound(wc, sigma)[1])
    implied = float(th.tracking_bound(wc, sigma)[1])
    assert e2 > 100 * printed
    assert 0.95 * implied < e2 <= implied


def test_theorem2_bounds_fall_with_wc():
    wc = np.array([10.0, 20.0, 40.0])
    sig = np.asarray(th.theorem1_bound(500.0, 1e4))
    lam = np.asarray(th.theorem2_bound(wc, sig, 0.1))
    tb = np.asarray(th.tracking_bound(wc, sig))
    assert np.all(np.diff(lam, axis=0) < 0) and np.all(np.diff(tb, axis=0) < 0)
    np.testing.assert_allclose(tb[:, 0], sig[0] + 2 * sig[1] / wc + sig[2] / wc**2)


@pytest.fixture(scope="module")
def nominal_run():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT)
    lad, _ = lj.paper_gains("simulation")
    return arm, ref, lad, lj.simulate(arm, lad, ref, lj.scenario("nominal", plan=SHORT))


@pytest.mark.slow  # ~30 s; test_printed_lambda2_fails_for_an_admissible_observer_error covers it
def test_printed_lambda2_fails_in_a_rollout():
    """Payload scenario, wc = 150 > wo = 30 (k1 sigma_1 dominates gamma'): for t >= t0 + T4
    |e2| exceeds eq. (55)'s printed lambda_2 while the observer errors stay below sigma and
    both errors below the restarted bound (docs/model.md, "Theorem 2")."""
    plan = lj.OctagonPlan(approach_time=1.0, segment_time=0.3, hold_time=0.0)
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=plan)
    lad, _ = lj.paper_gains("simulation")
    g = lad._replace(wc=np.array([150.0, 150.0]), wo=np.array([30.0, 30.0]))
    out = lj.simulate(arm, g, ref, lj.scenario("payload", plan=plan))
    t0 = 1.0
    t_r = th.theorem1_restart(t0, g.wo)
    sig = th.theorem1_bound(g.wo, th.disturbance_rate(out, float(t_r[0])),
                            th.observer_error_at(out, t_r))
    e_t0 = th.tracking_error_at(out, t0)
    assert np.all(np.asarray(th.steady_observer_error(out, t0)) <= np.asarray(sig))
    t5 = t0 + float(th.theorem2_time(150.0))
    e5 = np.asarray(th.steady_tracking_error(out, t5))
    printed = np.asarray(th.theorem2_bound(g.wc, sig, np.sum(e_t0, axis=-1)))
    assert np.all(e5[:, 1] > 1.2 * printed[:, 1]) and np.all(e5[:, 0] <= printed[:, 0])
    e = np.asarray(th.steady_tracking_error(out, t0))
    assert np.all(e <= np.asarray(th.tracking_bound(g.wc, sig, e_t0, 0.0)))


def _restarted_bounds(out, lad, t_ss, arm, ref):
    """Theorem 1 restarted at t_r = t_ss - T1 and Theorem 2 restarted at t_ss."""
    t_r = th.theorem1_restart(t_ss, lad.wo)
    delta = th.disturbance_rate(out, float(t_r[0]))
    sig = th.theorem1_bound(lad.wo, delta, th.observer_error_at(out, t_r))
    sig_ref = th.theorem1_bound(lad.wo, th.reference_disturbance_rate(
        arm, lad.b0, ref, lj.scenario("nominal", plan=SHORT), t_r), th.observer_error_at(out, t_r))
    lam = th.tracking_bound(lad.wc, sig, th.tracking_error_at(out, t_ss), 0.0)
    return delta, np.asarray(sig), np.asarray(sig_ref), np.asarray(lam)


def test_theorem1_holds_on_nominal_rollout(nominal_run):
    arm, ref, lad, out = nominal_run
    # t_r = t_ss - T1 = 0.25 s (T1 = 50 ms at wo = 500): after the start transient of this
    # fast plan, which is when the a-priori delta (perfect tracking) describes the run
    t_ss = 0.3
    delta, sig, sig_ref, _ = _restarted_bounds(out, lad, t_ss, arm, ref)
    err = np.asarray(th.steady_observer_error(out, t_ss))
    assert np.all(np.isfinite(sig)) and np.all(np.asarray(delta) > 0)
    assert np.all(err <= sig) and np.all(err <= sig_ref)


def test_tracking_bound_holds_on_nominal_rollout(nominal_run):
    arm, ref, lad, out = nominal_run
    t_ss = 0.2
    _, _, _, lam = _restarted_bounds(out, lad, t_ss, arm, ref)
    e = np.asarray(th.steady_tracking_error(out, t_ss))
    assert np.all(e[:, 0] <= lam[:, 0])


def test_reference_disturbance_is_the_rollouts_disturbance_when_tracking(nominal_run):
    """f* from the reference and the model agrees with the rollout's f_true up to the small
    tracking errors (Table 1 gains on the default arm), and with f = qdd - b0 u computed by
    NumPy from the reference and the inverse dynamics."""
    arm, ref, lad, out = nominal_run
    f_star = np.asarray(th.reference_disturbance(arm, lad.b0, ref))
    k = 500
    q, qd, qdd = (np.asarray(x[k]) for x in (ref.q, ref.qd, ref.qdd))
    u = np.asarray(lj.mass_matrix(arm, q)) @ qdd + np.asarray(lj.bias_forces(arm, q, qd))
    np.testing.assert_allclose(f_star[k], qdd - np.asarray(lad.b0) * u, rtol=1e-12)
    late = np.asarray(ref.t) >= 0.5  # after the start transient of this fast plan
    scale = np.abs(np.asarray(out.f_true)[late]).max(axis=0)
    assert np.all(np.abs(f_star - np.asarray(out.f_true))[late].max(axis=0) < 0.05 * scale)


def test_observer_errors_shape_and_truth(nominal_run):
    _, _, _, out = nominal_run
    xi = np.asarray(th.observer_errors(out))
    assert xi.shape == out.eso.shape
    np.testing.assert_allclose(xi[:, :, 0], np.asarray(out.q - out.eso[..., 0]))


# ---------------------------------------------------------------- nonlinear loop Jacobian


def test_loop_jacobian_shape():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT)
    lad, _ = lj.paper_gains("simulation")
    J = np.asarray(th.loop_jacobian(arm, lad, ref, 400, dt=1e-3, eso="zoh"))
    assert J.shape == (12, 12) and np.all(np.isfinite(J))
    # d q_{k+1} / d q_k is the identity to O(T^2 b K) and d q_{k+1} / d qd_k = T I
    np.testing.assert_allclose(J[0:2, 2:4], 1e-3 * np.eye(2), atol=2e-5)


def test_loop_jacobian_agrees_with_linear_theory(nominal_run):
    arm, ref, lad, _ = nominal_run
    samples = jnp.array([100, 400, 900])
    good = np.asarray(th.loop_spectral_radius(arm, lad, ref, samples, dt=1e-3, eso="zoh"))
    bad = np.asarray(th.loop_spectral_radius(BARE, lad, ref, samples, dt=1e-3, eso="zoh"))
    assert np.all(good < 1) and np.all(bad > 1)
    # the joint-2 linear loop at the sample's theta2 predicts the bare arm's radius to ~5 %
    lin = float(th.stability_radius(lad, BARE, 1e-3, "zoh", theta2=(float(ref.q[400, 1]),))[1])
    assert bad[1] == pytest.approx(lin, rel=0.05)


# ---------------------------------------------------------------- Python ints as arguments


def _int_gains(x):
    return lj.LADRCGains(wc=(x(35), x(30)), wo=(x(500), x(500)), b0=(x(20), x(55)),
                         alpha=(x(3), x(3), x(1)))


def _int_run(x, ref):
    """A rollout with ``x``-typed gains (ints give the float run: test ``simulate``)."""
    return lj.simulate(lj.ArmParams(), _int_gains(x), ref, lj.scenario("nominal", plan=SHORT))


INT_CASES = {
    "linear_closed_loop-continuous": lambda x, ref: th.linear_closed_loop(x(30), x(500), x(55),
                                                                          x(525)),
    "linear_closed_loop-zoh": lambda x, ref: th.linear_closed_loop(x(30), x(500), x(55), x(525),
                                                                   1e-3, "zoh"),
    "linear_closed_loop-euler": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525), 1e-3, "euler", plant="semi_implicit"),
    "linear_closed_loop-euler_delayed": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525), 1e-3, "euler_delayed", plant="euler"),
    "closed_loop_eigenvalues": lambda x, ref: th.closed_loop_eigenvalues(x(30), x(500), x(55),
                                                                         x(525), 1e-3),
    "spectral_radius": lambda x, ref: th.spectral_radius(x(30), x(500), x(55), x(525), 1e-3),
    "spectral_abscissa": lambda x, ref: th.spectral_abscissa(x(30), x(500), x(55), x(525),
                                                             (x(3), x(3), x(1))),
    "observer_polynomial": lambda x, ref: th.observer_polynomial(x(500), (x(3), x(3), x(1))),
    "controller_polynomial": lambda x, ref: th.controller_polynomial(x(30)),
    "routh_hurwitz": lambda x, ref: th.routh_hurwitz([x(1), x(3), x(3), x(1)]),
    "observer_constants": lambda x, ref: th.observer_constants((x(3), x(3), x(1))),
    "theorem1_bound": lambda x, ref: th.theorem1_bound(x(500), x(2000), x(3), (x(3), x(3), x(1))),
    "theorem2_bound": lambda x, ref: th.theorem2_bound(x(30), [x(1), x(2), x(3)], x(1)),
    "tracking_bound": lambda x, ref: th.tracking_bound(x(30), [x(1), x(2), x(3)], [x(1), x(2)],
                                                       x(1)),
    "true_input_gains": lambda x, ref: th.true_input_gains(lj.ArmParams(), [x(0), x(1), x(2)]),
    "stability_radius": lambda x, ref: th.stability_radius(_int_gains(x), lj.ArmParams(), 1e-3),
    "is_stable": lambda x, ref: th.is_stable(_int_gains(x), BARE, 1e-3, "euler"),
    "hurwitz_checks": lambda x, ref: th.hurwitz_checks(_int_gains(x)),
    "loop_jacobian": lambda x, ref: th.loop_jacobian(lj.ArmParams(), _int_gains(x), ref, 100,
                                                     dt=1e-3),
    "theorem1_time": lambda x, ref: th.theorem1_time(x(500), (x(3), x(3), x(1))),
    "theorem2_time": lambda x, ref: th.theorem2_time(x(30)),
    "theorem1_restart": lambda x, ref: th.theorem1_restart(x(1), [x(50), x(500)]),
    "theorem1_bound-printed": lambda x, ref: th.theorem1_bound(x(500), x(2000), [x(1), x(2), x(3)],
                                                               scaling="printed"),
    "window_bounds": lambda x, ref: th.window_bounds(
        [x(500), x(300)], [x(30), x(20)], [x(20), x(10)], [x(19), x(9)],
        [[x(0), x(1), x(3)], [x(1), x(0), x(2)]], [[x(0), x(1)], [x(1), x(0)]]),
    "reference_disturbance_rate": lambda x, ref: th.reference_disturbance_rate(
        lj.ArmParams(), [x(20), x(55)], ref, t_start=x(1)),
    "is_first_sample": lambda x, ref: th.is_first_sample(x(2), x(2), x(1), x(2)),
    "reference_disturbance": lambda x, ref: th.reference_disturbance(lj.ArmParams(),
                                                                     [x(20), x(55)], ref),
    # sample indices stay ints: only the gains change type
    "operating_point": lambda x, ref: th.operating_point(lj.ArmParams(), _int_gains(x), ref,
                                                         100, lj.scenario("nominal")),
    "loop_spectral_radius": lambda x, ref: th.loop_spectral_radius(
        lj.ArmParams(), _int_gains(x), ref, [100, 400], dt=1e-3),
    **{name: (lambda x, ref, f=f: f(_int_run(x, ref), x(1))) for name, f in (
        ("observer_error_at", th.observer_error_at), ("tracking_error_at", th.tracking_error_at),
        ("disturbance_rate", th.disturbance_rate),
        ("steady_observer_error", th.steady_observer_error),
        ("steady_tracking_error", th.steady_tracking_error))},
    **{name: (lambda x, ref, f=f: f(_int_run(x, ref))) for name, f in (
        ("observer_errors", th.observer_errors), ("initial_error_sum", th.initial_error_sum),
        ("tracking_errors", th.tracking_errors))},
    "simulate": lambda x, ref: lj.simulate(lj.ArmParams(), _int_gains(x), ref,
                                           lj.scenario("nominal", plan=SHORT)),
    "simulate-pid": lambda x, ref: lj.simulate(
        lj.ArmParams(), lj.PIDGains(kp=(x(300), x(150)), ki=(x(50), x(40)), kd=(x(1), x(1))), ref,
        lj.scenario("nominal", plan=SHORT)),
}


@pytest.fixture(scope="module")
def short_ref():
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=SHORT)


@pytest.mark.parametrize("name", sorted(INT_CASES))
def test_int_arguments_give_the_float_result(name, short_ref):
    """Every theory entry point (and simulate) returns with ints what it returns with floats."""
    call = INT_CASES[name]
    got = jax.tree_util.tree_leaves(call(int, short_ref))
    want = jax.tree_util.tree_leaves(call(float, short_ref))
    for g, w in zip(got, want, strict=True):
        g, w = np.asarray(g), np.asarray(w)
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)
