import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.observer import discrete_eso, eso_update, zoh_observer_gain


def _charpoly(M):
    return np.poly(np.asarray(M))


@pytest.mark.parametrize("wo,dt", [(500.0, 1e-3), (50.0, 1e-3), (200.0, 2e-3)])
def test_zoh_observer_poles_at_exp_minus_wo_dt(wo, dt):
    Phi, _, _ = discrete_eso(wo, 20.0, dt, "zoh")
    beta = np.exp(-wo * dt)
    np.testing.assert_allclose(_charpoly(Phi), np.poly([beta] * 3), atol=1e-12)


@pytest.mark.parametrize("method", ["euler", "euler_delayed"])
def test_euler_observer_poles_at_one_minus_wo_dt(method):
    wo, dt = 500.0, 1e-3
    Phi, Gu, Gy = discrete_eso(wo, 20.0, dt, method)
    np.testing.assert_allclose(_charpoly(Phi), np.poly([1 - wo * dt] * 3), atol=1e-12)
    np.testing.assert_allclose(Gy, dt * np.array([3 * wo, 3 * wo**2, wo**3]))
    np.testing.assert_allclose(Gu, [0.0, dt * 20.0, 0.0])


def test_continuous_observer_polynomial_is_wo_cubed():
    A_LC, _, L = lj.continuous_eso(300.0, 1.0)
    np.testing.assert_allclose(_charpoly(A_LC), np.poly([-300.0] * 3), rtol=1e-10)
    np.testing.assert_allclose(L, [900.0, 3 * 300.0**2, 300.0**3])


def test_per_joint_matrices_are_each_joints_own():
    """Batched over joints, each joint gets the matrices of its own (wo, b0): the same as a
    call for that joint alone, with its poles at exp(-wo_j T)."""
    wo, b0 = np.array([500.0, 200.0]), np.array([20.0, 55.0])
    Phi, Gu, Gy = discrete_eso(jnp.asarray(wo), jnp.asarray(b0), 1e-3, "zoh")
    assert Phi.shape == (2, 3, 3) and Gu.shape == (2, 3) and Gy.shape == (2, 3)
    for j in range(2):
        one = discrete_eso(wo[j], b0[j], 1e-3, "zoh")
        for batched, single in zip((Phi, Gu, Gy), one, strict=True):
            np.testing.assert_allclose(batched[j], single, rtol=1e-12, atol=1e-15)
        beta = np.exp(-wo[j] * 1e-3)
        np.testing.assert_allclose(_charpoly(Phi[j]), np.poly([beta] * 3), atol=1e-12)
    with pytest.raises(ValueError, match="eso='rk4'"):
        discrete_eso(500.0, 20.0, 1e-3, "rk4")


@pytest.mark.parametrize("method", ["zoh", "euler"])
def test_observer_recovers_state_and_constant_disturbance(method):
    """Double integrator y'' = f + b0 u with constant f and a known input: z -> (y, y', f)."""
    dt, b0, f, wo = 1e-3, 20.0, -3.0, 200.0
    mats = discrete_eso(jnp.array([wo]), jnp.array([b0]), dt, method)
    t = np.arange(2000) * dt
    u = np.sin(3 * t)
    # exact ZOH solution of the double integrator
    y, v = np.zeros(len(t)), np.zeros(len(t))
    for k in range(len(t) - 1):
        acc = f + b0 * u[k]
        y[k + 1] = y[k] + dt * v[k] + 0.5 * dt**2 * acc
        v[k + 1] = v[k] + dt * acc

    def step(carry, inp):
        z, u_prev = carry
        yk, uk = inp
        z = eso_update(mats, z, u_prev, yk)
        return (z, uk), z

    _, zs = jax.lax.scan(step, (jnp.zeros((1, 3)), jnp.zeros(1)),
                         (jnp.asarray(y)[:, None], jnp.asarray(u)[:, None]))
    zs = np.asarray(zs)[:, 0]
    # forward Euler carries an O(dt) bias (its z1 leads y by about one sample, since the
    # innovation compares y_k with z1_{k-1}); the exact ZOH form has none
    if method == "zoh":
        np.testing.assert_allclose(zs[-1, 2], f, rtol=1e-3)
        np.testing.assert_allclose(zs[-500:, 0], y[-500:], atol=1e-6)
    else:
        np.testing.assert_allclose(zs[-1, 2], f, rtol=5e-2)
        np.testing.assert_allclose(zs[-500:-1, 0], y[-499:], atol=2e-5)
    if method == "zoh":  # the exact current observer is exact on this plant
        np.testing.assert_allclose(zs[-500:, 1], v[-500:], atol=1e-6)


INT_CASES = {
    "leso_gains": lambda x: lj.leso_gains(x(500), (x(3), x(3), x(1))),
    "continuous_eso": lambda x: lj.continuous_eso(x(500), x(55)),
    "zoh_observer_gain": lambda x: zoh_observer_gain(x(500), 1e-3),
    "discrete_eso-zoh": lambda x: discrete_eso(x(500), x(55), 1e-3, "zoh"),
    "discrete_eso-euler": lambda x: discrete_eso(x(500), x(55), 1e-3, "euler"),
    "discrete_eso-euler_delayed": lambda x: discrete_eso(x(500), x(55), 1e-3, "euler_delayed"),
    "discrete_eso-per_joint": lambda x: discrete_eso(jnp.array([x(500), x(200)]),
                                                     jnp.array([x(20), x(55)]), 1e-3),
    # a whole-second period, so that dt can be an int too
    "zoh_observer_gain-int_dt": lambda x: zoh_observer_gain(x(2), x(1)),
    "discrete_eso-zoh-int_dt": lambda x: discrete_eso(x(2), x(3), x(1), "zoh"),
    "discrete_eso-euler-int_dt": lambda x: discrete_eso(x(1), x(3), x(1), "euler",
                                                        (x(3), x(3), x(1))),
    "eso_update": lambda x: eso_update(discrete_eso(jnp.array([x(500), x(200)]), x(55), 1e-3),
                                       jnp.array([[x(1), x(2), x(3)], [x(0), x(1), x(0)]]),
                                       jnp.array([x(2), x(1)]), jnp.array([x(1), x(0)])),
}


@pytest.mark.parametrize("name", sorted(INT_CASES))
def test_int_arguments_give_the_float_result(name):
    """Python ints are promoted to the default float dtype, never truncating the matrices."""
    call = INT_CASES[name]
    got, want = jax.tree_util.tree_leaves(call(int)), jax.tree_util.tree_leaves(call(float))
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype == jnp.result_type(float)
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
