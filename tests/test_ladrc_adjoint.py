"""The LADRC observer update's and control law's hand-written adjoints against JAX's own
derivative and central differences; forward mode through them is refused (float64,
tests/conftest.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import controllers, ladrc_adjoint, observer

H = 1e-3


def _eso_inputs(seed: int, shared: bool = False):
    """(mats, z, u, y) for 2 joints; ``shared``: one matrix set for both joints and one
    torque, broadcast against the estimates."""
    r = np.random.default_rng(seed)
    lead = () if shared else (2,)
    mats = (r.normal(size=lead + (3, 3)), r.normal(size=lead + (3,)), r.normal(size=lead + (3,)))
    z, u, y = r.normal(size=(2, 3)), r.normal(size=() if shared else (2,)), r.normal(size=(2,))
    return jax.tree_util.tree_map(jnp.asarray, (mats, z, u, y))


def _law_inputs(seed: int):
    r = np.random.default_rng(seed)
    wc, b0 = r.uniform(10, 40, 2), r.uniform(10, 60, 2)
    z = r.normal(size=(2, 3))
    ref = tuple(r.normal(size=2) for _ in range(3))
    return jax.tree_util.tree_map(jnp.asarray, (wc, b0, z, ref))


def _vjps(hand, auto, args, seed: int):
    """Both functions' values and VJPs at ``args`` for one random output cotangent (one
    compiled program)."""
    shape = jax.eval_shape(auto, *args).shape
    ct = jnp.asarray(np.random.default_rng(seed + 100).normal(size=shape))

    @jax.jit
    def both(*args):
        out_h, vjp_h = jax.vjp(hand, *args)
        out_a, vjp_a = jax.vjp(auto, *args)
        return (out_h, out_a), (vjp_h(ct), vjp_a(ct))

    return both(*args)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("shared", [False, True])
def test_eso_update_vjp_matches_jax_autodiff(seed, shared):
    args = _eso_inputs(seed, shared)
    (out_h, out_a), (g_h, g_a) = _vjps(ladrc_adjoint.eso_update, observer.eso_update, args, seed)
    assert np.array_equal(np.asarray(out_h), np.asarray(out_a))
    for h, a in zip(jax.tree_util.tree_leaves(g_h), jax.tree_util.tree_leaves(g_a), strict=True):
        assert h.shape == a.shape
        np.testing.assert_allclose(np.asarray(h), np.asarray(a), rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_law_vjp_matches_jax_autodiff(seed):
    def auto(wc, b0, z, ref):
        return controllers.ladrc_law(lj.LADRCGains(wc, jnp.ones(2), b0), z, ref)

    args = _law_inputs(seed)
    (out_h, out_a), (g_h, g_a) = _vjps(ladrc_adjoint.ladrc_law, auto, args, seed)
    assert np.array_equal(np.asarray(out_h), np.asarray(out_a))
    for h, a in zip(jax.tree_util.tree_leaves(g_h), jax.tree_util.tree_leaves(g_a), strict=True):
        assert h.shape == a.shape and np.max(np.abs(a)) > 0
        np.testing.assert_allclose(np.asarray(h), np.asarray(a), rtol=1e-13, atol=1e-14)


def test_gradients_match_central_differences():
    """The derivatives with respect to a scale of the estimate and wc_1 of a weighted sum
    of one observer update followed by the law."""
    (mats, z, u, y), (wc, b0, _, ref) = _eso_inputs(3), _law_inputs(3)
    w = jnp.asarray([0.7, -1.3])

    def f(x):
        z_new = ladrc_adjoint.eso_update(mats, z * x[0], u, y)
        return jnp.sum(w * ladrc_adjoint.ladrc_law(wc.at[0].set(x[1]), b0, z_new, ref))

    x = jnp.asarray([1.1, 25.0])
    g = jax.grad(f)(x)
    eps = 1e-6
    fd = [(f(x.at[i].add(eps)) - f(x.at[i].add(-eps))) / (2 * eps) for i in range(2)]
    np.testing.assert_allclose(np.asarray(g), np.asarray(fd), rtol=1e-7)


@pytest.mark.parametrize("eso", ["zoh", "euler", "euler_delayed"])
def test_rollout_gradient_agrees_with_autodiff(eso):
    """A short saturating rollout (every observer form): the gradient with respect to all
    the LADRC gains with the adjoints and with JAX's derivatives (forward mode agrees with
    both: tests/test_rk4_adjoint.py, whose rollouts use these adjoints too); float64 rounding
    over the run leaves 1e-10 of relative difference."""
    arm = lj.ArmParams(payload=0.4)
    ref = lj.octagon_reference(arm, plan=lj.OctagonPlan(approach_time=0.2, segment_time=0.1,
                                                        hold_time=0.0))
    s = lj.scenario("saturated")
    red = lj.Reducer(lambda c: 0.0,
                     lambda acc, r: (acc + jnp.sum((r.q - r.q_r) ** 2) + 1e-6 * jnp.sum(r.u**2),
                                     None),
                     lambda acc, outs, c: acc)
    gains = lj.paper_gains()[0]
    options = lj.LoopOptions(eso=eso)

    def loss(x, remat, adjoint=None):
        g = gains._replace(wc=x[0], wo=x[1], b0=x[2])
        return lj.run_loop(arm, g, ref, s, red, dt=H, options=options, remat=remat,
                           adjoint=adjoint)

    x = jnp.stack([jnp.asarray(gains.wc), jnp.asarray(gains.wo), jnp.asarray(gains.b0)])
    hand = jax.jit(jax.grad(lambda x: loss(x, True)))(x)
    auto = jax.jit(jax.grad(lambda x: loss(x, True, False)))(x)
    assert np.all(np.isfinite(hand)) and np.all(np.asarray(hand) != 0)
    np.testing.assert_allclose(np.asarray(hand), np.asarray(auto), rtol=1e-9)


def test_forward_mode_is_refused():
    args = _eso_inputs(0)
    with pytest.raises(TypeError):
        jax.jvp(ladrc_adjoint.eso_update, args, jax.tree_util.tree_map(jnp.ones_like, args))
