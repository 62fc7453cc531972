"""The loop models against independent computations: scipy's zero-order hold of the double
integrator, and the controller's state space evaluated directly (z I - A)^-1 rather than
through the delta-operator polynomials."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from ladrc_jax.loop_models import controller_ss, frequency_response, joint_loop, plant_ss
from ladrc_jax.params import LADRCGains, PIDGains


def _ss_response(sys, z):
    A, B, C, D = (np.asarray(m, float) for m in sys)
    return np.array([C @ np.linalg.solve(zk * np.eye(len(A)) - A, B) + D for zk in z])


def test_exact_plant_is_scipys_zero_order_hold():
    b, dt = 7.3, 1e-3
    Ad, Bd, *_ = cont2discrete((np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [b]]),
                                np.array([[1.0, 0.0]]), np.array([[0.0]])), dt, "zoh")
    sys = plant_ss(b, dt, "exact")
    np.testing.assert_allclose(np.asarray(sys.A), Ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(sys.B), Bd[:, 0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("gains", [LADRCGains(20.0, 100.0, 8.0), PIDGains(90.0, 40.0, 6.0)])
@pytest.mark.parametrize("eso", ["zoh", "euler_delayed"])
def test_delta_polynomials_give_the_state_space_response(gains, eso):
    b, dt = 9.0, 1e-3
    omega = np.geomspace(0.5, 0.9 * np.pi / dt, 9)
    loop = joint_loop(gains, 0, b, dt, eso=eso)
    resp = frequency_response(loop, omega)
    z = np.exp(1j * omega * dt)
    C = _ss_response(controller_ss(gains, 0, dt, eso), z)
    P = _ss_response(plant_ss(b, dt, "exact"), z)
    np.testing.assert_allclose(np.asarray(resp["C"]), C, rtol=1e-7)
    np.testing.assert_allclose(np.asarray(resp["P"]), P, rtol=1e-7)
    np.testing.assert_allclose(np.asarray(resp["S"]), 1 / (1 - C * P), rtol=1e-6)
