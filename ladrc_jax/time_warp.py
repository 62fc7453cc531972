"""The time warp that starts a path from rest, and the septic smooth step it is built on.

A plan whose path leaves its start at speed is followed at a warped time sigma(t)
(``time_warp``, ``OctagonPlan.start_ramp``), whose rate d sigma / dt rises from 0 to 1 with the
septic step S (``septic_step``), so the reference leaves the start with zero velocity and
acceleration on the same path, and the rest of the plan runs start_ramp / 2 late
(``warp_lag``). A function of the plan's time f(sigma) is differentiated along the warp by
``chain_rule``. The same step S weights the smooth singular-start escape of ``ladrc_jax.clik``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ladrc_jax.params import check_range


def septic_step(u):
    """C^3 smooth step S(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7, clipped to [0, 1]:
    S(0) = 0, S(1) = 1 and S', S'', S''' vanish at both ends."""
    u = jnp.clip(u, 0.0, 1.0)
    return u**4 * (35.0 + u * (-84.0 + u * (70.0 - 20.0 * u)))


def septic_step_derivatives(u):
    """S, S', S'' of ``septic_step`` at u in [0, 1]."""
    u = jnp.clip(u, 0.0, 1.0)
    dS = 140.0 * u**3 * (1.0 - u) ** 3
    d2S = 420.0 * u**2 * (1.0 - u) ** 2 * (1.0 - 2.0 * u)
    return septic_step(u), dS, d2S


@partial(jax.jit, static_argnums=1)  # one program in eager planning, not a dozen dispatches
def _ramp(t, T):
    """E(t) = integral of S(s / T) ds from 0 to t (``septic_step``), and E', E'':
    a displacement whose rate rises from 0 to 1 over [0, T] with continuous jerk."""
    u = jnp.clip(t / T, 0.0, 1.0)
    inside = T * u**5 * (7.0 + u * (-14.0 + u * (10.0 - 2.5 * u)))
    S, dS, _ = septic_step_derivatives(u)
    return jnp.where(t < T, inside, t - T / 2), S, dS / T


def time_warp(t, start_ramp: float):
    """The time scaling sigma(t) of a start from rest and its first two derivatives.

    d sigma / dt = S(t / T_s) (``septic_step``) rises from 0 to 1 over [0, T_s], T_s =
    ``start_ramp``, so sigma and its first three derivatives vanish at t = 0 and, after T_s,
    sigma(t) = t - T_s / 2: a path followed as p(sigma(t)) starts from rest with no jump of
    its acceleration or jerk, and runs T_s / 2 behind p(t) from T_s on. T_s = 0: sigma = t.

    Parameters
    ----------
    t : (...) times (s).
    start_ramp : T_s (s), >= 0.

    Returns
    -------
    sigma (s), d sigma / dt (1), d2 sigma / dt2 (1/s), each shaped like ``t``.
    """
    check_range("start_ramp", start_ramp, 0.0, lo_open=False)
    t = jnp.asarray(t)
    if start_ramp == 0:
        return t, jnp.ones_like(t), jnp.zeros_like(t)
    return _ramp(t, start_ramp)


def warp_lag(start_ramp: float) -> float:
    """The lag (s) of the warped path behind the plan once d sigma / dt = 1: the integral
    of 1 - d sigma / dt over [0, T_s], T_s / 2 (``time_warp``)."""
    return float(start_ramp) / 2


def chain_rule(f, df, d2f, s, ds, d2s):
    """f(sigma(t)) and its time derivatives from df/dsigma, d2f/dsigma2, sigma', sigma''."""
    return f, df * ds, d2f * ds**2 + df * d2s
