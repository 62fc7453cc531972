"""The error bounds of Theorems 1 and 2 (paper eq. 30-58) and the times they hold from.

**Theorem 1** (eq. 38): ``observer_constants(alpha) -> (nu, mu)`` from eq. (30) and (33),
``theorem1_bound(wo, delta, xi0, alpha, scaling)`` the bounds sigma_i, i = 1, 2, 3 (the
proof's initial-error scaling by default, the printed one selectable), ``theorem1_time`` the
T1 of (31) and ``theorem1_restart`` the initial time t0 - T1 from which the bound covers a
window t >= t0. The quantities the bound takes (xi tilde, delta) are measured on a run or
given a priori by ``ladrc_jax.run_errors``.

**Theorem 2** (eq. 55-58): ``theorem2_bound(wc, sigma, e_s0)`` as printed (with the typo
k12 = 2 wc of the paper corrected), valid from ``theorem2_time`` (T4 of (49)) after its
initial time, and ``tracking_bound(wc, sigma, e0)``, what the convolution (46) gives with the
free response of e at the initial time (see its docstring: the printed lambda_2 does not
hold). ``window_bounds`` applies both theorems to a window t >= t0 of one run (docs/model.md,
"Theorem 1 on a window" and "Theorem 2").
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError

__all__ = [
    "SCALINGS",
    "observer_constants",
    "theorem1_time",
    "theorem2_time",
    "theorem1_restart",
    "theorem1_bound",
    "theorem2_bound",
    "tracking_bound",
    "window_bounds",
]


def observer_constants(alpha=(3.0, 3.0, 1.0)):
    """(nu, mu) of eq. (30) and (33): nu = max(1/a3, a1/a3, a2/a3), mu = max(1/a3, 1 + a1/a3,
    1 + a2/a3). For alpha = (3, 3, 1): nu = 3, mu = 4."""
    a = jnp.asarray(alpha, jnp.result_type(float))
    nu = jnp.max(jnp.stack([1 / a[2], a[0] / a[2], a[1] / a[2]]))
    mu = jnp.max(jnp.stack([1 / a[2], 1 + a[0] / a[2], 1 + a[1] / a[2]]))
    return nu, mu


SCALINGS = ("corrected", "printed")


@lru_cache(maxsize=16)
def _sup_tail(fn_key, alpha, x_max, step):
    """(grid, sup_{x' >= x} g(x')) of a decaying profile g on a fixed grid (host, numpy)."""
    x = np.arange(0.0, x_max + step, step)
    if fn_key == "leso":
        a = np.asarray(alpha, float)
        A = np.array([[-a[0], 1.0, 0.0], [-a[1], 0.0, 1.0], [-a[2], 0.0, 0.0]])
        if np.max(np.linalg.eigvals(A).real) >= 0:
            raise InputError(
                f"alpha={tuple(alpha)} is not allowed; the matrix A of (26) must"
                " be Hurwitz (a1, a2, a3 > 0 and a1 a2 > a3)"
            )
        g = np.max(np.abs(_expm_grid(A, step, x.size)), axis=(-2, -1))
    else:  # the three entry shapes of e^{A_e t} for the double pole, x = wc t
        g = {"1+x": (1 + x) * np.exp(-x), "x": x * np.exp(-x), "|1-x|": np.abs(1 - x) * np.exp(-x)}[
            fn_key
        ]
    tail = np.maximum.accumulate(g[::-1])[::-1]
    return x, tail


def _expm_grid(A, step, n, block=256):
    """e^(A k step) for k = 0 .. n-1, shape (n, 3, 3): powers of e^(A step) in blocks."""
    from scipy.linalg import expm

    E = expm(A * step)
    small = [np.eye(3)]
    for _ in range(block - 1):
        small.append(small[-1] @ E)
    big, Eb = [np.eye(3)], small[-1] @ E
    for _ in range(-(-n // block) - 1):
        big.append(big[-1] @ Eb)
    out = np.einsum("bij,sjk->bsik", np.stack(big), np.stack(small)).reshape(-1, 3, 3)
    return out[:n]


def _first_below(fn_key, threshold, alpha=(), x_max=120.0, step=0.002):
    """Smallest grid x from which the profile stays <= threshold (inf if beyond x_max).

    Rounded up to the grid: conservative by at most ``step``."""
    x, tail = _sup_tail(fn_key, tuple(float(a) for a in alpha), x_max, step)
    idx = jnp.searchsorted(jnp.asarray(-tail), -threshold, side="left")
    xs = jnp.concatenate([jnp.asarray(x, threshold.dtype), jnp.array([jnp.inf], threshold.dtype)])
    return xs[idx]


def theorem1_time(wo, alpha=(3.0, 3.0, 1.0)):
    """T1 of eq. (31): the time after which every |[e^(wo A t)]_ij| <= 1/wo^3 (s), shape (...).

    A is the matrix of (26) built from ``alpha`` (concrete, not traced). With tau = wo t the
    entries of e^(A tau) depend on alpha only, so T1 = tau1(wo) / wo with tau1 the first tau
    from which the largest entry stays below wo^-3 (taken on a grid of step 0.002, rounded
    up). For alpha = (3, 3, 1): 0.350 s at wo = 50, 0.198 s at 100, 50.3 ms at 500, 19.1 ms
    at 1500 rad/s. Pure ``jnp`` in ``wo`` (jit / vmap go through it).
    """
    wo = jnp.asarray(wo, jnp.result_type(float))
    return _first_below("leso", wo**-3.0, alpha, x_max=200.0, step=0.005) / wo


def theorem2_time(wc):
    """T4 of eq. (49): the time after which every |[e^(A_e t)]_ij| <= 1/wc^3 (s), shape (...).

    For s^2 + k2 s + k1 = (s + wc)^2 and x = wc t,
    e^(A_e t) = e^-x [[1 + x, x / wc], [-wc x, 1 - x]], so T4 = x4 / wc with x4 the first x
    from which (1 + x) e^-x <= wc^-3, x e^-x <= wc^-2, x e^-x <= wc^-4 and
    |1 - x| e^-x <= wc^-3 all hold (grid of step 0.002, rounded up).
    """
    wc = jnp.asarray(wc, jnp.result_type(float))
    x = jnp.maximum(
        jnp.maximum(_first_below("1+x", wc**-3.0), _first_below("|1-x|", wc**-3.0)),
        _first_below("x", jnp.minimum(wc**-2.0, wc**-4.0)),
    )
    return x / wc


def theorem1_restart(t_window, wo, alpha=(3.0, 3.0, 1.0)):
    """Start t_r = max(t_window - T1, 0) of the observer-error problem whose bound holds on
    the window t >= t_window (s), shape of ``wo``.

    Theorem 1 holds for any initial time: restarting (27) at t_r with the error xi tilde(t_r)
    as initial condition, (38) holds for t >= t_r + T1 with delta the sup of |df/dt| over
    t >= t_r. Where T1 > t_window the restart is the true start (t_r = 0) and the bound
    only holds from T1 on, inside the window: such points are outside the regime.
    """
    return jnp.maximum(
        jnp.asarray(t_window, jnp.result_type(float)) - theorem1_time(wo, alpha), 0.0
    )


def theorem1_bound(wo, delta, xi0=0.0, alpha=(3.0, 3.0, 1.0), scaling="corrected"):
    """Bounds sigma_i of eq. (38) on |xi tilde_i(t)|, t >= T1, shape (..., 3) for i = 1, 2, 3.

    ``scaling="corrected"`` (default), what the proof gives (docs/model.md, "Theorem 1"):

        sigma_i = sum_j |xi tilde_j(0)| wo^(i-j-3) + delta nu / wo^(4-i) + delta mu / wo^(7-i);

    ``scaling="printed"``, eq. (38) as printed: the first term is xi_sum(0) / wo^3 with
    xi_sum(0) = sum_j |xi tilde_j(0)|. The two differ only in the initial-error term.

    Parameters
    ----------
    wo : (...) observer bandwidth (rad/s).
    delta : (...) sup |df/dt| (rad/s^3) over the interval the bound covers, from its initial
        time on (``disturbance_rate`` measured; ``reference_disturbance_rate`` a priori).
    xi0 : (..., 3) or broadcastable: |xi tilde_j| at the initial time (rad, rad/s, rad/s^2),
        ``observer_error_at``; 0 (default) drops the term.
    alpha : observer polynomial of (22).
    scaling : "corrected" or "printed".

    Returns
    -------
    (..., 3): bounds in rad, rad/s, rad/s^2.
    """
    if scaling not in SCALINGS:
        raise InputError(f"scaling={scaling!r} is not allowed; choose one of {SCALINGS}")
    nu, mu = observer_constants(alpha)
    wo, delta = (jnp.asarray(x, jnp.result_type(float))[..., None] for x in (wo, delta))
    xi0 = jnp.asarray(xi0, wo.dtype)
    xi0 = jnp.broadcast_to(xi0, jnp.broadcast_shapes(xi0.shape, wo.shape[:-1] + (3,)))
    i = jnp.arange(1, 4)
    if scaling == "printed":
        init = jnp.sum(xi0, axis=-1, keepdims=True) / wo**3
    else:  # init_i = sum_j |xi0_j| wo^(i - j - 3)
        j = jnp.arange(1, 4)
        init = jnp.sum(
            xi0[..., None, :] * wo[..., None] ** (i[:, None] - j[None, :] - 3.0), axis=-1
        )
    return init + delta * nu / wo ** (4 - i) + delta * mu / wo ** (7 - i)


def theorem2_bound(wc, sigma, e_s0=0.0):
    """Tracking-error bounds (lambda_1, lambda_2) of eq. (55)-(58), shape (..., 2).

    With k1 = wc^2, k2 = 2 wc (the paper prints k12 = 2 wc2 for joint 1, a typo),
    k_d = 1 + k1 + k2 and gamma = k_d max_i sigma_i (eq. 47):

        lambda_1 = e_s(0) / wc^3 + gamma / wc^2 + (1 + k2) gamma / wc^5,
        lambda_2 = (e_s(0) + gamma) / wc^3,

    as printed. The second line does not follow from (46): it is not even dimensionally
    consistent, and the measured velocity error exceeds it (``tracking_bound`` gives the
    bound the convolution does imply). Both fall monotonically with wc.

    Parameters
    ----------
    wc : (...) controller bandwidth (rad/s).
    sigma : (..., 3) Theorem 1 bounds.
    e_s0 : (...) |e1(0)| + |e2(0)|, the initial tracking error.
    """
    wc = jnp.asarray(wc, jnp.result_type(float))
    k1, k2 = wc**2, 2 * wc
    gamma = (1 + k1 + k2) * jnp.max(jnp.asarray(sigma), axis=-1)
    lam1 = e_s0 / wc**3 + gamma / wc**2 + (1 + k2) * gamma / wc**5
    lam2 = (e_s0 + gamma) / wc**3
    return jnp.stack([lam1, lam2], axis=-1)


def tracking_bound(wc, sigma, e0=None, t_start=None):
    """Tracking bounds implied by (44)/(46), shape (..., 2) (rad, rad/s).

    The error obeys e' = A_e e + (0, g) with |g| <= gamma' = k1 sigma_1 + k2 sigma_2 + sigma_3
    (eq. 43). For the double pole at -wc the impulse responses of A_e are t e^(-wc t) >= 0
    and (1 - wc t) e^(-wc t), whose L1 norms are 1/wc^2 and 2/(e wc), so as t -> infinity

        |e1| <= gamma' / wc^2 = sigma_1 + 2 sigma_2 / wc + sigma_3 / wc^2,
        |e2| <= 2 gamma' / (e wc).

    With ``e0`` = (|e1(0)|, |e2(0)|) (..., 2) and ``t_start`` (s) the free response of the
    initial error is added, as its supremum over t >= t_start (x = wc t):
    |e1| += sup (1 + x) e^-x |e1(0)| + sup x e^-x |e2(0)| / wc,
    |e2| += sup wc x e^-x |e1(0)| + sup |1 - x| e^-x |e2(0)|.

    Parameters
    ----------
    wc : (...) rad/s.  sigma : (..., 3) Theorem 1 bounds.
    e0 : optional (..., 2) initial |e1|, |e2| (rad, rad/s).  t_start : optional float (s).
    """
    wc = jnp.asarray(wc, jnp.result_type(float))
    sigma = jnp.asarray(sigma)
    g = wc**2 * sigma[..., 0] + 2 * wc * sigma[..., 1] + sigma[..., 2]
    b1, b2 = g / wc**2, 2 * g / (np.e * wc)
    if e0 is not None:
        e0 = jnp.asarray(e0)
        x = wc * (0.0 if t_start is None else t_start)
        one_plus = (1 + x) * jnp.exp(-x)  # decreasing for x >= 0
        xe = jnp.where(x >= 1, x * jnp.exp(-x), np.exp(-1.0))  # sup of x e^-x on [x, inf)
        one_minus = jnp.where(
            x >= 2, (x - 1) * jnp.exp(-x), jnp.maximum(jnp.abs(1 - x) * jnp.exp(-x), np.exp(-2.0))
        )
        b1 = b1 + one_plus * e0[..., 0] + xe * e0[..., 1] / wc
        b2 = b2 + wc * xe * e0[..., 0] + one_minus * e0[..., 1]
    return jnp.stack([b1, b2], axis=-1)


@jax.jit  # one program for all points, not one per operation
def window_bounds(wo, wc, delta, delta_apriori, xi_start, e_start, alpha=(3.0, 3.0, 1.0)):
    """Theorem 1 and 2 bounds on a window t >= t0 of one run, per joint (arrays (..., 2)).

    Theorem 1 restarted at t_r = ``theorem1_restart(t0, wo)`` with initial error
    ``xi_start`` (..., 2, 3) = |xi tilde(t_r)|, the corrected scaling of (38), and
    ``delta`` (measured, t >= t_r) or ``delta_apriori`` (``reference_disturbance_rate``);
    Theorem 2 restarted at t0 with ``e_start`` (..., 2, 2) = |e(t0)|.

    Returns
    -------
    {"sigma": (..., 2, 3), "sigma_apriori": (..., 2, 3), "lambda_paper": (..., 2, 2) eq. (55)
    with e_s(0) = |e1(t0)| + |e2(t0)| (valid for t >= t0 + T4), "lambda_steady": (..., 2, 2)
    ``tracking_bound`` with the free response of e(t0) (valid for t >= t0)}. Jitted: one
    program per shape of the inputs.
    """
    wo, wc, delta, delta_apriori, xi_start, e_start = (
        jnp.asarray(x, jnp.result_type(float))
        for x in (wo, wc, delta, delta_apriori, xi_start, e_start)
    )
    sigma = theorem1_bound(wo, delta, xi_start, alpha)
    lam = theorem2_bound(wc, sigma, jnp.sum(e_start, axis=-1))
    return {
        "sigma": sigma,
        "sigma_apriori": theorem1_bound(wo, delta_apriori, xi_start, alpha),
        "lambda_paper": lam,
        "lambda_steady": tracking_bound(wc, sigma, e_start, 0.0),
    }
