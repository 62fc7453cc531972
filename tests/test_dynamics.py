"""The model of eq. (1)-(2) against an independent Lagrangian derivation and invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.loop import PlantState, integrate

ARMS = [lj.ArmParams(), lj.ArmParams(payload=1.5), lj.ArmParams(armature=(0.0, 0.0)),
        lj.ArmParams(m1=1.3, m2=0.4, l1=0.35, l2=0.25, payload=0.3, armature=(0.01, 0.002))]


def _lagrangian_parts(arm):
    """Kinetic and potential energy built from link geometry, not from eq. (2)."""
    l1, l2, m1, m2, mp, g = arm.l1, arm.l2, arm.m1, arm.m2, arm.payload, arm.g

    def points(q):
        t1, t12 = q[0], q[0] + q[1]
        elbow = jnp.array([l1 * jnp.sin(t1), -l1 * jnp.cos(t1)])
        c1 = elbow / 2
        c2 = elbow + jnp.array([l2 * jnp.sin(t12), -l2 * jnp.cos(t12)]) / 2
        tip = elbow + jnp.array([l2 * jnp.sin(t12), -l2 * jnp.cos(t12)])
        return c1, c2, tip

    def kinetic(q, qd):
        _, (v1, v2, vt) = jax.jvp(points, (q,), (qd,))
        w1, w12 = qd[0], qd[0] + qd[1]
        rot = m1 * l1**2 / 12 * w1**2 + m2 * l2**2 / 12 * w12**2
        trans = m1 * v1 @ v1 + m2 * v2 @ v2 + mp * vt @ vt
        arma = arm.armature[0] * qd[0] ** 2 + arm.armature[1] * qd[1] ** 2
        return 0.5 * (rot + trans + arma)

    def potential(q):
        c1, c2, tip = points(q)
        return g * (m1 * c1[1] + m2 * c2[1] + mp * tip[1])

    return kinetic, potential


def _lagrange_qdd(arm, q, qd, tau):
    kinetic, potential = _lagrangian_parts(arm)
    M = jax.hessian(kinetic, argnums=1)(q, qd)
    dT_dqd = jax.grad(kinetic, argnums=1)
    coriolis = jax.jacfwd(dT_dqd, argnums=0)(q, qd) @ qd
    rhs = tau - coriolis + jax.grad(kinetic, argnums=0)(q, qd) - jax.grad(potential)(q)
    return jnp.linalg.solve(M, rhs), M


@pytest.mark.parametrize("arm", ARMS)
def test_equations_of_motion_match_lagrangian(arm):
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-3, 3, (20, 2)), rng.uniform(-4, 4, (20, 2))
    tau = rng.uniform(-2, 2, (20, 2))
    qdd_ref, M_ref = jax.jit(jax.vmap(lambda *a: _lagrange_qdd(arm, *a)))(q, qd, tau)
    np.testing.assert_allclose(lj.mass_matrix(arm, q), M_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(lj.forward_dynamics(arm, q, qd, tau), qdd_ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("arm", ARMS)
def test_mass_matrix_symmetric_positive_definite_and_inverse(arm):
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, (200, 2))
    M = np.asarray(lj.mass_matrix(arm, q))
    np.testing.assert_allclose(M, np.swapaxes(M, -1, -2))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    Minv = np.asarray(lj.inverse_mass_matrix(arm, q))
    np.testing.assert_allclose(M @ Minv, np.broadcast_to(np.eye(2), M.shape), atol=1e-10)
    np.testing.assert_allclose(lj.input_gains(arm, q), np.diagonal(Minv, axis1=-2, axis2=-1))


def test_bias_forces_are_gravity_at_rest_and_vanish_hanging():
    arm = lj.ArmParams(payload=0.7)
    q = np.array([0.4, -0.9])
    _, potential = _lagrangian_parts(arm)
    np.testing.assert_allclose(lj.bias_forces(arm, q, np.zeros(2)), jax.grad(potential)(q))
    np.testing.assert_allclose(lj.bias_forces(arm, np.zeros(2), np.zeros(2)), 0.0, atol=1e-15)


def _roll(arm, q0, qd0, dt, steps, method="rk4"):
    def accel(q, qd):
        return lj.forward_dynamics(arm, q, qd, jnp.zeros(2))

    def body(s, _):
        return integrate(accel, s, dt, method, 1), None

    return jax.lax.scan(body, PlantState(jnp.asarray(q0), jnp.asarray(qd0)), None, steps)[0]


@pytest.mark.parametrize("arm", ARMS[:2])
def test_energy_is_conserved_without_torque(arm):
    q0, qd0 = np.array([1.2, -0.7]), np.array([0.5, 2.0])
    e0 = float(lj.total_energy(arm, q0, qd0))
    end = _roll(arm, q0, qd0, 1e-4, 20000)
    e1 = float(lj.total_energy(arm, end.q, end.qd))
    scale = float(lj.kinetic_energy(arm, q0, qd0)) + abs(e0)
    assert abs(e1 - e0) / scale < 1e-9


def test_energy_drifts_under_explicit_euler():
    """Explicit Euler adds energy to this conservative system; RK4 at the same dt does not."""
    arm = lj.ArmParams()
    q0, qd0 = np.array([1.2, -0.7]), np.array([0.5, 2.0])
    e0 = float(lj.total_energy(arm, q0, qd0))
    eul = _roll(arm, q0, qd0, 1e-3, 2000, "euler")
    rk4 = _roll(arm, q0, qd0, 1e-3, 2000, "rk4")
    de_euler = float(lj.total_energy(arm, eul.q, eul.qd)) - e0
    de_rk4 = abs(float(lj.total_energy(arm, rk4.q, rk4.qd)) - e0)
    assert de_euler > 100 * de_rk4 > 0


@pytest.mark.parametrize("method,order", [("rk4", 4.0), ("euler", 1.0), ("semi_implicit", 1.0)])
def test_measured_convergence_order(method, order):
    arm = lj.ArmParams(armature=(0.0, 0.0))
    q0, qd0, T = np.array([1.0, 0.5]), np.array([0.0, 1.0]), 0.4
    exact = _roll(arm, q0, qd0, T / 8000, 8000, "rk4")
    dts = T / np.array([100, 200, 400, 800]) if method == "rk4" else T / np.array([400, 800,
                                                                                   1600, 3200])
    errs = [float(jnp.max(jnp.abs(_roll(arm, q0, qd0, h, int(round(T / h)), method).q - exact.q)))
            for h in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.15, (slope, errs)


def _lagrangian_base(arm):
    """(m11, m11_c, m12, m22, a4, a5) of the unloaded ``arm`` read off the Lagrangian model:
    M(theta2 = +-pi/2) gives the constant parts, M(0) - M(pi/2) the cos(theta2) ones, and the
    gravity torque at theta1 = pi/2 (theta2 = 0 / -pi/2) gives a4 + a5 and a4."""
    unloaded = arm._replace(payload=0.0)
    kinetic, potential = _lagrangian_parts(unloaded)
    mass = jax.jit(jax.hessian(kinetic, argnums=1))
    gravity = jax.jit(jax.grad(potential))
    z = jnp.zeros(2)
    m90, m0 = mass(jnp.array([0.0, np.pi / 2]), z), mass(jnp.zeros(2), z)
    g_straight = gravity(jnp.array([np.pi / 2, 0.0]))
    g_bent = gravity(jnp.array([np.pi / 2, -np.pi / 2]))
    a5, a4 = g_straight[1], g_bent[0]
    return np.array([m90[0, 0], m0[0, 0] - m90[0, 0], m90[0, 1], m90[1, 1], a4, a5])


@pytest.mark.parametrize("arm", ARMS[2:])
def test_base_coefficients_replace_the_rod_model(arm):
    """An arm given by its base coefficients (read off an independent Lagrangian model, the
    rod masses then set to nonsense) moves like the rod arm, payload added on top."""
    base = _lagrangian_base(arm)
    np.testing.assert_allclose(lj.base_coefficients(arm), base, rtol=1e-12, atol=1e-15)
    loaded = arm._replace(payload=0.4)
    by_base = loaded._replace(base=tuple(base), m1=9.0, m2=7.0, armature=(1.0, 2.0))
    rng = np.random.default_rng(3)
    q, qd, tau = rng.uniform(-3, 3, (20, 2)), rng.uniform(-4, 4, (20, 2)), rng.uniform(-2, 2,
                                                                                      (20, 2))
    qdd_ref, M_ref = jax.jit(jax.vmap(lambda *a: _lagrange_qdd(loaded, *a)))(q, qd, tau)
    np.testing.assert_allclose(lj.mass_matrix(by_base, q), M_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(lj.forward_dynamics(by_base, q, qd, tau), qdd_ref, rtol=1e-9,
                               atol=1e-9)
    np.testing.assert_allclose(lj.potential_energy(by_base, q), lj.potential_energy(loaded, q),
                               rtol=1e-12)
