"""Forward and inverse kinematics of the arm, eq. (7)-(10) and (13)-(14).

x = l1 sin(theta1) + l2 sin(theta1 + theta2), y = -l1 cos(theta1) - l2 cos(theta1 + theta2):
the arm hangs straight down at q = 0, where the end effector is at (0, -(l1 + l2)).
Sines and cosines come from ``ladrc_jax.trig.sincos`` (they run inside rollouts).
"""

from __future__ import annotations

import jax.numpy as jnp

from ladrc_jax.params import ArmParams
from ladrc_jax.trig import sincos


def forward_kinematics(arm: ArmParams, q):
    """End-effector position (x, y) of eq. (7), shape (..., 2) (m)."""
    q = jnp.asarray(q)
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    (s1, c1), (s12, c12) = sincos(t1), sincos(t12)
    x = arm.l1 * s1 + arm.l2 * s12
    y = -arm.l1 * c1 - arm.l2 * c12
    return jnp.stack([x, y], axis=-1)


def jacobian(arm: ArmParams, q):
    """Jacobian d(x, y)/dq of eq. (8), shape (..., 2, 2) (m/rad)."""
    q = jnp.asarray(q)
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    (s1, c1), (s12, c12) = sincos(t1), sincos(t12)
    row1 = jnp.stack([arm.l1 * c1 + arm.l2 * c12, arm.l2 * c12], axis=-1)
    row2 = jnp.stack([arm.l1 * s1 + arm.l2 * s12, arm.l2 * s12], axis=-1)
    return jnp.stack([row1, row2], axis=-2)


def jacobian_dot(arm: ArmParams, q, qd):
    """Time derivative dJ/dt along qd, shape (..., 2, 2) (m/(rad s)).

    J_dot @ qd is the velocity-product term that eq. (10) subtracts from the acceleration.
    """
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
    (s1, c1), (s12, c12) = sincos(t1), sincos(t12)
    row1 = jnp.stack([-arm.l1 * s1 * w1 - arm.l2 * s12 * w12, -arm.l2 * s12 * w12], axis=-1)
    row2 = jnp.stack([arm.l1 * c1 * w1 + arm.l2 * c12 * w12, arm.l2 * c12 * w12], axis=-1)
    return jnp.stack([row1, row2], axis=-2)


def jacobian_det(arm: ArmParams, q):
    """det J = l1 l2 sin(theta2) of eq. (13) (m^2); zero on the singular set."""
    return arm.l1 * arm.l2 * jnp.sin(jnp.asarray(q)[..., 1])


def manipulability(arm: ArmParams, q):
    """Singularity measure |det J| / (l1 l2) = |sin theta2| in [0, 1]; 0 means singular."""
    return jnp.abs(jnp.sin(jnp.asarray(q)[..., 1]))


def inverse_kinematics(arm: ArmParams, p, elbow: int = 1, clip: bool = False):
    """Analytic inverse kinematics for both elbow branches.

    Parameters
    ----------
    p : (..., 2) end-effector positions (m), inside the annulus |l1 - l2| <= r <= l1 + l2.
    elbow : +1 for theta2 >= 0, -1 for theta2 <= 0 (an array of signs broadcasts).
    clip : clip cos(theta2) to [-1, 1], so that a position past the annulus by round-off
        gets the stretched or folded arm instead of NaN.

    Returns
    -------
    (..., 2) joint angles (rad); NaN where ``p`` is out of reach (unless ``clip``).
    """
    p = jnp.asarray(p)
    x, y = p[..., 0], p[..., 1]
    r2 = x**2 + y**2
    c2 = (r2 - arm.l1**2 - arm.l2**2) / (2 * arm.l1 * arm.l2)
    c2 = jnp.clip(c2, -1.0, 1.0) if clip else c2
    t2 = elbow * jnp.arccos(c2)
    t1 = jnp.arctan2(x, -y) - jnp.arctan2(arm.l2 * jnp.sin(t2), arm.l1 + arm.l2 * jnp.cos(t2))
    return jnp.stack([t1, t2], axis=-1)
