"""The RK4 plant step's hand-written adjoint against JAX's own derivative, finite differences
and forward mode (float64, tests/conftest.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import scenarios as sc
from ladrc_jax.dynamics import accelerations, arm_coefficients
from ladrc_jax.loop import PlantState, integrate
from ladrc_jax.rk4_adjoint import rk4_step

H = 1e-3


def _arm(offset: bool):
    arm = lj.ArmParams(payload=0.4)
    extra = dict(viscous=jnp.array([0.01, 0.02]), coulomb=jnp.array([0.03, 0.01]))
    if offset:
        extra["tau_offset"] = jnp.array([0.05, -0.02])
    return arm._replace(**extra)


def _inputs(offset: bool, dtype=jnp.float64, seed: int = 0):
    arm = _arm(offset)
    friction, fparams = sc.friction_parts(sc.scenario("friction"), arm)
    coef = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), arm_coefficients(arm))
    fparams = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), fparams)
    r = np.random.default_rng(seed)
    q, qd = r.uniform(-3, 3, 2), r.uniform(-4, 4, 2)
    tau = r.uniform(-5, 5, 2)
    return friction, coef, fparams, *(jnp.asarray(x, dtype) for x in (q, qd, tau))


def _generic(friction):
    """The plant step as the loop wrote it before: JAX differentiates it."""
    def step(coef, fparams, q, qd, tau):
        p = integrate(lambda a, w: accelerations(coef, a, w, tau - friction(fparams, w)),
                      PlantState(q, qd), H, "rk4", 1)
        return p.q, p.qd
    return step


def _adjoint(friction):
    def step(coef, fparams, q, qd, tau):
        return rk4_step(friction, coef, fparams, q, qd, tau, H)
    return step


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
@pytest.mark.parametrize("offset", [False, True])
def test_values_are_those_of_the_generic_rk4_step(offset, dtype):
    friction, *args = _inputs(offset, dtype)
    for a, b in zip(_generic(friction)(*args), _adjoint(friction)(*args), strict=True):
        assert a.dtype == b.dtype == dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("offset", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vjp_matches_jax_autodiff_for_every_input(offset, seed):
    friction, *args = _inputs(offset, seed=seed)
    ct = (jnp.array([0.3, -2.0]), jnp.array([1.5, 0.25]))
    want = jax.vjp(_generic(friction), *args)[1](ct)
    got = jax.vjp(_adjoint(friction), *args)[1](ct)
    leaves = list(zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(got),
                      strict=True))
    assert len(leaves) == 8 + len(args[1]) + 3  # coefficients, friction, q, qd, tau
    for w, g in leaves:
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-12, atol=1e-15)


def test_gradient_matches_central_differences():
    friction, coef, fparams, q, qd, tau = _inputs(True, seed=3)
    w = jnp.array([0.7, -1.1, 0.4, 2.0])

    def scalar(x):  # x = (q, qd, tau) flattened
        qn, qdn = rk4_step(friction, coef, fparams, x[:2], x[2:4], x[4:], H)
        return jnp.dot(w, jnp.concatenate([qn, qdn]))

    x0 = jnp.concatenate([q, qd, tau])
    g = np.asarray(jax.grad(scalar)(x0))
    eps = 1e-6
    fd = [(scalar(x0.at[i].add(eps)) - scalar(x0.at[i].add(-eps))) / (2 * eps)
          for i in range(6)]
    np.testing.assert_allclose(g, np.asarray(fd), rtol=1e-7, atol=1e-10)


def test_vmapped_lanes_with_shared_coefficients():
    friction, coef, fparams, q, qd, tau = _inputs(False)
    qs = q + jnp.linspace(-0.5, 0.5, 5)[:, None]

    def loss(step):
        def f(coef, qs):
            qn, qdn = jax.vmap(lambda a: step(coef, fparams, a, qd, tau))(qs)
            return jnp.sum(qn**2) + jnp.sum(jnp.sin(qdn))
        return jax.jit(jax.grad(f, argnums=(0, 1)))(coef, qs)

    for w, g in zip(jax.tree_util.tree_leaves(loss(_generic(friction))),
                    jax.tree_util.tree_leaves(loss(_adjoint(friction))), strict=True):
        assert np.shape(w) == np.shape(g)
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-12, atol=1e-15)


def _rollout_setting():
    arm = _arm(True)
    ref = lj.octagon_reference(arm, plan=lj.OctagonPlan(approach_time=0.2, segment_time=0.1,
                                                        hold_time=0.0))
    red = lj.Reducer(lambda c: 0.0,
                     lambda acc, r: (acc + jnp.sum((r.q - r.q_r) ** 2) + 1e-6 * jnp.sum(r.u**2),
                                     None),
                     lambda acc, outs, c: acc)
    return arm, ref, red, sc.scenario("friction")


def test_rollout_gradient_agrees_with_autodiff_and_forward_mode():
    arm, ref, red, s = _rollout_setting()
    gains = lj.paper_gains()[0]
    names = ("payload", "viscous", "coulomb", "tau_offset")

    def loss(wc, arm_vals, remat, adjoint=None):
        a = arm._replace(**dict(zip(names, arm_vals, strict=True)))
        return lj.run_loop(a, gains._replace(wc=wc), ref, s, red, dt=H, remat=remat,
                           adjoint=adjoint)

    x = (jnp.asarray(gains.wc, float), [jnp.asarray(getattr(arm, k), float) for k in names])
    hand = jax.jit(jax.grad(lambda wc, v: loss(wc, v, True), argnums=(0, 1)))(*x)
    auto = jax.jit(jax.grad(lambda wc, v: loss(wc, v, True, False), argnums=(0, 1)))(*x)
    fwd = jax.jit(jax.jacfwd(lambda wc, v: loss(wc, v, False), argnums=(0, 1)))(*x)
    for h, a, f in zip(*(jax.tree_util.tree_leaves(t) for t in (hand, auto, fwd)), strict=True):
        assert np.all(np.isfinite(h)) and np.max(np.abs(h)) > 0
        np.testing.assert_allclose(np.asarray(h), np.asarray(a), rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(np.asarray(h), np.asarray(f), rtol=1e-9, atol=1e-14)
