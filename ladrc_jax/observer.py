"""Linear extended state observer (LESO) of eq. (22), one per joint, and its discretisations.

Continuous LESO for the chain  y'' = f + b0 u  with extended state z = (z1, z2, z3) ~ (y, y', f):

    z' = A z + B b0 u + L (y - z1),   A = [[0,1,0],[0,0,1],[0,0,0]],  B = (0, 1, 0),
    L = (alpha1 wo, alpha2 wo^2, alpha3 wo^3)      (alpha = (3, 3, 1): poles at -wo, triple).

Every discretisation is one affine update  z_k = Phi z_{k-1} + Gamma_u u_{k-1} + Gamma_y y_m:

``"zoh"``
    Exact ZOH current observer (Miklosovic, Radke & Gao 2006): predict with the ZOH of the
    chain, then correct with the *current* sample, y_m = y_k. With beta = exp(-wo T),
    L = (1 - beta^3, 3/(2T) (1 - beta)^2 (1 + beta), (1 - beta)^3 / T^2),
    Phi = (I - L C) A_d, Gamma_u = (I - L C) B_d b0, Gamma_y = L. Eigenvalues: beta (x3).
    Requires alpha = (3, 3, 1).
``"euler"``
    Forward Euler of (22) fed the current sample: z_k from (z_{k-1}, u_{k-1}, y_k), then
    u_k = law(z_k). Phi = I + T (A - L C), Gamma_u = T B b0, Gamma_y = T L.
    Eigenvalues: 1 - wo T (x3) for alpha = (3, 3, 1). This is *not* what a fixed-step ode1
    solver makes of a continuous observer (that is ``"euler_delayed"``).
``"euler_delayed"``
    The same matrices in the other order: u_k = law(z_k) first, then z_{k+1} from
    (z_k, u_k, y_k); the law sees an estimate one sample old (y_m = y_{k-1}). This is the
    paper's ode1: Simulink's fixed-step Euler solver outputs an integrator's state at t_k,
    which it computed from the inputs at t_{k-1}.

In every form the u fed to the observer is the *applied* (saturated) torque of the previous
step, so the observer does not wind up when the actuator saturates.
"""

from __future__ import annotations

import jax.numpy as jnp

from ladrc_jax.errors import InputError

ESO_METHODS = ("zoh", "euler", "euler_delayed")


def _as_float(x):
    """``x`` as a JAX array of a floating dtype: integer input (``wo=500``) is promoted to the
    default float dtype, so that the matrices built from it are not truncated to integers."""
    x = jnp.asarray(x)
    return x.astype(jnp.result_type(x, float))


def leso_gains(wo, alpha=(3.0, 3.0, 1.0)):
    """Continuous observer gains L = (a1 wo, a2 wo^2, a3 wo^3), shape (..., 3)."""
    wo = _as_float(wo)
    a = jnp.asarray(alpha, dtype=wo.dtype)
    return jnp.stack([a[0] * wo, a[1] * wo**2, a[2] * wo**3], axis=-1)


def continuous_eso(wo, b0, alpha=(3.0, 3.0, 1.0)):
    """(A - L C, B b0, L) of the continuous LESO, shapes (..., 3, 3), (..., 3), (..., 3)."""
    L = leso_gains(wo, alpha)
    b0 = jnp.asarray(b0, dtype=L.dtype)
    zero, one = jnp.zeros_like(L[..., 0]), jnp.ones_like(L[..., 0])
    A_LC = jnp.stack([
        jnp.stack([-L[..., 0], one, zero], -1),
        jnp.stack([-L[..., 1], zero, one], -1),
        jnp.stack([-L[..., 2], zero, zero], -1)], -2)
    Bu = jnp.stack([zero, b0 + zero, zero], -1)
    return A_LC, Bu, L


def zoh_observer_gain(wo, dt):
    """Current-observer gain placing all three poles of (I - L C) A_d at exp(-wo dt)."""
    beta = jnp.exp(-_as_float(wo) * dt)
    return jnp.stack([1 - beta**3,
                      1.5 / dt * (1 - beta) ** 2 * (1 + beta),
                      (1 - beta) ** 3 / dt**2], axis=-1)


def discrete_eso(wo, b0, dt, method="zoh", alpha=(3.0, 3.0, 1.0)):
    """Matrices (Phi, Gamma_u, Gamma_y) of one observer update; see the module docstring.

    Parameters
    ----------
    wo, b0 : (...) observer bandwidth (rad/s) and input gain, one entry per joint.
    dt : float, sample period (s).
    method : "zoh", "euler" or "euler_delayed".

    Returns
    -------
    Phi (..., 3, 3), Gamma_u (..., 3), Gamma_y (..., 3).
    """
    if method not in ESO_METHODS:
        raise InputError(f"eso={method!r} is not allowed; choose one of {ESO_METHODS}")
    wo = _as_float(wo)
    b0 = jnp.asarray(b0, dtype=wo.dtype) + jnp.zeros_like(wo)
    if method == "zoh":
        L = zoh_observer_gain(wo, dt)
        T = dt
        Ad = jnp.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]], dtype=wo.dtype)
        CAd = Ad[0]
        Phi = Ad - L[..., :, None] * CAd
        Bd = jnp.stack([b0 * T * T / 2, b0 * T, 0.0 * b0], -1)
        Gu = Bd - L * (b0 * T * T / 2)[..., None]
        return Phi, Gu, L
    A_LC, Bu, L = continuous_eso(wo, b0, alpha)
    Phi = jnp.eye(3, dtype=wo.dtype) + dt * A_LC
    return Phi, dt * Bu, dt * L


def eso_update(mats, z, u, y):
    """One affine update z' = Phi z + Gamma_u u + Gamma_y y, written out elementwise.

    Parameters
    ----------
    mats : (Phi (J, 3, 3), Gamma_u (J, 3), Gamma_y (J, 3)) for J joints.
    z : (J, 3) estimates; u, y : (J,) applied torque and measured angle.
    """
    Phi, Gu, Gy = mats
    rows = [Phi[..., i, 0] * z[..., 0] + Phi[..., i, 1] * z[..., 1] + Phi[..., i, 2] * z[..., 2]
            + Gu[..., i] * u + Gy[..., i] * y for i in range(3)]
    return jnp.stack(rows, axis=-1)
