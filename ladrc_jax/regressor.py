"""Inverse-dynamics regressor: the commanded torque is linear in the identifiable parameters.

With the link lengths known, eq. (1)-(2) plus armature, friction and a torque offset give

    u = M(q) qdd + N(q, qd) + G(q) + F(qd) - tau_offset = Y(q, qd, qdd) pi,

with ``pi`` the 12 parameters of ``PARAM_NAMES``: the 6 base coefficients of the unloaded
arm in the notation of ``dynamics.ArmCoefficients`` (M11 = m11 + m11_c cos theta2,
M12 = m12 + m11_c/2 cos theta2, M22 = m22, Coriolis coefficient a2 = m11_c, G from a4, a5),
viscous and smooth Coulomb friction per joint (F = viscous qd + coulomb tanh(qd / v)) and a
constant actuator torque offset. See docs/identification.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.dynamics import ArmCoefficients, base_coefficients
from ladrc_jax.params import ArmParams
from ladrc_jax.trig import sincos

BASE_NAMES = ("m11", "m11_c", "m12", "m22", "a4", "a5")
PARAM_NAMES = BASE_NAMES + (
    "viscous1",
    "viscous2",
    "coulomb1",
    "coulomb2",
    "tau_offset1",
    "tau_offset2",
)
PARAM_UNITS = ("kg m^2",) * 4 + ("N m",) * 2 + ("N m s/rad",) * 2 + ("N m",) * 4


@jax.jit
def regressor(q, qd, qdd, friction_vel: float = 0.01):
    """Y(q, qd, qdd) with u = Y pi for ``pi`` ordered as ``PARAM_NAMES``.

    Parameters
    ----------
    q, qd, qdd : (..., 2) joint angles (rad), velocities (rad/s), accelerations (rad/s^2).
    friction_vel : float
        Velocity scale v of the smooth Coulomb term tanh(qd / v) (rad/s).

    Returns
    -------
    (..., 2, 12) regressor; row j is the torque of joint j.
    """
    q, qd, qdd = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)
    s1 = sincos(q[..., 0])[0]
    s2, c2 = sincos(q[..., 1])
    s12 = sincos(q[..., 0] + q[..., 1])[0]
    w1, w2, a1, a2 = qd[..., 0], qd[..., 1], qdd[..., 0], qdd[..., 1]
    zero, one = jnp.zeros_like(w1), jnp.ones_like(w1)
    f1, f2 = jnp.tanh(w1 / friction_vel), jnp.tanh(w2 / friction_vel)
    row1 = (
        a1,
        c2 * a1 + 0.5 * c2 * a2 - s2 * (w1 * w2 + 0.5 * w2**2),
        a2,
        zero,
        s1,
        s12,
        w1,
        zero,
        f1,
        zero,
        -one,
        zero,
    )
    row2 = (
        zero,
        0.5 * c2 * a1 + 0.5 * s2 * w1**2,
        a1,
        a2,
        zero,
        s12,
        zero,
        w2,
        zero,
        f2,
        zero,
        -one,
    )
    return jnp.stack([jnp.stack(row1, axis=-1), jnp.stack(row2, axis=-1)], axis=-2)


def coefficients(pi) -> ArmCoefficients:
    """``ArmCoefficients`` of the base part ``pi[:6]`` (m12_c = m11_c / 2, a2 = m11_c)."""
    m11, m11_c, m12, m22, a4, a5 = (pi[i] for i in range(6))
    return ArmCoefficients(
        m11=m11, m11_c=m11_c, m12=m12, m12_c=0.5 * m11_c, m22=m22, a2=m11_c, a4=a4, a5=a5
    )


def true_parameters(
    arm: ArmParams, viscous=(0.0, 0.0), coulomb=(0.0, 0.0), tau_offset=(0.0, 0.0)
) -> np.ndarray:
    """The (12,) ``pi`` of ``arm`` (payload left out) with the given friction and offset."""
    return np.concatenate(
        [
            np.asarray(base_coefficients(arm), float),
            np.ravel(viscous),
            np.ravel(coulomb),
            np.ravel(tau_offset),
        ]
    ).astype(float)
