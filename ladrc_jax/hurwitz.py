"""Routh-Hurwitz checks of the observer (22) and controller (23) polynomials.

``observer_polynomial`` and ``controller_polynomial`` give the coefficients of the continuous
LESO and of the law's (s + wc)^2; ``routh_hurwitz`` tells, by Routh's criterion, whether a
polynomial has all its roots in the open left half-plane; ``hurwitz_checks`` applies it to a
set of LADRC gains (and to the normalised alpha polynomial of Theorem 1).
"""

from __future__ import annotations

import jax.numpy as jnp

from ladrc_jax.params import LADRCGains

__all__ = ["observer_polynomial", "controller_polynomial", "routh_hurwitz", "hurwitz_checks"]


def observer_polynomial(wo, alpha=(3.0, 3.0, 1.0)):
    """Coefficients (1, a1 wo, a2 wo^2, a3 wo^3) of the LESO characteristic polynomial, (..., 4).

    Its roots are the continuous observer poles; alpha = (3, 3, 1) gives (s + wo)^3.
    """
    wo = jnp.asarray(wo, jnp.result_type(float))
    a = jnp.asarray(alpha, wo.dtype)
    return jnp.stack([jnp.ones_like(wo), a[0] * wo, a[1] * wo**2, a[2] * wo**3], axis=-1)


def controller_polynomial(wc):
    """Coefficients (1, k2, k1) = (1, 2 wc, wc^2) of s^2 + k2 s + k1 = (s + wc)^2, (..., 3)."""
    wc = jnp.asarray(wc, jnp.result_type(float))
    return jnp.stack([jnp.ones_like(wc), 2 * wc, wc**2], axis=-1)


def routh_hurwitz(coeffs):
    """True where the polynomial c0 s^n + c1 s^(n-1) + ... + cn (c0 > 0) is Hurwitz.

    Routh's criterion: every entry of the first column of the Routh array is positive
    (a zero entry counts as not Hurwitz: a root on or across the imaginary axis).
    Pure ``jnp`` over the last axis of ``coeffs`` (..., n + 1); vmappable.
    """
    c = jnp.asarray(coeffs, jnp.result_type(float))
    n = c.shape[-1] - 1
    width = n // 2 + 1
    pad = 2 * width - (n + 1)
    c = jnp.concatenate([c, jnp.zeros(c.shape[:-1] + (pad,), c.dtype)], axis=-1)
    r0, r1 = c[..., 0::2], c[..., 1::2]
    ok = r0[..., 0] > 0
    for _ in range(n):
        ok = ok & (r1[..., 0] > 0)
        safe = jnp.where(r1[..., 0] > 0, r1[..., 0], 1.0)[..., None]
        nxt = r0[..., 1:] - r0[..., :1] / safe * r1[..., 1:]
        nxt = jnp.concatenate([nxt, jnp.zeros(nxt.shape[:-1] + (1,), c.dtype)], axis=-1)
        r0, r1 = r1, nxt
    return ok


def hurwitz_checks(gains: LADRCGains) -> dict:
    """Routh-Hurwitz of the observer (22) and controller (23) polynomials, per joint.

    Returns
    -------
    {"observer": (2,) bool, "controller": (2,) bool, "alpha": () bool}: the observer
    polynomial s^3 + a1 wo s^2 + a2 wo^2 s + a3 wo^3, the law's (s + wc)^2, and the
    normalised s^3 + a1 s^2 + a2 s + a3 of Theorem 1.
    """
    return {
        "observer": routh_hurwitz(observer_polynomial(gains.wo, gains.alpha)),
        "controller": routh_hurwitz(controller_polynomial(gains.wc)),
        "alpha": routh_hurwitz(jnp.concatenate([jnp.ones(1), jnp.asarray(gains.alpha, float)])),
    }


# ----------------------------------------------------------------------------------------
