"""Rigid-body model of the two-link arm, eq. (1)-(2) of the paper.

Joint angles q = (theta1, theta2) in rad, theta1 from the downward vertical, theta2 relative
to link 1; torques in N m. The structure of eq. (1) is kept; a tip payload and reflected
actuator inertia (``ArmParams.armature``) enter through the coefficients a1..a5 and the
diagonal of M. The 2x2 inverse is written in closed form (fast on CPU and under ``vmap``).

Sines and cosines come from ``ladrc_jax.trig.sincos`` (elementwise arithmetic, vectorises on
CPU).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.params import ArmParams
from ladrc_jax.trig import sincos


def inertia_coefficients(arm: ArmParams):
    """Coefficients (a1, a2, a3, a4, a5) of eq. (2), payload included.

    A point mass m_p at the tip adds m_p(l1^2 + l2^2), 2 m_p l1 l2, m_p l2^2, m_p l1 g and
    m_p l2 g respectively (kinetic and potential energy of the tip mass).
    """
    m1, m2, l1, l2, g, mp = arm.m1, arm.m2, arm.l1, arm.l2, arm.g, arm.payload
    a1 = m1 * l1**2 / 3 + m2 * l2**2 / 3 + m2 * l1**2 + mp * (l1**2 + l2**2)
    a2 = m2 * l1 * l2 + 2 * mp * l1 * l2
    a3 = m2 * l2**2 / 3 + mp * l2**2
    a4 = (m1 / 2 + m2) * l1 * g + mp * l1 * g
    a5 = m2 * l2 * g / 2 + mp * l2 * g
    return a1, a2, a3, a4, a5


class ArmCoefficients(NamedTuple):
    """The configuration-independent terms of eq. (1)-(2), payload and armature included.

    M11 = m11 + m11_c cos(theta2), M12 = m12 + m12_c cos(theta2), M22 = m22;
    N1 = -a2 sin(theta2) (w1 w2 + w2^2 / 2), N2 = a2 / 2 sin(theta2) w1^2;
    G1 = a4 sin(theta1) + a5 sin(theta1 + theta2), G2 = a5 sin(theta1 + theta2).
    Computed once per rollout by ``arm_coefficients``; all fields () (kg m^2 or N m).
    """

    m11: jax.Array
    m11_c: jax.Array
    m12: jax.Array
    m12_c: jax.Array
    m22: jax.Array
    a2: jax.Array
    a4: jax.Array
    a5: jax.Array


def arm_coefficients(arm: ArmParams) -> ArmCoefficients:
    """``ArmCoefficients`` of ``arm``: inertia_coefficients plus the armature, or, when
    ``arm.base`` is given, those base coefficients plus the payload's terms."""
    if arm.base is not None:
        p1, p2, p3, p4, p5 = inertia_coefficients(
            arm._replace(m1=0.0 * arm.m1, m2=0.0 * arm.m2))  # the payload's share alone
        m11, m11_c, m12, m22, a4, a5 = (arm.base[i] for i in range(6))
        a2 = m11_c + p2
        return ArmCoefficients(m11=m11 + p1, m11_c=a2, m12=m12 + p3, m12_c=0.5 * a2,
                               m22=m22 + p3, a2=a2, a4=a4 + p4, a5=a5 + p5)
    a1, a2, a3, a4, a5 = inertia_coefficients(arm)
    j1, j2 = arm.armature[0], arm.armature[1]
    return ArmCoefficients(m11=a1 + j1, m11_c=a2, m12=a3, m12_c=0.5 * a2,
                           m22=a3 + j2, a2=a2, a4=a4, a5=a5)


def base_coefficients(arm: ArmParams):
    """The (6,) identifiable coefficients (m11, m11_c, m12, m22, a4, a5) of the unloaded arm.

    ``arm.base`` when given, else the rod model's with the armature (payload left out):
    m11 = a1 + J1, m11_c = a2, m12 = a3, m22 = a3 + J2, a4, a5 (kg m^2 x 4, N m x 2).
    """
    if arm.base is not None:
        return jnp.asarray(arm.base)
    c = arm_coefficients(arm._replace(payload=0.0 * arm.payload))
    return jnp.stack([jnp.asarray(v) for v in (c.m11, c.m11_c, c.m12, c.m22, c.a4, c.a5)])


def _trig(q1, q2):
    """(sin theta1, sin theta2, cos theta2, sin(theta1 + theta2))."""
    s1 = sincos(q1)[0]
    s2, c2 = sincos(q2)
    s12 = sincos(q1 + q2)[0]
    return s1, s2, c2, s12


def _mass_from(c: ArmCoefficients, c2):
    return c.m11 + c.m11_c * c2, c.m12 + c.m12_c * c2, c.m22


def _bias_from(c: ArmCoefficients, s1, s2, s12, w1, w2):
    n1 = -c.a2 * s2 * (w1 * w2 + 0.5 * w2**2)
    n2 = 0.5 * c.a2 * s2 * w1**2
    g12 = c.a5 * s12
    return n1 + c.a4 * s1 + g12, n2 + g12


def _joint_accelerations(c: ArmCoefficients, q1, q2, w1, w2, tau1, tau2):
    """(qdd1, qdd2) (rad/s^2) from each joint's angle, velocity and torque (any common shape)."""
    s1, s2, c2, s12 = _trig(q1, q2)
    m11, m12, m22 = _mass_from(c, c2)
    b1, b2 = _bias_from(c, s1, s2, s12, w1, w2)
    r1, r2 = tau1 - b1, tau2 - b2
    inv_det = 1.0 / (m11 * m22 - m12**2)
    return (m22 * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


def accelerations(c: ArmCoefficients, q, qd, tau):
    """``forward_dynamics`` from precomputed ``ArmCoefficients``.

    Parameters
    ----------
    c : ArmCoefficients
    q, qd, tau : (..., 2) angles (rad), velocities (rad/s), torques (N m).

    Returns
    -------
    (..., 2) accelerations (rad/s^2).
    """
    q, qd, tau = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau)
    qdd = _joint_accelerations(c, q[..., 0], q[..., 1], qd[..., 0], qd[..., 1], tau[..., 0],
                               tau[..., 1])
    return jnp.stack(qdd, axis=-1)


def _mass_entries(arm: ArmParams, q):
    c2 = sincos(q[..., 1])[1]
    m11, m12, m22 = _mass_from(arm_coefficients(arm), c2)
    return m11, m12, m22 + 0.0 * c2


def mass_matrix(arm: ArmParams, q):
    """Inertia matrix M(q) of eq. (1)-(2) plus armature on the diagonal.

    Parameters
    ----------
    arm : ArmParams
    q : (..., 2) joint angles (rad).

    Returns
    -------
    (..., 2, 2) symmetric positive definite matrix (kg m^2).
    """
    m11, m12, m22 = _mass_entries(arm, jnp.asarray(q))
    row1 = jnp.stack([m11, m12], axis=-1)
    row2 = jnp.stack([m12, m22], axis=-1)
    return jnp.stack([row1, row2], axis=-2)


def bias_forces(arm: ArmParams, q, qd):
    """N(q, qd) + G(q) of eq. (1)-(2): Coriolis/centrifugal plus gravity torques (N m).

    Parameters
    ----------
    q, qd : (..., 2) joint angles (rad) and velocities (rad/s).

    Returns
    -------
    (..., 2) torques (N m).
    """
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    s1, s2, _, s12 = _trig(q[..., 0], q[..., 1])
    bias = _bias_from(arm_coefficients(arm), s1, s2, s12, qd[..., 0], qd[..., 1])
    return jnp.stack(bias, axis=-1)


def inverse_mass_matrix(arm: ArmParams, q):
    """Closed-form M(q)^-1, shape (..., 2, 2); det = M11 M22 - M12^2 > 0."""
    m11, m12, m22 = _mass_entries(arm, jnp.asarray(q))
    det = m11 * m22 - m12**2
    row1 = jnp.stack([m22, -m12], axis=-1)
    row2 = jnp.stack([-m12, m11], axis=-1)
    return jnp.stack([row1, row2], axis=-2) / det[..., None, None]


def forward_dynamics(arm: ArmParams, q, qd, tau):
    """Joint accelerations qdd = M^-1 (tau - N - G), with tau = u + d (rad/s^2).

    Parameters
    ----------
    q, qd, tau : (..., 2) angles (rad), velocities (rad/s), torques (N m).

    Returns
    -------
    (..., 2) accelerations (rad/s^2).
    """
    return accelerations(arm_coefficients(arm), q, qd, tau)


def kinetic_energy(arm: ArmParams, q, qd):
    """Kinetic energy 1/2 qd^T M(q) qd (J), shape (...)."""
    m11, m12, m22 = _mass_entries(arm, jnp.asarray(q))
    w1, w2 = qd[..., 0], qd[..., 1]
    return 0.5 * (m11 * w1**2 + 2 * m12 * w1 * w2 + m22 * w2**2)


def potential_energy(arm: ArmParams, q):
    """Gravitational potential energy (J), zero with both links horizontal; shape (...)."""
    c = arm_coefficients(arm)
    a4, a5 = c.a4, c.a5
    q = jnp.asarray(q)
    return -a4 * jnp.cos(q[..., 0]) - a5 * jnp.cos(q[..., 0] + q[..., 1])


def total_energy(arm: ArmParams, q, qd):
    """Kinetic plus potential energy (J), shape (...)."""
    return kinetic_energy(arm, q, qd) + potential_energy(arm, q)


def input_gains(arm: ArmParams, q):
    """True input gains b = diag(M(q)^-1), the quantities b0 estimates; shape (..., 2)."""
    m11, m12, m22 = _mass_entries(arm, jnp.asarray(q))
    det = m11 * m22 - m12**2
    return jnp.stack([m22 / det, m11 / det], axis=-1)


def armature_for_gains(arm: ArmParams, b: tuple[float, float], theta2: float = np.pi / 2):
    """Armature (J1, J2) that makes (M^-1)_11 = b[0] and (M^-1)_22 = b[1] at ``theta2``.

    With m11 = M11 + J1, m22 = M22 + J2, m12 = M12 and det = m11 m22 - m12^2, the targets
    are m22/det = b[0] and m11/det = b[1]. So m11 = r m22 with r = b[1]/b[0], and
    b[0] r m22^2 - m22 - b[0] m12^2 = 0, whose positive root is taken.

    Returns
    -------
    (J1, J2) in kg m^2 (may be negative when the bare arm already has lower gains).
    """
    a1, a2, a3, _, _ = (float(c) for c in inertia_coefficients(arm._replace(armature=(0.0, 0.0))))
    c2 = np.cos(theta2)
    M11, M12, M22 = a1 + a2 * c2, a3 + 0.5 * a2 * c2, a3
    b1, b2 = b
    r = b2 / b1
    m22 = (1.0 + np.sqrt(1.0 + 4.0 * b1**2 * r * M12**2)) / (2.0 * b1 * r)
    return (r * m22 - M11, m22 - M22)
