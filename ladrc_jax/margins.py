"""Frequency-domain analysis of each joint's discrete loop: margins, sensitivity, noise gain.

The loop of one joint is the linearisation ``ladrc_jax.theory.linear_closed_loop`` uses: the
plant y'' = b u (b = (M(q)^-1)_jj at the operating point) sampled with a zero-order hold at
T, and the controller of ``ladrc_jax.controllers`` with the reference set to zero, which is a
linear discrete system from the measured angle y to the torque u:

- LADRC, ``eso="zoh"`` / ``"euler"`` (current observers): with x_k = z_{k-1},
  z_k = (Phi + Gamma_u K) x_k + Gamma_y y_k and u_k = K z_k, so
  A_c = Phi + Gamma_u K, B_c = Gamma_y, C_c = K A_c, D_c = K Gamma_y;
- LADRC, ``eso="euler_delayed"``: x_k = z_k, u_k = K z_k, z_{k+1} = A_c z_k + Gamma_y y_k
  (C_c = K, D_c = 0);
- PID (derivative on measurement, filter ``tf``, backward Euler, the integrator without the
  anti-windup clamp): state (integral, previous y, filtered derivative);

where K = -(wc^2, 2 wc, 1) / b0 and the observer sees the controller's own torque (the
observer's u is the commanded torque: an actuator gain error is a change of b).

The loop is broken at the plant input: L(z) = -C(z) P(z), u = C(z) y. Then

    S = 1 / (1 + L),  T = L / (1 + L),  noise -> torque  N = C / (1 + L)

(N maps sensor noise on y to u, in N m per rad). The margins, for the loop in negative
feedback:

- gain margins: at each phase crossover (L real and negative) the factor k = 1 / |L| that
  puts L at -1; the upper margin is the smallest k > 1 (dB > 0: how much more loop gain,
  i.e. true b above its value, is tolerated), the lower margin the largest k < 1 (dB < 0:
  how much less: LADRC loops are conditionally stable, and a b far below b0 is what
  threatens them); +inf / -inf dB when there is no such crossover (the exact plant's zero
  at z = -1, where L vanishes at the Nyquist frequency, is none);
- phase margin: 180 deg + arg L at each gain crossover (|L| = 1), wrapped to (-180, 180],
  the smallest over all crossovers; delay margin pm / w_gc (s, and in samples of T), the
  smallest over all crossovers (a pure delay e^{-j w d} in the loop);
- peak sensitivity Ms = max_w |S| = 1 / min_w |1 + L| (the distance of L from -1);
- noise gain: the RMS torque per unit RMS of white sensor noise on y (N m per rad), the H2
  norm sqrt(D^2 + C W C^T) of the closed loop from noise to u, with W the solution of the
  discrete Lyapunov equation W = A W A^T + B B^T.

Numerics. Transfer functions are polynomials in the shifted variable w = z - 1 (the delta
operator), evaluated at w = e^{j w T} - 1 = -2 sin^2(w T / 2) + j sin(w T); for fast sampling
the poles cluster at z = 1, where polynomials in z lose every digit and polynomials in w keep
them. Crossovers are bracketed on a log-spaced grid of ``n_grid`` frequencies over
``decades`` decades below the Nyquist frequency pi / T, then refined by bisection in log w;
the minimum of |1 + L| by golden-section search around the grid minimum. Every function is
pure ``jnp``: ``jit`` and ``vmap`` go through the gains, b and dt; gradients follow the
refined crossovers by one implicit-function (Newton) correction, so d(pm)/d(gains) is the
derivative of the true crossover, not of the grid point. Only a bounded number (``MAX_CROSS``)
of crossovers of each kind is kept.

``envelope`` samples the operating envelope (theta2 along the planned reference x a payload
range); ``envelope_margins`` / ``worst_case`` give the margins at every point and the worst
per joint; ``coupled_margins`` the loop-at-a-time margins of the coupled 2x2 loop.

The state spaces and transfer functions the margins start from are in
``ladrc_jax.loop_models`` (re-exported here).

One module past 400 lines: the single-joint margins, the envelope's and the coupled loop's
share one numerical scheme (the delta-operator response, the crossover search and its
implicit-function gradient); splitting them would split that scheme.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.linear_loop import (
    PLANTS,  # noqa: F401  (re-exported)
    eigenvalues,
)
from ladrc_jax.loop_models import (  # noqa: F401  (re-exported: the loop models)
    SISO,
    Loop,
    charpoly,
    closed_loop_ss,
    controller_ss,
    delta_point,
    frequency_response,
    joint_loop,
    ladrc_ss,
    loop_value,
    make_loop,
    pid_ss,
    plant_ss,
    polyval,
    tf_delta,
)

N_GRID = 512
DECADES = 5.0
MAX_CROSS = 4
_BISECT = 24  # halvings of a grid interval (ratio 1.023 at the defaults)
_GOLDEN = 30



class Margins(NamedTuple):
    """Stability margins of one loop (or arrays of them under ``vmap``).

    Attributes
    ----------
    stable : bool, closed-loop spectral radius < 1.
    radius : closed-loop spectral radius.
    gain_margin_up_db : upper gain margin (dB, >= 0; inf when there is none).
    gain_margin_down_db : lower gain margin (dB, <= 0; -inf when there is none).
    phase_margin_deg : smallest phase margin over the gain crossovers (deg; inf if none).
    delay_margin_s : smallest pm / w_gc over the gain crossovers (s; inf if none).
    delay_margin_samples : delay margin in samples of T.
    ms : peak sensitivity max |S|.
    crossover_rad_s : gain-crossover frequency of the smallest phase margin (rad/s).
    ms_rad_s : frequency of the peak sensitivity (rad/s).
    noise_to_torque : RMS torque per RMS of white sensor noise (N m per rad).
    """

    stable: Any
    radius: Any
    gain_margin_up_db: Any
    gain_margin_down_db: Any
    phase_margin_deg: Any
    delay_margin_s: Any
    delay_margin_samples: Any
    ms: Any
    crossover_rad_s: Any
    ms_rad_s: Any
    noise_to_torque: Any



# ------------------------------------------------------------------------------------------
# margins


def frequency_grid(dt, n: int = N_GRID, decades: float = DECADES):
    """Log-spaced frequencies (n,) from 10^-decades x Nyquist up to pi / T (rad/s)."""
    dt = jnp.asarray(dt, jnp.result_type(float))
    top = jnp.log(jnp.pi / dt)
    return jnp.exp(jnp.linspace(top - decades * np.log(10.0), top, n))


def _bisect(g, lo, hi):
    """Root of g in [lo, hi] (log omega), g(lo), g(hi) of opposite signs; vectorised."""
    def body(_, c):
        lo, hi, glo = c
        mid = 0.5 * (lo + hi)
        gm = g(mid)
        left = jnp.sign(gm) == jnp.sign(glo)
        return jnp.where(left, mid, lo), jnp.where(left, hi, mid), jnp.where(left, gm, glo)

    lo, hi, _ = jax.lax.fori_loop(0, _BISECT, body, (lo, hi, g(lo)))
    return 0.5 * (lo + hi)


def _polish(g, x):
    """x - g(x) / g'(x) at a refined root x held constant: the same value, and the gradient
    of the root with respect to whatever g closes over (implicit-function theorem)."""
    x = jax.lax.stop_gradient(x)
    gv, gd = jax.jvp(g, (x,), (jnp.ones_like(x),))
    safe = jnp.where(gd == 0, 1.0, gd)
    return x - jnp.where(gd == 0, 0.0, gv / safe)


def _crossings(g, g_fixed, mask_extra, log_grid):
    """Up to MAX_CROSS roots of g between grid points: (log omega (K,), valid (K,)).

    The sign scan and the bisection use ``g_fixed`` (the same values, no derivatives): only
    the polishing step carries the derivative of the root."""
    gv = g_fixed(log_grid)
    change = (jnp.sign(gv[:-1]) != jnp.sign(gv[1:])) & (gv[:-1] != 0)
    change = change & mask_extra
    idx = jnp.nonzero(change, size=MAX_CROSS, fill_value=0)[0]
    valid = jnp.arange(MAX_CROSS) < jnp.sum(change)
    root = _bisect(g_fixed, log_grid[idx], log_grid[idx + 1])
    return _polish(g, root), valid


def _golden_min(f, lo, hi):
    """Minimiser of f on [lo, hi] by golden-section search (log omega)."""
    r = 0.5 * (np.sqrt(5.0) - 1.0)

    def body(_, c):
        lo, hi = c
        a, b = hi - r * (hi - lo), lo + r * (hi - lo)
        left = f(a) < f(b)
        return jnp.where(left, lo, a), jnp.where(left, b, hi)

    lo, hi = jax.lax.fori_loop(0, _GOLDEN, body, (lo, hi))
    return jax.lax.stop_gradient(0.5 * (lo + hi))


def noise_gain(ctrl: SISO, plant: SISO):
    """H2 norm of the closed loop from white sensor noise on y to u (N m per rad).

    sqrt(D^2 + C W C^T) with W = A W A^T + B B^T solved through (I - A kron A) vec W =
    vec(B B^T); the state is rescaled by the diagonal of A's row norms first. ``inf`` when the
    closed loop is not stable.
    """
    cl = closed_loop_ss(ctrl, plant)
    A, B, C, D = cl
    n = A.shape[-1]
    s = jnp.maximum(jnp.max(jnp.abs(A), axis=1), jnp.abs(B))  # similarity scaling
    s = jnp.where(s > 0, s, 1.0)
    A, B, C = A / s[:, None] * s[None, :], B / s, C * s
    lhs = jnp.eye(n * n, dtype=A.dtype) - jnp.kron(A, A)
    W = jnp.linalg.solve(lhs, jnp.outer(B, B).reshape(-1)).reshape(n, n)
    h2 = D**2 + C @ W @ C
    stable = jnp.max(jnp.abs(eigenvalues(jax.lax.stop_gradient(cl.A)))) < 1.0
    return jnp.where(stable & (h2 >= 0), jnp.sqrt(jnp.where(h2 >= 0, h2, 0.0)), jnp.inf)


def margins_from_response(resp, dt, radius, n_grid: int = N_GRID,
                          decades: float = DECADES, resp_fixed=None) -> Margins:
    """Margins of a loop given its response ``resp(log_omega) -> L`` (complex, vectorised).

    ``radius`` is the closed-loop spectral radius (stability); the noise gain is left nan
    (``loop_margins`` fills it). ``resp_fixed``, if given, is the same response with its
    parameters held constant (``jax.lax.stop_gradient``): the grid scans, bisections and the
    golden-section search, whose results carry no derivative, run on it, so that ``jvp`` /
    ``jacfwd`` of the margins neither traces nor evaluates tangents through those loops. The
    values and derivatives are the same either way.
    """
    resp_fixed = resp if resp_fixed is None else resp_fixed
    dt = jnp.asarray(dt, jnp.result_type(float))
    log_grid = jnp.log(frequency_grid(dt, n_grid, decades))
    Lg = resp(log_grid)
    Lg_fixed = resp_fixed(log_grid)

    # phase crossovers: Im L = 0 with Re L < 0 (and the Nyquist frequency, where L is real)
    def g_phase(x, resp=resp):
        return jnp.imag(resp(x))

    neg = (jnp.real(Lg_fixed[:-1]) < 0) | (jnp.real(Lg_fixed[1:]) < 0)
    x_pc, v_pc = _crossings(g_phase, partial(g_phase, resp=resp_fixed), neg, log_grid)
    L_pc = resp(x_pc)
    v_pc = v_pc & (jnp.real(L_pc) < 0)
    x_pc = jnp.concatenate([x_pc, log_grid[-1:]])
    L_pc = jnp.concatenate([L_pc, Lg[-1:]])
    v_pc = jnp.concatenate([v_pc, jnp.real(Lg[-1:]) < 0])
    # the ZOH of y'' = b u has a zero at z = -1: there L is 0 up to rounding (|L| ~ 1e-16, of
    # either sign), which is no crossover (it read as a 320 dB upper margin); a true one keeps
    # |L| comparable to its value one grid step lower
    step = log_grid[1] - log_grid[0]
    v_pc = v_pc & (jnp.abs(L_pc) > jnp.sqrt(jnp.finfo(Lg.dtype).eps) * jnp.abs(resp(x_pc - step)))
    mag = jnp.abs(jnp.where(v_pc, L_pc, 1.0))
    gm_db = -20.0 * jnp.log10(jnp.where(mag > 0, mag, 1e-300))
    up = v_pc & (gm_db > 0)
    down = v_pc & (gm_db < 0)
    gm_up = jnp.min(jnp.where(up, gm_db, jnp.inf))
    gm_down = jnp.max(jnp.where(down, gm_db, -jnp.inf))

    # gain crossovers: log |L|^2 = 0
    def g_mag(x, resp=resp):
        L = resp(x)
        return jnp.log(jnp.real(L) ** 2 + jnp.imag(L) ** 2)

    x_gc, v_gc = _crossings(g_mag, partial(g_mag, resp=resp_fixed),
                            jnp.ones(log_grid.shape[0] - 1, bool), log_grid)
    L_gc = resp(x_gc)
    pm = jnp.degrees(jnp.angle(-jnp.where(v_gc, L_gc, -1.0)))  # 180 + arg L in (-180, 180]
    w_gc = jnp.exp(x_gc)
    dm = jnp.where(pm > 0, jnp.radians(pm) / w_gc, 0.0)
    pm_min = jnp.min(jnp.where(v_gc, pm, jnp.inf))
    i_pm = jnp.argmin(jnp.where(v_gc, pm, jnp.inf))
    dm_min = jnp.min(jnp.where(v_gc, dm, jnp.inf))

    # peak sensitivity: min |1 + L|
    dist = jnp.abs(1.0 + Lg_fixed)
    i = jnp.argmin(dist)
    lo = log_grid[jnp.maximum(i - 1, 0)]
    hi = log_grid[jnp.minimum(i + 1, log_grid.shape[0] - 1)]

    def d2(x, resp=resp):
        L = resp(x)
        return (1.0 + jnp.real(L)) ** 2 + jnp.imag(L) ** 2

    x_ms = _golden_min(partial(d2, resp=resp_fixed), lo, hi)
    ms = 1.0 / jnp.sqrt(d2(x_ms))
    return Margins(radius < 1.0, radius, gm_up, gm_down, pm_min, dm_min, dm_min / dt, ms,
                   jnp.where(jnp.any(v_gc), w_gc[i_pm], jnp.nan), jnp.exp(x_ms),
                   jnp.full_like(ms, jnp.nan))


def loop_margins(ctrl: SISO, plant: SISO, dt, n_grid: int = N_GRID,
                 decades: float = DECADES) -> Margins:
    """``Margins`` of the loop L = -C P (module docstring); pure jnp, vmappable."""
    loop = make_loop(ctrl, plant, dt)
    # the radius decides stability only: no derivative (eig has none in reverse mode)
    radius = jnp.max(jnp.abs(eigenvalues(
        jax.lax.stop_gradient(closed_loop_ss(ctrl, plant).A))))
    fixed = jax.lax.stop_gradient(loop)
    m = margins_from_response(partial(loop_value, loop), dt, radius, n_grid, decades,
                              resp_fixed=partial(loop_value, fixed))
    return m._replace(noise_to_torque=noise_gain(ctrl, plant))


def joint_margins(gains, joint: int, b, dt, eso: str = "zoh", plant: str = "exact",
                  n_grid: int = N_GRID) -> Margins:
    """``Margins`` of joint ``joint`` of ``gains`` around y'' = b u (b in rad/s^2 per N m)."""
    return loop_margins(controller_ss(gains, joint, dt, eso), plant_ss(b, dt, plant), dt,
                        n_grid)


# ------------------------------------------------------------------------------------------
# operating envelope


class Envelope(NamedTuple):
    """Operating points of the loop analysis.

    Attributes
    ----------
    theta2 : (n,) elbow angles (rad).  payload : (m,) tip masses (kg).
    b : (m, n, 2) true input gains diag(M^-1) at each (payload, theta2), per joint.
    """

    theta2: Any
    payload: Any
    b: Any


DEFAULT_PAYLOADS = (0.0, 0.75, 1.5)


def envelope(arm, reference=None, payloads=DEFAULT_PAYLOADS, n_theta: int = 16,
             theta2=None) -> Envelope:
    """The envelope: theta2 samples along ``reference`` (or given) x ``payloads``.

    With a ``Reference``, ``n_theta`` values evenly spaced between the smallest and largest
    theta2 it visits (the path is continuous, so each is visited; the hanging start
    theta2 = 0 is included when it is visited). ``theta2`` (rad) overrides. M depends on q
    only through theta2, so b is exact at these points.
    """
    from ladrc_jax.dynamics import input_gains
    from ladrc_jax.value_cache import cached

    if theta2 is None:
        if reference is None:
            from ladrc_jax.planner import octagon_reference

            reference = octagon_reference(arm)
        th = np.asarray(reference.q)[:, 1]
        theta2 = np.linspace(th.min(), th.max(), int(n_theta))
        if th.min() <= 0.0 <= th.max():
            theta2 = np.unique(np.append(theta2, 0.0))
    theta2 = np.atleast_1d(np.asarray(theta2, float))
    payloads = np.atleast_1d(np.asarray(payloads, float))
    q = np.stack([np.zeros_like(theta2), theta2], axis=-1)

    def build():
        return _InputGains(np.stack([np.asarray(input_gains(arm._replace(payload=float(p)), q))
                                     for p in payloads]))

    # on disk with the value cache: op by op, b is some twenty programs that a fresh process
    # traces and looks up (about 10 ms each); one program would round differently
    b = np.asarray(cached("envelope_gains", (arm, payloads, q), build, _InputGains).b)
    return Envelope(theta2, payloads, b)


class _InputGains(NamedTuple):
    b: Any  # (m, n, 2) input gains of an envelope


def envelope_margins(gains, env: Envelope, dt, eso: str = "zoh", plant: str = "exact",
                     n_grid: int = N_GRID) -> Margins:
    """``Margins`` at every envelope point, fields (m, n, 2) (payload, theta2, joint)."""
    b = jnp.asarray(env.b)

    def at(bj, j):
        return joint_margins(gains, j, bj, dt, eso, plant, n_grid)

    # the joint picks its gains by index, so both joints are one vmapped program (half the
    # HLO of a loop over them)
    at_point = jax.vmap(at, in_axes=(0, 0))  # (2,) -> fields (2,)
    return jax.vmap(jax.vmap(at_point, in_axes=(0, None)), in_axes=(0, None))(b, jnp.arange(2))


WORST = {"gain_margin_up_db": "min", "gain_margin_down_db": "max", "phase_margin_deg": "min",
         "delay_margin_s": "min", "delay_margin_samples": "min", "ms": "max",
         "noise_to_torque": "max", "radius": "max"}


def worst_case(m: Margins) -> dict:
    """Worst value per joint over the envelope axes of ``envelope_margins``' output.

    Returns
    -------
    {field: (2,) numpy} for the fields of ``WORST`` (min of margins, max of Ms, noise gain
    and radius), plus ``"stable"`` (2,) bool (every point stable) and ``"argworst"``
    {field: (2, 2) (payload index, theta2 index)}.
    """
    out, arg = {}, {}
    for f, how in WORST.items():
        v = np.asarray(getattr(m, f), float).reshape(-1, 2)
        pick = np.nanargmin if how == "min" else np.nanargmax
        k = pick(np.where(np.isnan(v), np.inf if how == "min" else -np.inf, v), axis=0)
        out[f] = v[k, [0, 1]]
        arg[f] = np.stack(np.unravel_index(k, np.shape(m.ms)[:-1]), axis=-1)
    out["stable"] = np.asarray(m.stable).reshape(-1, 2).all(axis=0)
    out["argworst"] = arg
    return out


def soft_min(x, tau, axis=None):
    """Smooth minimum -tau log sum exp(-x / tau) <= min x (a conservative surrogate)."""
    return -tau * jax.nn.logsumexp(-jnp.asarray(x) / tau, axis=axis)


# ------------------------------------------------------------------------------------------
# the coupled 2x2 loop


def coupled_plant(arm, q, dt):
    """ZOH discretisation of the arm linearised at rest at q: (A (4, 4), B (4, 2)).

    qdd = M(q)^-1 (u - dG/dq dq): the full inverse mass matrix couples the joints and the
    gravity stiffness dG/dq acts as a spring (positive or negative). State (q, qd) offsets.
    """
    import jax.scipy.linalg as jsl

    from ladrc_jax.dynamics import bias_forces, inverse_mass_matrix

    q = jnp.asarray(q, jnp.result_type(float))
    Minv = inverse_mass_matrix(arm, q)
    Kg = jax.jacfwd(lambda qq: bias_forces(arm, qq, jnp.zeros(2, q.dtype)))(q)
    zero, eye = jnp.zeros((2, 2), q.dtype), jnp.eye(2, dtype=q.dtype)
    Ac = jnp.block([[zero, eye], [-Minv @ Kg, zero]])
    Bc = jnp.concatenate([zero, Minv], axis=0)
    big = jnp.zeros((6, 6), q.dtype).at[:4, :4].set(Ac).at[:4, 4:].set(Bc)
    E = jsl.expm(big * dt)
    return E[:4, :4], E[:4, 4:]


def _coupled_matrices(gains, arm, q, dt, eso, open_joint):
    """State space of the 2x2 loop broken at the input of ``open_joint``, the other closed:
    (A, B, C) with input the injected torque v, output -u_open (so L = C (zI - A)^-1 B)."""
    Ap, Bp = coupled_plant(arm, q, dt)
    cs = [controller_ss(gains, j, dt, eso) for j in range(2)]
    nc = 3
    n = 4 + 2 * nc
    A = jnp.zeros((n, n), Ap.dtype).at[:4, :4].set(Ap)
    # measured angle of joint j: x_p[j]; controller j: x_c+ = Ac x_c + Bc y_j
    # u_j = Cc x_c + Dc y_j; the plant sees u_closed from the closed joint and v at the open one
    B = jnp.zeros(n, Ap.dtype)
    C = jnp.zeros(n, Ap.dtype)
    for j, c in enumerate(cs):
        sl = slice(4 + j * nc, 4 + (j + 1) * nc)
        A = A.at[sl, sl].set(c.A).at[sl, j].add(c.B)
        if j == open_joint:
            B = B.at[:4].set(Bp[:, j])
            C = C.at[sl].set(-c.C).at[j].add(-c.D)
        else:
            A = A.at[:4, sl].add(jnp.outer(Bp[:, j], c.C)).at[:4, j].add(Bp[:, j] * c.D)
    return A, B, C


def coupled_margins(gains, arm, q, dt, eso: str = "zoh", n_grid: int = N_GRID) -> Margins:
    """Loop-at-a-time margins of the coupled loop at q (rad), fields (2,) per broken joint.

    Joint j's loop is broken at its plant input while the other joint's loop stays closed,
    around ``coupled_plant`` (full M^-1 and gravity stiffness at q). Loop-at-a-time rather
    than a multivariable disk margin: each joint has its own actuator and its own gain error
    (b varies per joint), which is exactly a perturbation at one input with the other loop
    working; a simultaneous diagonal disk margin would need a structured singular value.
    The noise gain is that of joint j's own noise to its torque with both loops closed.
    """
    out = []
    for j in range(2):
        A, B, C = _coupled_matrices(gains, arm, q, dt, eso, j)
        n = A.shape[-1]

        def resp(x, A=A, B=B, C=C, n=n):
            z = jnp.exp(1j * jnp.exp(x) * dt)
            M = z[..., None, None] * jnp.eye(n) - A
            return jnp.einsum("i,...i->...", C,
                              jnp.linalg.solve(M, jnp.broadcast_to(B, z.shape + (n,))[..., None]
                                               )[..., 0])

        A_cl = A + jnp.outer(B, -C)  # v = -(output) = u_open
        radius = jnp.max(jnp.abs(eigenvalues(A_cl)))
        m = margins_from_response(resp, dt, radius, n_grid)
        out.append(m._replace(noise_to_torque=jnp.asarray(jnp.nan, m.ms.dtype)))
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *out)
