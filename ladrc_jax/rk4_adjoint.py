"""One RK4 step of the arm's plant with a hand-written adjoint (reverse-mode derivative).

``rk4_step(friction, coef, fparams, q, qd, tau, h)`` advances (q, qd) by h under
qdd = M(q)^-1 (tau - friction(fparams, qd) - N(q, qd) - G(q)) with the torque held constant:
the same arithmetic as ``ladrc_jax.loop.integrate(..., "rk4", 1)`` around
``ladrc_jax.dynamics.accelerations``, so the values are identical. Only its reverse-mode
derivative differs in how it is computed: instead of XLA transposing every operation of the
four stages, each stage's vector-Jacobian product is written out from the structure of the
model (``_stage_vjp``), reusing what the forward stage computed (the sines and cosines, the
2x2 mass matrix and its determinant):

    a = M^-1 r,  r = tau - f(qd) - b(q, qd):   v = M^-1 a_bar (M is symmetric),
    tau_bar = v,  r_bar = v,  M_bar = -v a^T,  b_bar = f_bar = -v,

then b = N + G and M through sin/cos of theta1, theta2, theta1 + theta2 by the chain rule
(d sin x = cos x dx, d cos x = -sin x dx), and the friction torque by ``jax.vjp`` (it is
small, and the scenario decides its form). The RK4 combination is linear, so its adjoint is
the stage adjoints in reverse order:

    k4_bar = h/6 y_bar,  Y4_bar = J4^T k4_bar,  k3_bar = h/3 y_bar + h Y4_bar,
    Y3_bar = J3^T k3_bar,  k2_bar = h/3 y_bar + h/2 Y3_bar,  Y2_bar = J2^T k2_bar,
    k1_bar = h/6 y_bar + h/2 Y2_bar,  Y1_bar = J1^T k1_bar,
    y_bar_in = y_bar + Y1_bar + Y2_bar + Y3_bar + Y4_bar,

with J_i the Jacobian of the stage derivative (qd, qdd) at the stage state Y_i. Cotangents
reach the torque, the state, the arm's coefficients and the friction parameters (so that
identification's gradients with respect to the arm go through it too). The forward-mode
derivative (``jax.jvp``, ``jacfwd``) is JAX's own, through the same primal code.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp

from ladrc_jax.dynamics import ArmCoefficients, _bias_from, _mass_from
from ladrc_jax.trig import sincos

__all__ = ["rk4_step"]


def _stage(c: ArmCoefficients, friction, fparams, q, qd, tau):
    """qdd at (q, qd) and what the stage's adjoint reuses; the arithmetic of
    ``dynamics.accelerations(c, q, qd, tau - friction(fparams, qd))``."""
    q1, q2, w1, w2 = q[..., 0], q[..., 1], qd[..., 0], qd[..., 1]
    t = tau - friction(fparams, qd)
    s1, c1 = sincos(q1)
    s2, c2 = sincos(q2)
    s12, c12 = sincos(q1 + q2)
    m11, m12, m22 = _mass_from(c, c2)
    b1, b2 = _bias_from(c, s1, s2, s12, w1, w2)
    r1, r2 = t[..., 0] - b1, t[..., 1] - b2
    inv_det = 1.0 / (m11 * m22 - m12**2)
    a = jnp.stack([(m22 * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det], axis=-1)
    return a, (s1, c1, s2, c2, s12, c12, m11, m12, m22, inv_det)


def _rk4(c, friction, fparams, q, qd, tau, h):
    """(q, qd) after one step, and the four stages (state, qdd, trig and mass terms)."""
    stages = []

    def f(qs, ws):
        a, aux = _stage(c, friction, fparams, qs, ws, tau)
        stages.append((qs, ws, a, aux))
        return ws, a

    k1 = f(q, qd)
    k2 = f(q + h / 2 * k1[0], qd + h / 2 * k1[1])
    k3 = f(q + h / 2 * k2[0], qd + h / 2 * k2[1])
    k4 = f(q + h * k3[0], qd + h * k3[1])
    q_new = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    qd_new = qd + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return (q_new, qd_new), stages


@partial(jax.custom_vjp, nondiff_argnums=(0, 6))
def rk4_step(friction: Callable, coef: ArmCoefficients, fparams, q, qd, tau, h: float):
    """(q, qd) after one RK4 step of h (s) under constant ``tau`` (module docstring).

    Parameters
    ----------
    friction : ``friction(fparams, qd) -> (..., 2)`` resisting torque (N m), a pure function.
    coef : ArmCoefficients of the plant.
    fparams : pytree of the friction's parameters.
    q, qd, tau : (..., 2) angles (rad), velocities (rad/s), torques (N m).
    h : step (s), a Python float.

    Returns
    -------
    (q, qd) : each (..., 2).
    """
    return _rk4(coef, friction, fparams, q, qd, tau, h)[0]


def _fwd(friction, coef, fparams, q, qd, tau, h):
    out, stages = _rk4(coef, friction, fparams, q, qd, tau, h)
    return out, (coef, fparams, stages)


def _stage_vjp(c: ArmCoefficients, friction, fparams, stage, kq_bar, kw_bar):
    """J^T (kq_bar, kw_bar) of the stage derivative (qd, qdd) at its state: (q_bar, qd_bar,
    tau_bar, coefficient cotangents (ArmCoefficients), friction parameters' cotangent)."""
    q, qd, a, (s1, c1, s2, c2, s12, c12, m11, m12, m22, inv_det) = stage
    w1, w2 = qd[..., 0], qd[..., 1]
    a1, a2 = a[..., 0], a[..., 1]
    g1, g2 = kw_bar[..., 0], kw_bar[..., 1]
    v1 = (m22 * g1 - m12 * g2) * inv_det  # v = M^-1 kw_bar = r_bar
    v2 = (m11 * g2 - m12 * g1) * inv_det
    m11_b, m12_b, m22_b = -v1 * a1, -(v1 * a2 + v2 * a1), -v2 * a2  # M_bar = -v a^T
    b1_b, b2_b = -v1, -v2  # b enters r with a minus sign
    p1, p2 = w1 * w2 + 0.5 * w2**2, 0.5 * w1**2  # n1 = -a2 s2 p1, n2 = a2 s2 p2
    s2_b = c.a2 * (p2 * b2_b - p1 * b1_b)
    s1_b, s12_b = c.a4 * b1_b, c.a5 * (b1_b + b2_b)
    c2_b = c.m11_c * m11_b + c.m12_c * m12_b
    q1_b = c1 * s1_b + c12 * s12_b
    q2_b = c2 * s2_b - s2 * c2_b + c12 * s12_b
    w1_b = c.a2 * s2 * (w1 * b2_b - w2 * b1_b)
    w2_b = -c.a2 * s2 * (w1 + w2) * b1_b
    v = jnp.stack([v1, v2], axis=-1)
    _, f_vjp = jax.vjp(friction, fparams, qd)
    fp_b, qd_fb = f_vjp(-v)  # t = tau - friction: t_bar = v
    coef_b = ArmCoefficients(m11=m11_b, m11_c=c2 * m11_b, m12=m12_b, m12_c=c2 * m12_b,
                             m22=m22_b, a2=s2 * (p2 * b2_b - p1 * b1_b), a4=s1 * b1_b,
                             a5=s12 * (b1_b + b2_b))
    q_b = jnp.stack([q1_b, q2_b], axis=-1)
    qd_b = kq_bar + jnp.stack([w1_b, w2_b], axis=-1) + qd_fb
    return q_b, qd_b, v, coef_b, fp_b


def _reduce_like(x, ref):
    """Cotangent x summed down to the shape of ``ref`` (scalar coefficients under a batch)."""
    x = jnp.asarray(x)
    ref_shape = jnp.shape(ref)
    extra = x.ndim - len(ref_shape)
    if extra > 0:
        x = jnp.sum(x, axis=tuple(range(extra)))
    return x.reshape(ref_shape).astype(jnp.result_type(ref))


def _bwd(friction, h, res, y_bar):
    coef, fparams, stages = res
    q_bar, qd_bar = y_bar
    weights = (h / 6, h / 3, h / 3, h / 6)  # of k_i in the update
    feeds = (h / 2, h / 2, h)  # Y_{i+1} = y + feeds[i] k_i
    add = partial(jax.tree_util.tree_map, jnp.add)
    q_in, qd_in, tau_b, coef_b, fp_b = q_bar, qd_bar, 0.0, None, None
    Y_next = None
    for i in (3, 2, 1, 0):  # the stages in reverse
        kq, kw = weights[i] * q_bar, weights[i] * qd_bar
        if Y_next is not None:
            kq, kw = kq + feeds[i] * Y_next[0], kw + feeds[i] * Y_next[1]
        Yq, Yw, v, cb, fb = _stage_vjp(coef, friction, fparams, stages[i], kq, kw)
        tau_b = tau_b + v
        coef_b = cb if coef_b is None else add(coef_b, cb)
        fp_b = fb if fp_b is None else add(fp_b, fb)
        q_in, qd_in = q_in + Yq, qd_in + Yw
        Y_next = (Yq, Yw)
    return jax.tree_util.tree_map(_reduce_like, coef_b, coef), fp_b, q_in, qd_in, tau_b


rk4_step.defvjp(_fwd, _bwd)
