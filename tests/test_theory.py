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
    s = np.asarray(th.theorem1_bound(wo, 1e4, 2.0))
    assert s.shape == (3, 3)
    np.testing.assert_allclose(s[0], [2 / 1e6 + 3e4 / 1e6 + 4e4 / 1e12,
                                      2 / 1e6 + 3e4 / 1e4 + 4e4 / 1e10,
                                      2 / 1e6 + 3e4 / 1e2 + 4e4 / 1e8])
    assert np.all(np.diff(s, axis=0) < 0)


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


def test_theorem1_holds_on_nominal_rollout(nominal_run):
    _, _, lad, out = nominal_run
    t_ss = 0.1
    delta = th.disturbance_rate(out, t_ss, memory=0.05)
    sig = th.theorem1_bound(lad.wo, delta, th.initial_error_sum(out))
    err = np.asarray(th.steady_observer_error(out, t_ss))
    assert np.all(np.isfinite(np.asarray(sig))) and np.all(np.asarray(delta) > 0)
    assert np.all(err <= np.asarray(sig))


def test_tracking_bound_holds_on_nominal_rollout(nominal_run):
    _, _, lad, out = nominal_run
    t_ss = 0.1
    sig = th.theorem1_bound(lad.wo, th.disturbance_rate(out, t_ss, 0.05),
                            th.initial_error_sum(out))
    e = np.asarray(th.steady_tracking_error(out, t_ss))
    assert np.all(e[:, 0] <= np.asarray(th.tracking_bound(lad.wc, sig))[:, 0])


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
