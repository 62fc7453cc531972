"""Stability analysis and the error bounds of Theorems 1 and 2 (paper section 4).

Four groups of functions:

**Linear loop of one joint.** ``linear_closed_loop`` builds the state matrix of LADRC around a
double integrator ``y'' = b u`` (true input gain ``b``, nominal ``b0``), homogeneous (r = 0):

- continuous (``dt=None``): state ``(y, y', z1, z2, z3)``, the continuous LESO (22) and law
  (23); with ``b = b0`` its eigenvalues are exactly ``-wc`` (x2) and ``-wo`` (x3);
- discrete (``dt`` given): state ``x_k = (q_k, qd_k, z_k)`` where ``z_k`` is the estimate the
  law uses at step k, with exactly the update order of ``ladrc_jax.controllers`` /
  ``ladrc_jax.observer`` for each ``eso``:

  * ``"zoh"``, ``"euler"`` (current observers): ``u_k = K z_k``, plant step, then
    ``z_{k+1} = Phi z_k + Gamma_u u_k + Gamma_y q_{k+1}``;
  * ``"euler_delayed"``: ``u_k = K z_k``, plant step, ``z_{k+1} = Phi z_k + Gamma_u u_k +
    Gamma_y q_k`` (the estimate is one sample old when the law uses it);

  with ``K = -(wc^2, 2 wc, 1) / b0`` and the plant ``p = (q, qd)`` advanced over one period
  with ``u`` held by ``plant="exact"`` (ZOH; RK4 is exact on a double integrator),
  ``"euler"`` (explicit) or ``"semi_implicit"`` (qd first, then q with the new qd), matching
  ``simulate(integrator="rk4" | "euler" | "semi_implicit")``.
  The controller also stores the previous torque, ``u_{k-1} = K z_{k-1}``; that extra state
  only adds an eigenvalue 0, so it is left out.

``closed_loop_eigenvalues`` and ``spectral_radius`` take the same arguments (pure ``jnp``:
``jit`` and ``vmap`` go through ``wc, wo, b0, b`` and ``dt``). ``stability_radius`` applies
them to the arm: per joint it uses the true input gain ``b = diag(M(q)^-1)``
(``ladrc_jax.dynamics.input_gains``), which depends on q only through theta2, and takes the
worst case over theta2 samples spanning the range the default octagon reference visits
(``OCTAGON_THETA2``; the arm hangs straight at the start, theta2 = 0, and the octagon reaches
2.42 rad).

**Theorem 1** (eq. 38): ``observer_constants(alpha) -> (nu, mu)`` from eq. (30) and (33),
``theorem1_bound(wo, delta, xi0, alpha, scaling)`` the bounds sigma_i, i = 1, 2, 3 (the
proof's initial-error scaling by default, the printed one selectable), ``theorem1_time`` the
T1 of (31) and ``theorem1_restart`` the initial time t0 - T1 from which the bound covers a
window t >= t0; ``observer_errors`` / ``observer_error_at`` / ``disturbance_rate`` /
``initial_error_sum`` measure xi tilde, delta = sup |df/dt| and xi_sum(0) from a
``Trajectory``, and ``reference_disturbance`` / ``reference_disturbance_rate`` give f and
delta a priori from the planned reference and the inverse dynamics.

**Theorem 2** (eq. 55-58): ``theorem2_bound(wc, sigma, e_s0)`` as printed (with the typo
k12 = 2 wc of the paper corrected), valid from ``theorem2_time`` (T4 of (49)) after its
initial time, and ``tracking_bound(wc, sigma, e0)``, what the convolution (46) gives with the
free response of e at the initial time (see its docstring: the printed lambda_2 does not
hold). ``window_bounds`` applies both theorems to a window t >= t0 of one run (docs/model.md,
"Theorem 1 on a window" and "Theorem 2"). ``routh_hurwitz`` with ``observer_polynomial`` /
``controller_polynomial`` checks the polynomials of (22) and (23).

**The nonlinear discrete loop**: ``loop_jacobian`` is the Jacobian of one closed-loop step
(plant + observer + controller of ``ladrc_jax.loop.closed_loop``) with respect to its
flattened state, at an operating point on the reference; ``loop_spectral_radius`` takes its
spectral radius at a set of reference samples (frozen-time local stability).
"""

from __future__ import annotations

from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ladrc_jax.dynamics import bias_forces, input_gains, mass_matrix
from ladrc_jax.observer import ESO_METHODS, continuous_eso, discrete_eso
from ladrc_jax.params import LADRCGains

PLANTS = ("exact", "euler", "semi_implicit")
# theta2 samples (rad) spanning what the default octagon reference visits (0 at the hanging
# start, 2.42 rad at most); used for the worst case in ``stability_radius``.
OCTAGON_THETA2 = tuple(float(x) for x in np.linspace(0.0, 2.45, 12))


def _check_eso(eso: str, plant: str) -> None:
    if eso not in ESO_METHODS:
        raise ValueError(f"eso={eso!r} is not allowed; choose one of {ESO_METHODS}")
    if plant not in PLANTS:
        raise ValueError(f"plant={plant!r} is not allowed; choose one of {PLANTS}")


def _float(*xs):
    dtype = jnp.result_type(*[jnp.asarray(x) for x in xs], float)
    return [jnp.asarray(x, dtype) for x in xs]


def _continuous_matrix(wc, wo, b0, b, alpha):
    A_LC, Bu, L = continuous_eso(wo, b0, alpha)
    K = -jnp.stack([wc**2, 2 * wc, jnp.ones_like(wc)], -1) / b0  # u = K z
    zero = jnp.zeros_like(wc)
    one = jnp.ones_like(wc)
    # plant rows: y' = y', y'' = b u = b K z
    top = jnp.stack([zero, one, zero, zero, zero])
    mid = jnp.concatenate([jnp.stack([zero, zero]), b * K])
    # observer rows: z' = (A - L C) z + B b0 u + L y, with u = K z
    obs_z = A_LC + Bu[:, None] * K[None, :]
    obs = jnp.concatenate([L[:, None], jnp.zeros((3, 1), wc.dtype), obs_z], axis=1)
    return jnp.concatenate([top[None], mid[None], obs], axis=0)


def _discrete_matrix(wc, wo, b0, b, dt, eso, alpha, plant):
    Phi, Gu, Gy = discrete_eso(wo, b0, dt, eso, alpha)
    K = -jnp.stack([wc**2, 2 * wc, jnp.ones_like(wc)], -1) / b0
    T = dt + jnp.zeros_like(wc)
    one, zero = jnp.ones_like(wc), jnp.zeros_like(wc)
    Ap = jnp.stack([jnp.stack([one, T]), jnp.stack([zero, one])])
    Bp = {"exact": jnp.stack([T * T / 2, T]), "euler": jnp.stack([zero, T]),
          "semi_implicit": jnp.stack([T * T, T])}[plant] * b
    # p_{k+1} = Ap p_k + Bp K z_k
    p_row = jnp.concatenate([Ap, Bp[:, None] * K[None, :]], axis=1)  # (2, 5)
    # z_{k+1} = Phi z_k + Gu K z_k + Gy * (q_{k+1} or q_k)
    z_from_z = Phi + Gu[:, None] * K[None, :]
    if eso == "euler_delayed":
        z_from_p = jnp.concatenate([Gy[:, None], jnp.zeros((3, 1), wc.dtype)], axis=1)
        z_row = jnp.concatenate([z_from_p, z_from_z], axis=1)
    else:
        z_row = z_from_z + Gy[:, None] * p_row[0][None, 2:]
        z_row = jnp.concatenate([Gy[:, None] * p_row[0][None, :2], z_row], axis=1)
    return jnp.concatenate([p_row, z_row], axis=0)


def linear_closed_loop(wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0),
                       plant="exact"):
    """State matrix of the linear closed loop of one joint (module docstring).

    Parameters
    ----------
    wc, wo : () controller and observer bandwidths (rad/s).
    b0 : () nominal input gain used by the observer and the law (rad/s^2 per N m).
    b : () true input gain of the double integrator y'' = b u.
    dt : float or None
        Sample period T (s); ``None`` gives the continuous loop (observer (22), law (23)).
    eso : "zoh", "euler" or "euler_delayed" (ignored when ``dt`` is None).
    alpha : (3,) observer polynomial; "zoh" places all poles at exp(-wo T) whatever alpha.
    plant : "exact" (ZOH / RK4), "euler" (explicit) or "semi_implicit" plant integration.

    Returns
    -------
    (5, 5) matrix: continuous A (x' = A x) or discrete F (x_{k+1} = F x_k).
    """
    _check_eso(eso, plant)
    if dt is None:
        wc, wo, b0, b = _float(wc, wo, b0, b)
        return _continuous_matrix(wc, wo, b0, b, alpha)
    wc, wo, b0, b, dt = _float(wc, wo, b0, b, dt)
    return _discrete_matrix(wc, wo, b0, b, dt, eso, alpha, plant)


def closed_loop_eigenvalues(wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0),
                            plant="exact"):
    """Eigenvalues (5,) complex of ``linear_closed_loop`` with the same arguments.

    Continuous (``dt=None``): poles in the s-plane (1/s); discrete: in the z-plane.
    """
    return jnp.linalg.eigvals(linear_closed_loop(wc, wo, b0, b, dt, eso, alpha, plant))


def spectral_radius(wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0), plant="exact"):
    """max |z| over the discrete closed-loop eigenvalues; the loop is stable iff it is < 1.

    ``dt=None`` (the continuous loop) has no spectral-radius criterion: it raises
    ``ValueError``; use ``spectral_abscissa`` instead.
    """
    if dt is None:
        raise ValueError("spectral_radius: dt=None is not allowed; allowed dt > 0 (s)"
                         " (use spectral_abscissa for the continuous loop)")
    return jnp.max(jnp.abs(closed_loop_eigenvalues(wc, wo, b0, b, dt, eso, alpha, plant)))


def spectral_abscissa(wc, wo, b0, b, alpha=(3.0, 3.0, 1.0)):
    """max Re(s) over the continuous closed-loop poles (1/s); stable iff it is < 0."""
    return jnp.max(jnp.real(closed_loop_eigenvalues(wc, wo, b0, b, None, "zoh", alpha)))


def true_input_gains(arm, theta2=OCTAGON_THETA2):
    """diag(M^-1) at the given theta2 samples, shape (n, 2) (rad/s^2 per N m).

    M(q) depends on q only through theta2, so theta1 is irrelevant.
    """
    th2 = jnp.atleast_1d(jnp.asarray(theta2, dtype=jnp.result_type(float)))
    q = jnp.stack([jnp.zeros_like(th2), th2], axis=-1)
    return input_gains(arm, q)


def input_gain_range(arm, samples: int = 721) -> list:
    """[[min, max] joint 1, [min, max] joint 2] of b = diag(M^-1) over theta2 in [-pi, pi]
    (rad/s^2 per N m, the arm's payload included)."""
    b = np.asarray(true_input_gains(arm, np.linspace(-np.pi, np.pi, samples)))
    return [[float(b[:, j].min()), float(b[:, j].max())] for j in range(2)]


def stability_radius(gains: LADRCGains, arm, dt, eso="zoh", theta2=OCTAGON_THETA2,
                     plant="exact"):
    """Worst-case spectral radius of each joint's discrete linear loop, shape (2,).

    Joint j uses ``wc[j], wo[j], b0[j]`` of ``gains`` and its true gain
    b_j = (M(q)^-1)_jj from ``arm`` (include the scenario's payload etc. with
    ``ladrc_jax.loop.plant_arm``), evaluated at every ``theta2`` sample (rad); the maximum
    over the samples is returned. Coupling between the joints (off-diagonal M^-1) and gravity
    are ignored: ``loop_spectral_radius`` includes them. Pure ``jnp`` (vmappable over gains);
    jitted (``eso`` and ``plant`` static).
    """
    _check_eso(eso, plant)
    th2 = jnp.atleast_1d(jnp.asarray(theta2, jnp.result_type(float)))
    return _stability_radius(gains, arm, dt, th2, eso=eso, plant=plant)


@partial(jax.jit, static_argnames=("eso", "plant"))
def _stability_radius(gains, arm, dt, theta2, *, eso, plant):
    b = true_input_gains(arm, theta2)  # (n, 2)
    wc, wo, b0 = (jnp.broadcast_to(jnp.asarray(x, b.dtype), (2,))
                  for x in (gains.wc, gains.wo, gains.b0))
    f = partial(spectral_radius, dt=dt, eso=eso, alpha=gains.alpha, plant=plant)
    per_theta = jax.vmap(jax.vmap(f), in_axes=(None, None, None, 0))(wc, wo, b0, b)  # (n, 2)
    return jnp.max(per_theta, axis=0)


def is_stable(gains: LADRCGains, arm, dt, eso="zoh", theta2=OCTAGON_THETA2, plant="exact"):
    """True where every joint's worst-case linear spectral radius is below 1 (bool array)."""
    return jnp.all(stability_radius(gains, arm, dt, eso, theta2, plant) < 1.0, axis=-1)


# ----------------------------------------------------------------------------------------
# Hurwitz checks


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
    return {"observer": routh_hurwitz(observer_polynomial(gains.wo, gains.alpha)),
            "controller": routh_hurwitz(controller_polynomial(gains.wc)),
            "alpha": routh_hurwitz(jnp.concatenate([jnp.ones(1),
                                                    jnp.asarray(gains.alpha, float)]))}


# ----------------------------------------------------------------------------------------
# Theorem 1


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
            raise ValueError(f"alpha={tuple(alpha)} is not allowed; the matrix A of (26) must"
                             " be Hurwitz (a1, a2, a3 > 0 and a1 a2 > a3)")
        g = np.max(np.abs(_expm_grid(A, step, x.size)), axis=(-2, -1))
    else:  # the three entry shapes of e^{A_e t} for the double pole, x = wc t
        g = {"1+x": (1 + x) * np.exp(-x), "x": x * np.exp(-x),
             "|1-x|": np.abs(1 - x) * np.exp(-x)}[fn_key]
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
    x = jnp.maximum(jnp.maximum(_first_below("1+x", wc**-3.0), _first_below("|1-x|", wc**-3.0)),
                    _first_below("x", jnp.minimum(wc**-2.0, wc**-4.0)))
    return x / wc


def theorem1_restart(t_window, wo, alpha=(3.0, 3.0, 1.0)):
    """Start t_r = max(t_window - T1, 0) of the observer-error problem whose bound holds on
    the window t >= t_window (s), shape of ``wo``.

    Theorem 1 holds for any initial time: restarting (27) at t_r with the error xi tilde(t_r)
    as initial condition, (38) holds for t >= t_r + T1 with delta the sup of |df/dt| over
    t >= t_r. Where T1 > t_window the restart is the true start (t_r = 0) and the bound
    only holds from T1 on, inside the window: such points are outside the regime.
    """
    return jnp.maximum(jnp.asarray(t_window, jnp.result_type(float))
                       - theorem1_time(wo, alpha), 0.0)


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
        raise ValueError(f"scaling={scaling!r} is not allowed; choose one of {SCALINGS}")
    nu, mu = observer_constants(alpha)
    wo, delta = (jnp.asarray(x, jnp.result_type(float))[..., None] for x in (wo, delta))
    xi0 = jnp.asarray(xi0, wo.dtype)
    xi0 = jnp.broadcast_to(xi0, jnp.broadcast_shapes(xi0.shape, wo.shape[:-1] + (3,)))
    i = jnp.arange(1, 4)
    if scaling == "printed":
        init = jnp.sum(xi0, axis=-1, keepdims=True) / wo**3
    else:  # init_i = sum_j |xi0_j| wo^(i - j - 3)
        j = jnp.arange(1, 4)
        init = jnp.sum(xi0[..., None, :] * wo[..., None] ** (i[:, None] - j[None, :] - 3.0),
                       axis=-1)
    return init + delta * nu / wo ** (4 - i) + delta * mu / wo ** (7 - i)


def reference_disturbance(arm, b0, ref, scenario=None):
    """Total disturbance f* = qdd_r - b0 u* along the planned reference, shape (n, 2) (rad/s^2).

    u* is the torque that makes the scenario's plant (``ladrc_jax.loop.plant_arm``: payload
    included) follow the reference exactly: the inverse dynamics
    M(q_r) qdd_r + N(q_r, qd_r) + G(q_r) + friction(qd_r) - d(t). It uses the reference and
    the model only, no rollout.
    """
    from ladrc_jax import scenarios as sc
    from ladrc_jax.loop import plant_arm

    s = sc.scenario("nominal") if scenario is None else scenario
    true_arm = plant_arm(arm, s)

    def one(q, qd, qdd, t):
        return (mass_matrix(true_arm, q) @ qdd + bias_forces(true_arm, q, qd)
                + sc.friction(s, qd) - sc.disturbance(s, t))

    u = jax.vmap(one)(ref.q, ref.qd, ref.qdd, ref.t)
    return ref.qdd - jnp.asarray(b0, ref.q.dtype) * u


def reference_disturbance_rate(arm, b0, ref, scenario=None, t_start=0.0):
    """A-priori delta: sup over t >= t_start of |df*/dt| along the reference, shape (2,).

    First differences of ``reference_disturbance`` (rad/s^3), the same estimator that
    ``disturbance_rate`` applies to the rollout's f_true. It is what delta is when the arm
    tracks perfectly; the rollout's delta differs by the effect of the (small) tracking and
    observer errors on f. ``t_start`` may be traced and per joint, shape (2,).
    """
    f = reference_disturbance(arm, b0, ref, scenario)
    dt = ref.t[1] - ref.t[0]
    rate = jnp.abs(jnp.diff(f, axis=0)) / dt
    mask = ref.t[1:, None] >= jnp.asarray(t_start, f.dtype)
    return jnp.max(jnp.where(mask, rate, 0.0), axis=0)


def observer_errors(out):
    """xi tilde = (q - z1, qd - z2, f_true - z3) of a ``Trajectory``, shape (n, 2, 3).

    ``z`` is the estimate the law used at step k (``Trajectory.eso``); ``f_true`` the exact
    total disturbance qdd(t_k) - b0 u_k of the same step.
    """
    truth = jnp.stack([out.q, out.qd, out.f_true], axis=-1)
    return truth - out.eso


def initial_error_sum(out):
    """xi_sum(0) per joint, shape (2,): the observer starts at z = (y0, 0, 0), the plant at
    rest at q0, so xi tilde(0) = (q0 - y0, 0, f(0))."""
    return jnp.abs(out.q[0] - out.y[0]) + jnp.abs(out.qd[0]) + jnp.abs(out.f_true[0])


def is_first_sample(t_k, k, dt, t):
    """True where sample k (time t_k) is the first with t_k >= t (``t`` may be per joint)."""
    return ((t_k >= t) & (t_k - dt < t)) | ((k == 0) & (t <= t_k))


def _first_at(out, t):
    """Index of the first sample with t_k >= t (``t`` may be traced; per joint (2,))."""
    return jnp.argmax(out.t[:, None] >= jnp.reshape(jnp.asarray(t, out.t.dtype), (1, -1)), axis=0)


def observer_error_at(out, t=0.0):
    """|xi tilde| at the first sample with t_k >= t, per joint, shape (2, 3).

    ``t`` may be a scalar or per joint (2,), e.g. ``theorem1_restart``: the initial
    condition of Theorem 1 restarted at t.
    """
    k = jnp.broadcast_to(_first_at(out, t), (2,))
    return jnp.abs(observer_errors(out))[k, jnp.arange(2)]


def tracking_error_at(out, t=0.0):
    """|e| = |q_r - q|, |qd_r - qd| at the first sample with t_k >= t, shape (2, 2)."""
    k = jnp.broadcast_to(_first_at(out, t), (2,))
    return jnp.abs(tracking_errors(out))[k, jnp.arange(2)]


def _window(out, t_start, memory=0.0):
    return out.t >= (t_start - memory)


def disturbance_rate(out, t_start=0.0, memory=0.0):
    """delta = sup |df/dt| per joint from first differences of ``f_true`` (rad/s^3), (2,).

    Taken over samples with t >= t_start - memory (``memory`` lets the sup cover the recent
    past that a steady-state error still remembers, a few 1/wo).
    """
    dt = out.t[1] - out.t[0]
    rate = jnp.abs(jnp.diff(out.f_true, axis=0)) / dt  # (n-1, 2)
    mask = _window(out, t_start, memory)[1:, None]
    return jnp.max(jnp.where(mask, rate, 0.0), axis=0)


def steady_observer_error(out, t_start):
    """max over t >= t_start of |xi tilde_i| per joint and component, shape (2, 3)."""
    err = jnp.abs(observer_errors(out))
    mask = _window(out, t_start)[:, None, None]
    return jnp.max(jnp.where(mask, err, 0.0), axis=0)


# ----------------------------------------------------------------------------------------
# Theorem 2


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
        one_minus = jnp.where(x >= 2, (x - 1) * jnp.exp(-x),
                              jnp.maximum(jnp.abs(1 - x) * jnp.exp(-x), np.exp(-2.0)))
        b1 = b1 + one_plus * e0[..., 0] + xe * e0[..., 1] / wc
        b2 = b2 + wc * xe * e0[..., 0] + one_minus * e0[..., 1]
    return jnp.stack([b1, b2], axis=-1)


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
    ``tracking_bound`` with the free response of e(t0) (valid for t >= t0)}.
    """
    wo, wc, delta, delta_apriori, xi_start, e_start = (
        jnp.asarray(x, jnp.result_type(float)) for x in (wo, wc, delta, delta_apriori,
                                                         xi_start, e_start))
    sigma = theorem1_bound(wo, delta, xi_start, alpha)
    lam = theorem2_bound(wc, sigma, jnp.sum(e_start, axis=-1))
    return {"sigma": sigma, "sigma_apriori": theorem1_bound(wo, delta_apriori, xi_start, alpha),
            "lambda_paper": lam, "lambda_steady": tracking_bound(wc, sigma, e_start, 0.0)}


def tracking_errors(out):
    """Joint tracking errors e = (q_ref - q, qd_ref - qd), shape (n, 2, 2) (rad, rad/s).

    The reference velocity is not stored in a ``Trajectory``; it is recovered as the
    central difference of ``q_ref`` (exact to O(dt^2) for the smooth plan).
    """
    dt = out.t[1] - out.t[0]
    qd_ref = jnp.gradient(out.q_ref, dt, axis=0)
    return jnp.stack([out.q_ref - out.q, qd_ref - out.qd], axis=-1)


def steady_tracking_error(out, t_start):
    """max over t >= t_start of |e1|, |e2| per joint, shape (2, 2)."""
    e = jnp.abs(tracking_errors(out))
    mask = _window(out, t_start)[:, None, None]
    return jnp.max(jnp.where(mask, e, 0.0), axis=0)


# ----------------------------------------------------------------------------------------
# Local stability of the full nonlinear discrete loop


def operating_point(arm, gains: LADRCGains, ref, k, scenario):
    """Plant and controller state on the reference at sample k (perfect tracking).

    q = q_r, qd = qd_r; the torque is the inverse dynamics of the scenario's plant,
    u* = M(q_r) qdd_r + N + G + friction(qd_r) - d(t_k); the observer holds the exact
    extended state z* = (q_r, qd_r, qdd_r - b0 u*), for which law (23) returns u*.

    Returns
    -------
    (PlantState, LADRCState, StepInput)
    """
    from ladrc_jax import scenarios as sc
    from ladrc_jax.controllers import LADRCState
    from ladrc_jax.loop import PlantState, StepInput, plant_arm

    true_arm = plant_arm(arm, scenario)
    q, qd, qdd, t = ref.q[k], ref.qd[k], ref.qdd[k], ref.t[k]
    u = (mass_matrix(true_arm, q) @ qdd + bias_forces(true_arm, q, qd)
         + sc.friction(scenario, qd) - sc.disturbance(scenario, t))
    z = jnp.stack([q, qd, qdd - jnp.asarray(gains.b0, u.dtype) * u], axis=-1)
    inp = StepInput(jnp.asarray(k), t, q, qd, qdd, jnp.zeros_like(q))
    return PlantState(q, qd), LADRCState(z, u), inp


def loop_jacobian(arm, gains: LADRCGains, ref, k, scenario=None, *, dt, integrator="rk4",
                  substeps=1, eso="zoh"):
    """Jacobian of one closed-loop step at the reference sample k, shape (n_x, n_x).

    The state is (plant, controller) of ``ladrc_jax.loop.closed_loop`` flattened with
    ``jax.flatten_util.ravel_pytree``: (q, qd, z (2, 3), u_prev) = 12 entries, linearised at
    ``operating_point`` with forward-mode ``jax.jacfwd``. ``k`` may be traced (vmappable).
    """
    from ladrc_jax import scenarios as sc
    from ladrc_jax.loop import LoopOptions, closed_loop
    from ladrc_jax.params import as_arrays

    if not isinstance(gains, LADRCGains):
        raise TypeError(f"gains must be LADRCGains, got {type(gains).__name__}")
    scenario = sc.scenario("nominal") if scenario is None else scenario
    arm, gains = as_arrays(arm), as_arrays(gains)
    init, step = closed_loop(arm, gains, scenario, dt=dt,
                             options=LoopOptions(integrator, substeps, eso))
    plant, ctrl, inp = operating_point(arm, gains, ref, k, scenario)
    params, _, _ = init(plant.q, inp.noise)
    x0, unravel = ravel_pytree((plant, ctrl))

    def f(x):
        p, c = unravel(x)
        p2, c2, _ = step(params, p, c, inp)
        return ravel_pytree((p2, c2))[0]

    return jax.jacfwd(f)(x0)


def loop_spectral_radius(arm, gains: LADRCGains, ref, samples=None, scenario=None, *, dt,
                         integrator="rk4", substeps=1, eso="zoh"):
    """Spectral radius of ``loop_jacobian`` at each reference sample in ``samples``, (m,).

    ``samples`` defaults to 16 indices spread evenly over the reference. The maximum is the
    frozen-time local stability indicator of the nonlinear loop (< 1: locally stable).
    Jitted (``dt``, ``integrator``, ``substeps``, ``eso`` static); vmappable over gains.
    """
    from ladrc_jax import scenarios as sc

    n = ref.t.shape[0]
    samples = np.linspace(0, n - 1, 16).astype(int) if samples is None else samples
    scenario = sc.scenario("nominal") if scenario is None else scenario
    return _loop_radius(arm, gains, ref, jnp.asarray(samples), scenario, dt=float(dt),
                        integrator=integrator, substeps=substeps, eso=eso)


@partial(jax.jit, static_argnames=("dt", "integrator", "substeps", "eso"))
def _loop_radius(arm, gains, ref, samples, scenario, *, dt, integrator, substeps, eso):
    def one(k):
        J = loop_jacobian(arm, gains, ref, k, scenario, dt=dt, integrator=integrator,
                          substeps=substeps, eso=eso)
        return jnp.max(jnp.abs(jnp.linalg.eigvals(J)))

    return jax.vmap(one)(samples)
