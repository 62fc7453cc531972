"""The regressor reproduces the model's inverse dynamics, and its columns are independent."""

import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.dynamics import accelerations
from ladrc_jax.regressor import PARAM_NAMES, coefficients, regressor, true_parameters

ARMS = [
    lj.ArmParams(),
    lj.ArmParams(m1=1.3, m2=0.4, l1=0.35, l2=0.25, armature=(0.01, 0.002)),
]


@pytest.mark.parametrize("arm", ARMS)
def test_regressor_times_parameters_is_inverse_dynamics(arm):
    rng = np.random.default_rng(0)
    q, qd, qdd = (rng.uniform(-3, 3, (50, 2)) for _ in range(3))
    visc, coul, off, v = (
        np.array([0.03, 0.01]),
        np.array([0.08, 0.02]),
        np.array([0.1, -0.05]),
        0.02,
    )
    pi = true_parameters(arm, visc, coul, off)
    M = np.asarray(lj.mass_matrix(arm, q))
    tau = (
        np.einsum("nij,nj->ni", M, qdd)
        + np.asarray(lj.bias_forces(arm, q, qd))
        + visc * qd
        + coul * np.tanh(qd / v)
        - off
    )
    Y = np.asarray(regressor(q, qd, qdd, v))
    assert Y.shape == (50, 2, len(PARAM_NAMES))
    np.testing.assert_allclose(Y @ pi, tau, rtol=1e-12, atol=1e-12)


def test_coefficients_give_the_model_forward_dynamics():
    arm = ARMS[1]
    rng = np.random.default_rng(1)
    q, qd, tau = (rng.uniform(-2, 2, (20, 2)) for _ in range(3))
    qdd = accelerations(coefficients(true_parameters(arm)), q, qd, tau)
    np.testing.assert_allclose(qdd, lj.forward_dynamics(arm, q, qd, tau), rtol=1e-12)


def test_columns_are_independent_on_generic_motion():
    rng = np.random.default_rng(2)
    q, qd, qdd = (rng.uniform(-2, 2, (200, 2)) for _ in range(3))
    Y = np.asarray(regressor(q, qd, qdd)).reshape(-1, len(PARAM_NAMES))
    assert np.linalg.matrix_rank(Y) == len(PARAM_NAMES)
