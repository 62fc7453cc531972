import jax
import jax.numpy as jnp
import numpy as np

import ladrc_jax as lj


def _traj(err, u=None, diverged=False):
    n = err.shape[0]
    t = jnp.arange(n) * 1e-3
    x_ref = jnp.zeros((n, 2))
    z = jnp.zeros((n, 2))
    u = jnp.ones((n, 2)) if u is None else u
    return lj.Trajectory(t, z, z, z, u, z, jnp.asarray(err), x_ref, z, jnp.zeros((n, 2, 3)), z,
                         jnp.array(diverged), jnp.array(3 if diverged else -1))


def test_metrics_of_a_known_error():
    err = jnp.array([[3e-3, 4e-3], [0.0, 0.0], [-3e-3, -4e-3], [0.0, 0.0]])
    m = lj.tracking_metrics(_traj(err, u=jnp.array([[1.0, -2.0]] * 4)))
    assert set(lj.METRIC_KEYS) <= set(m)
    np.testing.assert_allclose(m["max_error_m"], 5e-3)
    np.testing.assert_allclose(m["rms_error_m"], np.sqrt(2 * 25e-6 / 4))
    np.testing.assert_allclose(m["rms_x_m"], np.sqrt(2 * 9e-6 / 4))
    np.testing.assert_allclose(m["max_y_m"], 4e-3)
    np.testing.assert_allclose(m["iae_m_s"], 2 * 5e-3 * 1e-3)
    np.testing.assert_allclose(m["rms_torque_Nm"], np.sqrt(5.0))
    np.testing.assert_allclose(m["max_torque_Nm"], 2.0)
    assert m["diverged"] is False and m["diverged_time_s"] is None
    np.testing.assert_allclose(lj.tracking_loss(_traj(err)), 2 * 25e-6 / 4)


def test_diverged_run_gives_inf_not_nan_and_zero_gradient():
    err = jnp.full((5, 2), 1e-3)
    m = lj.tracking_metrics(_traj(err, diverged=True))
    assert m["diverged"] is True and m["diverged_time_s"] == 3e-3
    assert all(m[k] == np.inf for k in lj.METRIC_KEYS if k != "diverged")
    g = jax.grad(lambda e: lj.tracking_loss(_traj(e, diverged=True)))(err)
    np.testing.assert_array_equal(g, 0.0)


def test_loss_gradient_is_finite_at_zero_error():
    g = jax.grad(lambda e: lj.metric_arrays(_traj(e))["max_error_m"])(jnp.zeros((4, 2)))
    assert np.all(np.isfinite(np.asarray(g)))


def test_batched_metrics_are_arrays():
    err = jnp.stack([jnp.full((4, 2), 1e-3), jnp.full((4, 2), 2e-3)])
    batch = jax.vmap(lambda e: _traj(e))(err)
    m = lj.tracking_metrics(batch)
    np.testing.assert_allclose(m["rms_error_m"], np.sqrt(2) * np.array([1e-3, 2e-3]))


def test_metrics_are_one_compiled_program():
    """``tracking_metrics`` runs its reductions as one program per trajectory shape, not
    one per operation (a length no other test uses, so that it compiles here)."""
    from helpers import compilations

    err = jnp.asarray(np.random.default_rng(0).normal(size=(37, 2)) * 1e-3)
    traj = _traj(err)
    with compilations() as seen:
        m = lj.tracking_metrics(traj)
    assert seen == ["jit(metric_arrays)"]
    np.testing.assert_allclose(m["rms_error_m"], np.sqrt(np.mean(np.sum(err**2, -1))), rtol=1e-6)
