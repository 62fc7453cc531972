"""Joint references of a Cartesian path by closed-loop inverse kinematics, section 2.2
of the paper (eq. 9-15, Figure 2).

CLIK (eq. 15)

    qd_r = J(q_r)^-1 (v_r + alpha (x_r - fk(q_r))),   q_r = integral of qd_r (eq. 12),

integrated with RK4 at the control period (``clik_reference``). The paper's start A lies on the
singular set det J = 0 (eq. 13). The paper escapes it with theta2_dot = c2 while
|theta2| <= delta and takes theta1_dot from the x row of eq. (9) (``escape="paper"``); the
reference acceleration then jumps where theta2 leaves the band (40.6 rad/s^2 on the default
plan). The default escape (``escape="blend"``) is C^3 instead: over [0, T] (``blend_time``,
0.15 s) the reference is q_e(t) + S(t/T) (q_ik(t) - q_e(t)), where q_e is the paper's escape
from A at rate c2, q_ik the inverse kinematics of the path (which satisfies both rows of eq. 9)
and S the septic smooth step (``time_warp.septic_step``), whose first three derivatives vanish
at both ends; CLIK takes over at T from q_ik(T). The band is |theta2 - 2k pi| <= delta. The
reference acceleration qdd_r is the exact time derivative of the velocity (eq. 11 plus the
alpha term along the CLIK flow, the closed-form derivative of the blend), so (q_r, qd_r, qdd_r)
are mutually consistent. A path started from rest by the time warp (``start_ramp``) is
integrated along the warped path, the blend running in the plan's time sigma(t).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.kinematics import forward_kinematics, inverse_kinematics, jacobian, jacobian_dot
from ladrc_jax.limits import padded_steps
from ladrc_jax.params import ArmParams, check_finite, check_range, check_shape
from ladrc_jax.precision import float64
from ladrc_jax.reference import Reference
from ladrc_jax.time_warp import chain_rule, septic_step_derivatives, time_warp

DEFAULT_CLIK_ALPHA = 50.0  # CLIK error gain of eq. (15) (1/s)

ESCAPES = ("blend", "paper")


@jax.jit
def wrap_angle(a):
    """a - 2 k pi, the signed distance (rad) from the nearest multiple of 2 pi."""
    return a - 2 * jnp.pi * jnp.round(a / (2 * jnp.pi))


def _solve2(J, c):
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    return jnp.stack(
        [(J[1, 1] * c[0] - J[0, 1] * c[1]) / det, (J[0, 0] * c[1] - J[1, 0] * c[0]) / det]
    )


def _clik_velocity(arm, q, p, v, r, alpha):
    """CLIK joint velocity of eq. (15): J(q)^-1 (v + r alpha (p - fk(q))), r = d sigma / dt
    of the time warp (1 without one; ``v`` is the warped path's velocity)."""
    return _solve2(jacobian(arm, q), v + r * alpha * (p - forward_kinematics(arm, q)))


def _paper_velocity(arm, q, p, v, r, alpha, delta, c2):
    """Eq. (15) with the paper's escape of eq. (13): inside |theta2 - 2k pi| <= delta,
    theta2_dot = r c2 and theta1_dot from the x row of eq. (9) (r as in ``_clik_velocity``)."""
    cmd = v + r * alpha * (p - forward_kinematics(arm, q))
    J = jacobian(arm, q)
    near = jnp.abs(wrap_angle(q[1])) <= delta
    safe = jnp.where(near, jnp.eye(2, dtype=J.dtype), J)
    esc1 = (cmd[0] - J[0, 1] * r * c2) / J[0, 0]
    return jnp.where(near, jnp.stack([esc1, r * c2 + 0.0 * esc1]), _solve2(safe, cmd))


def _clik_scan(velocity, q0, rows, dt):
    """RK4 of qd = velocity(q, p, v, r) along the path rows; (q, qd, qdd) at each step.

    ``rows`` = (p, v, a, r, dr) at t_k, (p, v, r) at t_k + dt/2 and at t_k + dt, time-first
    (r, dr: d sigma / dt and d2 sigma / dt2 of the time warp). The acceleration is the exact
    derivative of the velocity along the flow: the jvp of ``velocity`` in (q, p, v, r) with
    tangents (qd, v, a, dr).
    """

    def step(q, row):
        p0, v0, a0, r0, dr0, ph, vh, rh, p1, v1, r1 = row
        w, wdot = jax.jvp(velocity, (q, p0, v0, r0), (velocity(q, p0, v0, r0), v0, a0, dr0))
        k2 = velocity(q + dt / 2 * w, ph, vh, rh)
        k3 = velocity(q + dt / 2 * k2, ph, vh, rh)
        k4 = velocity(q + dt * k3, p1, v1, r1)
        return q + dt / 6 * (w + 2 * k2 + 2 * k3 + k4), (q, w, wdot)

    return jax.lax.scan(step, q0, rows)[1]


def _rows(P, V, A, k0: int, n: int, dt, start_ramp: float):
    """Per-step rows of ``_clik_scan`` for steps k0 .. n - 1 from half-step tables."""
    i = 2 * jnp.arange(k0, n)
    _, R, dR = time_warp(jnp.arange(2 * n + 1) * (dt / 2), start_ramp)
    at_k = (P[i], V[i], A[i], R[i], dR[i])
    return (*at_k, P[i + 1], V[i + 1], R[i + 1], P[i + 2], V[i + 2], R[i + 2])


@jax.jit
def ik_branch(arm: ArmParams, p, elbow):
    """Analytic inverse kinematics with cos(theta2) clipped to [-1, 1] (round-off at the
    workspace boundary); ``elbow`` = +1 / -1 for the theta2 >= 0 / <= 0 branch
    (``kinematics.inverse_kinematics`` with ``clip=True``)."""
    return inverse_kinematics(arm, p, elbow, clip=True)


def _blend(arm, q0, P, V, A, kb: int, dt, c2, ramp_time: float, blend_time, start_ramp: float):
    """The smooth escape from a singular start at samples k = 0 .. kb.

    In the plan's own time s: q(s) = q_e(s) + S(s / T) (q_ik(s) - q_e(s)), T = ``blend_time``,
    S = ``septic_step``, where q_e(s) = q0 + s w_e is the paper's escape (theta2_dot = c2,
    theta1_dot from the tangential row of eq. 9 at q0) and q_ik(s) the inverse kinematics of
    the path on the branch sign(c2) (plus the whole turns 2k pi that q0 carries), with
    qd_ik = J^-1 v and qdd_ik = J^-1 (a - J_dot qd_ik) (eq. 10-11). ``ramp_time`` > 0
    replaces q_e by q0 + E(s) w_e, whose rate rises from rest to w_e over ramp_time
    (E = ``time_warp`` of s with ramp_time). The reference is q(sigma(t)) (``time_warp``
    with ``start_ramp``; the tables P, V, A are the warped path already), and kb is the
    first sample with sigma >= T.
    q, qd, qdd are the closed-form time derivatives; at t = 0, where J is singular, every
    term carrying q_ik has the factor S(0) = S'(0) = S''(0) = 0 and is dropped.
    """
    L = arm.l1 + arm.l2
    s12, c12 = jnp.sin(q0[0] + q0[1]), jnp.cos(q0[0] + q0[1])
    w_e = jnp.stack([(c12 * V[0, 0] + s12 * V[0, 1] - arm.l2 * c2) / L, c2])
    k = jnp.arange(kb + 1)
    t = (k * dt)[:, None]
    warp = time_warp(t, start_ramp)
    E, dE, d2E = chain_rule(*time_warp(warp[0], ramp_time), *warp) if ramp_time > 0 else warp
    # Where the path is still on the outer circle to round-off (t = 0, and the first few
    # microseconds of a warped start), J is singular: a regular point stands in there and
    # the terms carrying q_ik are dropped (their weights S, S', S'' are below 1e-12 there).
    reach = jnp.linalg.norm(P[2 * k], axis=-1)
    pos = ((k > 0) & (reach < L * (1 - 1e-12)))[:, None]
    p = jnp.where(pos, P[2 * k], P[2 * kb])
    v, a = jnp.where(pos, V[2 * k], 0.0), jnp.where(pos, A[2 * k], 0.0)
    q_ik = ik_branch(arm, p, jnp.sign(c2)) + (q0 - wrap_angle(q0))  # q0's turns
    J = jacobian(arm, q_ik)
    qd_ik = jax.vmap(_solve2)(J, v)
    jdot_qd = jnp.einsum("kij,kj->ki", jacobian_dot(arm, q_ik, qd_ik), qd_ik)
    qdd_ik = jax.vmap(_solve2)(J, a - jdot_qd)
    T = blend_time
    S, dS, d2S = septic_step_derivatives(warp[0] / T)
    S, dS, d2S = (jnp.where(pos, x, 0.0) for x in chain_rule(S, dS / T, d2S / T**2, *warp))
    q_e, qd_e, qdd_e = q0 + E * w_e, dE * w_e, d2E * w_e
    gap, dgap = q_ik - q_e, qd_ik - qd_e
    q = q_e + S * gap
    qd = qd_e + dS * gap + S * dgap
    qdd = qdd_e + d2S * gap + 2 * dS * dgap + S * (qdd_ik - qdd_e)
    return q, qd, qdd


@partial(jax.jit, static_argnames=("n", "kb", "escape", "ramp_time", "start_ramp"))
def _reference(
    arm, P, V, A, q0, dt, alpha, delta, c2, blend_time, n, kb, escape, ramp_time, start_ramp
):
    if escape == "paper":
        vel = partial(_paper_velocity, arm, alpha=alpha, delta=delta, c2=c2)
    else:
        vel = partial(_clik_velocity, arm, alpha=alpha)
    if kb == 0:
        q, qd, qdd = _clik_scan(vel, q0, _rows(P, V, A, 0, n, dt, start_ramp), dt)
    else:
        kb = min(kb, n - 1)
        blend = _blend(arm, q0, P, V, A, kb, dt, c2, ramp_time, blend_time, start_ramp)
        if n - 1 > kb:  # CLIK from the inverse kinematics at t = T, where the blend ends
            start = ik_branch(arm, P[2 * kb], jnp.sign(c2)) + (q0 - wrap_angle(q0))
            clik = _clik_scan(vel, start, _rows(P, V, A, kb, n, dt, start_ramp), dt)
            q, qd, qdd = (jnp.concatenate([b[:-1], c]) for b, c in zip(blend, clik, strict=True))
        else:
            q, qd, qdd = (b[:n] for b in blend)
    t = jnp.arange(n, dtype=dt.dtype) * dt
    return Reference(t, q, qd, qdd, P[0 : 2 * n : 2], V[0 : 2 * n : 2], A[0 : 2 * n : 2])


def clik_alpha(dt: float) -> float:
    """Default CLIK gain (1/s): ``DEFAULT_CLIK_ALPHA``, capped at 0.5 / dt so that
    alpha dt < 1 holds at every allowed control period."""
    return min(DEFAULT_CLIK_ALPHA, 0.5 / float(dt))


def clik_reference(
    arm: ArmParams,
    dt: float,
    P,
    V,
    A,
    *,
    q0=None,
    elbow: int | None = None,
    alpha: float | None = None,
    delta: float = 0.05,
    c2: float = 1.0,
    blend_time: float = 0.15,
    ramp_time: float = 0.0,
    escape: str = "blend",
    start_ramp: float = 0.0,
) -> Reference:
    """Joint reference of a sampled Cartesian path by CLIK (eq. 15), RK4 at the period.

    The integration runs in float64 whatever JAX's default dtype (``ladrc_jax.precision``)
    and the result is returned in the default dtype, so a float32 reference does not drift.

    Parameters
    ----------
    arm : ArmParams (l1, l2 used).
    dt : control period (s).
    P, V, A : (2 n + 1, 2) path position (m), velocity (m/s), acceleration (m/s^2) at the
        half steps t = j dt / 2 (``path_tables``); the reference has n samples.
    q0 : (2,) start joint angles (rad); default the inverse kinematics of P[0] on the
        ``elbow`` branch (default sign(c2)).
    alpha : CLIK error gain (1/s), 0 < alpha dt < 1; default ``clik_alpha(dt)`` (50, or
        0.5 / dt for dt > 0.01 s).
    delta : half-width (rad) of the singular band |theta2 - 2k pi| <= delta. A start in
        the band is singular (eq. 13) and escaped as ``escape`` says; after the escape the
        reference must not come back to the band (ValueError).
    c2 : escape rate theta2_dot at a singular start (rad/s); its sign picks the elbow.
    blend_time : duration T of the smooth escape (s), rounded to whole periods.
    ramp_time : with ``escape="blend"``, the escape's rate rises from rest to c2 over this
        time (s) instead of starting at c2 (0, the default: the paper's step to c2 at t = 0).
    escape : "blend" (default): the C^3 blend from the paper's escape to the inverse
        kinematics of the path over [0, T], CLIK after; "paper": eq. (13) as printed,
        theta2_dot = c2 while in the band, CLIK after (the reference acceleration jumps
        where theta2 leaves the band).
    start_ramp : T_s (s) of the time warp that starts the path from rest (``time_warp``),
        0 for none. P, V, A must be the warped path (``path_tables(..., start_ramp)``); the
        blend then runs in the plan's time sigma(t) (it ends where sigma = blend_time), so
        the reference is the unwarped one at sigma(t).

    Returns
    -------
    Reference with n samples.
    """
    if escape not in ESCAPES:
        raise InputError(f"escape={escape!r} is not allowed; choose one of {ESCAPES}")
    check_range("dt", dt, 0.0, 0.05)
    alpha = clik_alpha(dt) if alpha is None else alpha
    check_range("alpha", alpha, 0.0, 1.0 / dt)  # the CLIK gain, alpha dt <= 1
    check_range("delta", delta, 0.0, 0.5)
    check_range("blend_time", blend_time, 0.0, lo_open=False)
    check_range("ramp_time", ramp_time, 0.0, lo_open=False)
    check_range("start_ramp", start_ramp, 0.0, lo_open=False)
    c2 = float(check_finite("c2", check_shape("c2", c2, ())))
    if c2 == 0:
        raise InputError("c2=0 is out of range; allowed c2 != 0 (rad/s), it escapes theta2 = 0")
    out_dtype = jnp.result_type(float)
    with float64():
        ref = _clik_float64(
            arm,
            dt,
            P,
            V,
            A,
            q0,
            elbow,
            alpha,
            delta,
            c2,
            blend_time,
            ramp_time,
            escape,
            float(start_ramp),
        )
    return Reference(*(jnp.asarray(a, out_dtype) for a in ref))


def _clik_float64(
    arm, dt, P, V, A, q0, elbow, alpha, delta, c2, blend_time, ramp_time, escape, start_ramp
) -> Reference:
    """``clik_reference`` after its checks, inside the float64 context (numpy arrays)."""
    dtype = jnp.float64
    arm = jax.tree_util.tree_map(lambda f: jnp.asarray(f, dtype), arm)
    P, V, A = (np.asarray(x, np.float64) for x in (P, V, A))  # indexed on the host
    n = (P.shape[0] - 1) // 2
    elbow = (1 if c2 > 0 else -1) if elbow is None else elbow
    q0 = np.asarray(ik_branch(arm, P[0], elbow) if q0 is None else q0, np.float64)
    singular = abs(_wrap(q0[1])) <= delta
    kb = int(round(blend_time / dt)) if singular and escape == "blend" else 0
    if singular and escape == "blend" and kb < 2:
        raise InputError(
            f"blend_time={blend_time} is out of range; allowed >= 2 dt = {2 * dt}"
            " (the start is singular)"
        )
    blend_time = kb * dt
    if kb and start_ramp > 0:  # the first sample whose plan time sigma reaches blend_time
        sigma = np.asarray(time_warp(np.arange(n + 1) * dt, start_ramp)[0])
        kb = int(np.argmax(sigma >= blend_time * (1 - 1e-12))) if sigma[-1] >= blend_time else n
    if kb and kb < n and abs(_wrap(np.asarray(ik_branch(arm, P[2 * kb], elbow))[1])) <= delta:
        raise InputError(
            f"blend_time={blend_time}: the path is still within delta={delta} rad"
            " of the singular set when the escape ends; allowed a longer"
            " blend_time or a path that leaves the singular start sooner"
        )
    m = _padded_length(n, kb)
    P, V, A = (np.pad(x, ((0, 2 * (m - n)), (0, 0)), mode="edge") for x in (P, V, A))
    ref = _reference(
        arm,
        P,
        V,
        A,
        q0,
        jnp.asarray(dt, dtype),
        jnp.asarray(alpha, dtype),
        jnp.asarray(delta, dtype),
        jnp.asarray(c2, dtype),
        jnp.asarray(blend_time, dtype),
        m,
        kb,
        escape,
        float(ramp_time),
        start_ramp,
    )
    ref = Reference(*(np.asarray(a)[:n] for a in ref))
    _check_band(ref, delta, kb if escape == "blend" else None)
    return ref


def _wrap(a):
    """``wrap_angle`` on the host (numpy), for the checks made before and after the run."""
    return a - 2 * np.pi * np.round(a / (2 * np.pi))


def _padded_length(n: int, kb: int) -> int:
    """The number of steps ``_reference`` runs for an n-sample reference: ``padded_steps(n)``,
    so that references of nearby lengths share one compiled program. The steps past n
    integrate the path's last sample held (edge-padded tables) and are dropped; the first n
    samples are those of an n-step run, bit for bit, since each step depends only on the
    steps before it. A blend that reaches the last sample (kb >= n - 1) ends the reference
    there, and a longer run would put CLIK at its end: n itself."""
    return n if 0 < kb and kb >= n - 1 else padded_steps(n)


def _check_band(ref: Reference, delta: float, kb: int | None) -> None:
    """After the escape the reference stays out of the singular band and is finite."""
    th = np.abs(_wrap(np.asarray(ref.q[:, 1])))
    if kb is None:  # the paper's escape: the first exit from the band ends it
        outside = np.flatnonzero(th > delta)
        kb = int(outside[0]) if outside.size else th.size
    back = np.flatnonzero(th[kb:] <= delta)
    if back.size or not np.all(np.isfinite(np.asarray(ref.qdd))):
        k = kb + int(back[0]) if back.size else 0
        raise InputError(
            f"path: the joint reference is in the singular band |theta2 - 2k pi|"
            f" <= delta={delta} rad at t = {float(ref.t[k]):.4f} s (or is not"
            " finite); allowed paths that stay clear of the singular circles"
        )
