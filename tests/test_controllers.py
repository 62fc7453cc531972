import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.controllers import make_controller


def _no_limit(u):
    return u, jnp.zeros(u.shape, bool)


def _limit(umax):
    def act(u):
        return jnp.clip(u, -umax, umax), jnp.abs(u) >= umax
    return act


def test_ladrc_law_eq23():
    g = lj.LADRCGains(wc=jnp.array([35.0, 30.0]), wo=jnp.array([500.0, 500.0]),
                      b0=jnp.array([20.0, 55.0]))
    z = jnp.array([[0.1, 0.2, 3.0], [-0.1, 0.5, -2.0]])
    ref = (jnp.array([0.12, -0.05]), jnp.array([0.3, 0.4]), jnp.array([1.0, -1.0]))
    want = [(1.0 + 35**2 * 0.02 + 70 * 0.1 - 3.0) / 20, (-1.0 + 900 * 0.05 + 60 * -0.1 + 2.0) / 55]
    np.testing.assert_allclose(lj.ladrc_law(g, z, ref), want, rtol=1e-12)


@pytest.mark.parametrize("eso", ["zoh", "euler", "euler_delayed"])
def test_ladrc_observer_sees_the_applied_torque(eso):
    lad, _ = lj.paper_gains()
    ctrl = lj.ladrc(1e-3, eso)
    params, state = ctrl.init(lad, jnp.zeros(2))
    ref = (jnp.array([0.5, 0.5]), jnp.zeros(2), jnp.zeros(2))
    state, u, _ = ctrl.step(params, state, jnp.zeros(2), ref, _limit(0.2))
    assert np.all(np.abs(np.asarray(u)) <= 0.2 + 1e-15)
    state, _, _ = ctrl.step(params, state, jnp.zeros(2), ref, _limit(0.2))
    np.testing.assert_allclose(state.u, u)  # the stored (fed back) torque is the saturated one


def test_pid_matches_hand_computed_first_steps():
    pid = lj.PIDGains(kp=jnp.array([300.0, 150.0]), ki=jnp.array([50.0, 40.0]),
                      kd=jnp.array([0.5, 0.5]), tf=jnp.array([0.002, 0.002]))
    dt = 1e-3
    ctrl = lj.pid(dt)
    params, state = ctrl.init(pid, jnp.zeros(2))
    ref = (jnp.array([0.01, -0.02]), jnp.zeros(2), jnp.zeros(2))
    y = jnp.array([0.001, 0.0])
    state, u, est = ctrl.step(params, state, y, ref, _no_limit)
    e = np.array([0.009, -0.02])
    deriv = (1e-3 / 3e-3) * np.array([1.0, 0.0])  # filtered (y - y_prev)/dt
    want = np.array([300, 150]) * e + np.array([50, 40]) * e * dt - 0.5 * deriv
    np.testing.assert_allclose(u, want, rtol=1e-12)
    np.testing.assert_allclose(est, 0.0)


def test_pid_integrator_clamps_while_saturated():
    _, pid = lj.paper_gains()
    ctrl = lj.pid(1e-3)
    params, state = ctrl.init(pid, jnp.zeros(2))
    ref = (jnp.array([1.0, 1.0]), jnp.zeros(2), jnp.zeros(2))
    for _ in range(50):
        state, u, _ = ctrl.step(params, state, jnp.zeros(2), ref, _limit(1.0))
    np.testing.assert_allclose(state.integral, 0.0)  # clamped from the first step
    np.testing.assert_allclose(u, 1.0)
    free = ctrl.init(pid, jnp.zeros(2))[1]
    for _ in range(50):
        free, _, _ = ctrl.step(params, free, jnp.zeros(2), ref, _no_limit)
    np.testing.assert_allclose(free.integral, 50 * 1e-3)


def test_make_controller_dispatches_on_gains_type():
    lad, pid = lj.paper_gains()
    y0 = jnp.array([0.1, -0.2])
    _, lad_state = make_controller(lad, 1e-3).init(lad, y0)
    _, pid_state = make_controller(pid, 1e-3).init(pid, y0)
    assert isinstance(lad_state, lj.LADRCState) and isinstance(pid_state, lj.PIDState)
    np.testing.assert_allclose(lad_state.z[:, 0], y0)  # the observer starts at the sample
    with pytest.raises(TypeError, match="LADRCGains, PIDGains or ReplayTorques"):
        make_controller((1.0, 2.0), 1e-3)


def test_replay_controller_plays_the_logged_rows_through_the_actuator():
    u_log = jnp.array([[0.5, -3.0], [2.5, 1.0], [-0.1, 0.2]])
    ctrl = make_controller(lj.ReplayTorques(u_log), 1e-3)
    params, k = ctrl.init(lj.ReplayTorques(u_log), jnp.zeros(2))
    played = []
    for _ in range(3):  # measurement and reference are ignored
        k, u, z = ctrl.step(params, k, jnp.ones(2), None, lambda c: (jnp.clip(c, -2, 2), False))
        played.append(u)
        assert z.shape == (2, 3) and not np.any(np.asarray(z))
    np.testing.assert_array_equal(np.stack(played), np.clip(np.asarray(u_log), -2, 2))
    assert int(k) == 3
