import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj

ARM = lj.ArmParams()
Q = np.random.default_rng(2).uniform(-np.pi, np.pi, (50, 2))


def test_hanging_pose_is_point_a():
    np.testing.assert_allclose(lj.forward_kinematics(ARM, np.zeros(2)), [0.0, -0.5], atol=1e-15)


def test_jacobian_is_derivative_of_forward_kinematics():
    auto = jax.vmap(jax.jacfwd(lambda q: lj.forward_kinematics(ARM, q)))(Q)
    np.testing.assert_allclose(lj.jacobian(ARM, Q), auto, atol=1e-12)


def test_jacobian_dot_and_eq10_acceleration_identity():
    rng = np.random.default_rng(3)
    qd, qdd = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))

    def path(t, q, qd, qdd):
        return lj.forward_kinematics(ARM, q + t * qd + 0.5 * t**2 * qdd)

    acc = jax.vmap(jax.grad(lambda t, *a: path(t, *a)[0]), (None, 0, 0, 0))
    accy = jax.vmap(jax.grad(lambda t, *a: path(t, *a)[1]), (None, 0, 0, 0))
    second_x = jax.vmap(jax.grad(lambda t, q, v, a: acc(t, q[None], v[None], a[None])[0]),
                        (None, 0, 0, 0))(0.0, Q, qd, qdd)
    second_y = jax.vmap(jax.grad(lambda t, q, v, a: accy(t, q[None], v[None], a[None])[0]),
                        (None, 0, 0, 0))(0.0, Q, qd, qdd)
    J, Jd = lj.jacobian(ARM, Q), lj.jacobian_dot(ARM, Q, qd)
    pred = jnp.einsum("nij,nj->ni", J, qdd) + jnp.einsum("nij,nj->ni", Jd, qd)
    np.testing.assert_allclose(pred[:, 0], second_x, atol=1e-12)
    np.testing.assert_allclose(pred[:, 1], second_y, atol=1e-12)


def test_determinant_eq13_and_singularity_measure():
    J = np.asarray(lj.jacobian(ARM, Q))
    np.testing.assert_allclose(np.linalg.det(J), lj.jacobian_det(ARM, Q), atol=1e-14)
    assert float(lj.manipulability(ARM, np.array([0.3, 0.0]))) == 0.0
    assert float(lj.manipulability(ARM, np.array([0.3, np.pi / 2]))) == pytest.approx(1.0)


@pytest.mark.parametrize("elbow", [1, -1])
def test_inverse_kinematics_round_trip_both_branches(elbow):
    q = Q.copy()
    q[:, 1] = elbow * np.abs(q[:, 1]) * 0.98 + elbow * 0.01
    p = lj.forward_kinematics(ARM, q)
    back = lj.inverse_kinematics(ARM, p, elbow=elbow)
    np.testing.assert_allclose(lj.forward_kinematics(ARM, back), p, atol=1e-12)
    wrapped = np.angle(np.exp(1j * (np.asarray(back) - q)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-7)


def test_inverse_kinematics_past_the_reach_is_nan_unless_clipped():
    """A position 1e-12 m beyond full stretch (round-off of a path on the boundary): NaN, or
    with ``clip`` the stretched arm pointing at it (theta2 = 0, theta1 its bearing)."""
    reach = float(ARM.l1 + ARM.l2)
    p = np.array([np.sin(0.4), -np.cos(0.4)]) * (reach + 1e-12)
    assert np.all(np.isnan(np.asarray(lj.inverse_kinematics(ARM, p))))
    q = np.asarray(lj.inverse_kinematics(ARM, p, clip=True))
    np.testing.assert_allclose(q, [0.4, 0.0], atol=1e-12)
    inside = lj.forward_kinematics(ARM, np.array([0.3, 1.1]))
    np.testing.assert_array_equal(lj.inverse_kinematics(ARM, inside, clip=True),
                                  lj.inverse_kinematics(ARM, inside))


def test_kinematics_gradient_in_link_length_matches_differences():
    """jax.grad of the end-effector position with respect to l2 equals central differences
    (and is the unit vector along link 2, which is what l2 scales)."""
    q = np.array([0.2, 1.0])
    x = lambda l2: lj.forward_kinematics(ARM._replace(l2=l2), q)  # noqa: E731
    g = np.asarray(jax.jacfwd(x)(0.2))
    h = 1e-6
    fd = (np.asarray(x(0.2 + h)) - np.asarray(x(0.2 - h))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    assert np.linalg.norm(g) == pytest.approx(1.0, rel=1e-9)
