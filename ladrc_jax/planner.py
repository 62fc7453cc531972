"""Trajectory planning, section 2.2 of the paper (eq. 3-15).

The end effector moves from the hanging start A = (0, -(l1 + l2)) to the first vertex of a
regular octagon, then around the octagon back to that vertex, every leg a rest-to-rest
quintic polynomial (eq. 4-6). Joint references follow Figure 2: closed-loop inverse
kinematics (CLIK, eq. 15)

    qd_r = J(q_r)^-1 (v_r + alpha (x_r - fk(q_r))),   q_r = integral of qd_r (eq. 12),

integrated with RK4 at the control period. A starts on the singular set det J = 0
(eq. 13); while |theta2| <= delta the planner sets theta2_dot = c2 (the paper's escape) and
takes theta1_dot from the x row of eq. (9). The reference acceleration qdd_r is the exact
time derivative of the CLIK velocity along the flow (eq. 11 plus the alpha term), so
(q_r, qd_r, qdd_r) are mutually consistent.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.kinematics import forward_kinematics, jacobian
from ladrc_jax.limits import steps_for
from ladrc_jax.params import (
    ArmParams,
    check_arm,
    check_finite,
    check_range,
    check_shape,
    is_concrete,
)
from ladrc_jax.precision import float64

DEFAULT_CLIK_ALPHA = 50.0  # CLIK error gain of eq. (15) (1/s)


class Reference(NamedTuple):
    """Planned trajectory sampled at the control period; arrays time-first.

    Attributes
    ----------
    t : (n,) time (s).
    q, qd, qdd : (n, 2) joint reference angle (rad), velocity (rad/s), acceleration (rad/s^2).
    x, xd, xdd : (n, 2) Cartesian reference position (m), velocity (m/s), acceleration (m/s^2).
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    x: jax.Array
    xd: jax.Array
    xdd: jax.Array


class OctagonPlan(NamedTuple):
    """Geometry and timing of the octagon path, all documented defaults.

    Attributes
    ----------
    center : (x, y) of the octagon centre (m). Default (0, -0.3).
    radius : circumradius (m). Default 0.1, so the first (bottom) vertex is (0, -0.4).
    approach_time : duration of the leg A -> first vertex (s). Default 1.
    segment_time : duration of each octagon edge (s). Default 1.
    hold_time : rest at the end (s). Default 0.5.
    start_angle : polar angle of the first vertex about the centre (rad); -pi/2 = bottom.
    """

    center: tuple[float, float] = (0.0, -0.3)
    radius: float = 0.1
    approach_time: float = 1.0
    segment_time: float = 1.0
    hold_time: float = 0.5
    start_angle: float = -np.pi / 2

    def vertices(self) -> np.ndarray:
        """(8, 2) octagon vertices (m), counter-clockwise from the first one."""
        ang = self.start_angle + np.arange(8) * np.pi / 4
        return np.stack([self.center[0] + self.radius * np.cos(ang),
                         self.center[1] + self.radius * np.sin(ang)], axis=-1)

    def corner_times(self) -> np.ndarray:
        """(9,) times at which the end effector rests at a vertex (s)."""
        return self.approach_time + np.arange(9) * self.segment_time

    def edge_times(self) -> np.ndarray:
        """(8,) times at which the end effector passes the middle of each edge (s)."""
        return self.approach_time + (np.arange(8) + 0.5) * self.segment_time

    def duration(self) -> float:
        return self.approach_time + 8 * self.segment_time + self.hold_time


def quintic_coefficients(t0, tf, p0, pf, v0=0.0, a0=0.0, vf=0.0, af=0.0) -> np.ndarray:
    """Coefficients c of p(t) = sum_k c[k] t^k solving A c = b of eq. (5).

    Parameters
    ----------
    t0, tf : start and end time (s), tf > t0.
    p0, pf, v0, vf, a0, af : boundary position, velocity, acceleration.

    Returns
    -------
    (6,) coefficients, lowest power first (the paper's a(1)..a(6)).
    """
    if not tf > t0:
        raise InputError(f"quintic: tf={tf} is out of range; allowed tf > t0={t0}")

    def rows(t):
        return [[t**k for k in range(6)],
                [k * t ** (k - 1) if k else 0.0 for k in range(6)],
                [k * (k - 1) * t ** (k - 2) if k > 1 else 0.0 for k in range(6)]]

    A = np.array(rows(float(t0)) + rows(float(tf)))
    b = np.array([p0, v0, a0, pf, vf, af], dtype=float)
    return np.linalg.solve(A, b)


def _segments(arm: ArmParams, plan: OctagonPlan):
    """Waypoints (10, 2) and segment start/end times (9,), (9,) of the whole path."""
    start = np.array([0.0, -(float(arm.l1) + float(arm.l2))])
    verts = plan.vertices()
    pts = np.concatenate([start[None], verts, verts[:1]], axis=0)
    durs = np.array([plan.approach_time] + [plan.segment_time] * 8)
    t_end = np.cumsum(durs)
    return pts, t_end - durs, t_end


def _segment_tables(arm: ArmParams, plan: OctagonPlan):
    """Per-segment quintic coefficients (9, 6, 2) in local time, starts (9,), ends (9,)."""
    pts, t0, t1 = _segments(arm, plan)
    coef = np.zeros((len(t0), 6, 2))
    for j in range(len(t0)):
        for ax in range(2):
            coef[j, :, ax] = quintic_coefficients(0.0, t1[j] - t0[j], pts[j, ax], pts[j + 1, ax])
    return coef, t0, t1


def cartesian_path(t, coef, t0, t1):
    """Position, velocity, acceleration of the piecewise-quintic path at times ``t``.

    Parameters
    ----------
    t : (...) times (s). Before the first segment the start is held; after the last, its end.
    coef, t0, t1 : tables from the planner, (S, 6, 2), (S,), (S,).

    Returns
    -------
    p, v, a : (..., 2) each (m, m/s, m/s^2).
    """
    t = jnp.asarray(t)
    j = jnp.clip(jnp.searchsorted(t1, t, side="right"), 0, t1.shape[0] - 1)
    tau = jnp.clip(t - t0[j], 0.0, t1[j] - t0[j])
    moving = ((t >= t0[j]) & (t <= t1[j]))[..., None]
    c = coef[j]  # (..., 6, 2)
    # Powers by repeated products (no 0 ** -1 in derivatives at tau = 0).
    pw = [jnp.ones_like(tau)]
    for _ in range(5):
        pw.append(pw[-1] * tau)
    zero = jnp.zeros_like(tau)
    powers = jnp.stack(pw, -1)
    dpow = jnp.stack([zero] + [k * pw[k - 1] for k in range(1, 6)], -1)
    ddpow = jnp.stack([zero, zero] + [k * (k - 1) * pw[k - 2] for k in range(2, 6)], -1)
    p = jnp.einsum("...k,...kd->...d", powers, c)
    v = jnp.where(moving, jnp.einsum("...k,...kd->...d", dpow, c), 0.0)
    a = jnp.where(moving, jnp.einsum("...k,...kd->...d", ddpow, c), 0.0)
    return p, v, a


def _clik_velocity(arm, t, q, path, alpha, delta, c2):
    """CLIK joint velocity of eq. (15) with the singular-start escape of eq. (13)."""
    p, v, _ = cartesian_path(t, *path)
    cmd = v + alpha * (p - forward_kinematics(arm, q))
    J = jacobian(arm, q)
    near = jnp.abs(q[1]) <= delta
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    safe_det = jnp.where(near, 1.0, det)
    w1 = (J[1, 1] * cmd[0] - J[0, 1] * cmd[1]) / safe_det
    w2 = (J[0, 0] * cmd[1] - J[1, 0] * cmd[0]) / safe_det
    esc1 = (cmd[0] - J[0, 1] * c2) / J[0, 0]
    return jnp.where(near, jnp.stack([esc1, c2 + 0.0 * esc1]), jnp.stack([w1, w2]))


@partial(jax.jit, static_argnames=("n",))
def _clik(arm, path, dt, alpha, delta, c2, n):
    f = partial(_clik_velocity, arm, path=path, alpha=alpha, delta=delta, c2=c2)

    def qdd_of(t, q):
        w = f(t, q)
        _, wdot = jax.jvp(f, (t, q), (jnp.ones_like(t), w))
        return w, wdot

    def step(q, k):
        t = k * dt
        w, wdot = qdd_of(t, q)
        k1 = w
        k2 = f(t + dt / 2, q + dt / 2 * k1)
        k3 = f(t + dt / 2, q + dt / 2 * k2)
        k4 = f(t + dt, q + dt * k3)
        return q + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), (q, w, wdot)

    q0 = jnp.zeros(2, dtype=dt.dtype)
    _, (q, qd, qdd) = jax.lax.scan(step, q0, jnp.arange(n, dtype=dt.dtype))
    t = jnp.arange(n, dtype=dt.dtype) * dt
    x, xd, xdd = cartesian_path(t, *path)
    return Reference(t, q, qd, qdd, x, xd, xdd)


def check_path(arm: ArmParams, plan: OctagonPlan, margin: float) -> None:
    """Refuse a path that leaves the workspace or nears the singular circles of eq. (14).

    The octagon must lie in |l1 - l2| + margin <= r <= l1 + l2 - margin (edges included,
    since r is convex along a straight edge its minimum is checked on each edge); the
    approach leg starts on the outer circle by design (the paper's A) and must stay inside.
    """
    l1, l2 = float(arm.l1), float(arm.l2)
    r_in, r_out = abs(l1 - l2) + margin, l1 + l2 - margin
    verts = plan.vertices()
    r_vert = np.hypot(verts[:, 0], verts[:, 1])
    nxt = np.roll(verts, -1, axis=0)
    s = np.linspace(0.0, 1.0, 201)[:, None, None]
    edge_pts = verts[None] + s * (nxt - verts)[None]
    r_edge = np.hypot(edge_pts[..., 0], edge_pts[..., 1])
    if r_vert.max() > r_out:
        raise InputError(
            f"octagon: max radius {r_vert.max():.4f} m is out of range; allowed r <= l1 + l2 -"
            f" margin = {r_out:.4f} m (workspace boundary, singular circle of eq. 14)")
    if r_edge.min() < r_in:
        raise InputError(
            f"octagon: min radius {r_edge.min():.4f} m is out of range; allowed r >= |l1 - l2| +"
            f" margin = {r_in:.4f} m (inner singular circle of eq. 14)")


def check_plan(plan: OctagonPlan, dt: float) -> OctagonPlan:
    """Validate an ``OctagonPlan`` for control period ``dt`` (s); returns it unchanged."""
    check_finite("plan.center", check_shape("plan.center", plan.center, (2,)))
    for f in ("radius", "approach_time", "segment_time", "hold_time", "start_angle"):
        check_shape(f"plan.{f}", getattr(plan, f), ())
    check_finite("plan.start_angle", plan.start_angle)
    check_range("plan.radius", plan.radius, 0.0)
    for f in ("approach_time", "segment_time"):
        check_range(f"plan.{f}", getattr(plan, f), dt, lo_open=False)
    check_range("plan.hold_time", plan.hold_time, 0.0, lo_open=False)
    return plan


def clik_alpha(dt: float) -> float:
    """Default CLIK gain (1/s): ``DEFAULT_CLIK_ALPHA``, capped at 0.5 / dt so that
    alpha dt < 1 holds at every allowed control period."""
    return min(DEFAULT_CLIK_ALPHA, 0.5 / float(dt))


def octagon_reference(arm: ArmParams = ArmParams(), dt: float = 1e-3, *,
                      plan: OctagonPlan = OctagonPlan(), alpha: float | None = None,
                      delta: float = 0.05, c2: float = 1.0, margin: float = 0.02) -> Reference:
    """The paper's planned octagon as a ``Reference`` sampled every ``dt``.

    The CLIK integration runs in float64 whatever JAX's default dtype (``precision``), and
    the result is returned in the default dtype: a float32 reference does not drift.

    Parameters
    ----------
    arm : ArmParams
        Geometry (l1, l2) used for kinematics; masses are irrelevant here.
    dt : float
        Control period (s), 0 < dt <= 0.05.
    plan : OctagonPlan
        Octagon geometry and timing (documented defaults).
    alpha : float, optional
        CLIK error gain of eq. (15) (1/s), 0 < alpha * dt < 1. Default ``clik_alpha(dt)``:
        50, or 0.5 / dt for dt > 0.01 s.
    delta : float
        Half-width of the singular band |theta2| <= delta where the escape acts (rad).
    c2 : float
        theta2_dot imposed inside that band (rad/s); its sign picks the elbow branch.
    margin : float
        Required clearance of the octagon from the singular circles (m).

    Returns
    -------
    Reference with n = round(duration / dt) + 1 samples (at most ``limits.MAX_STEPS``).
    """
    check_arm(arm)
    check_range("dt", dt, 0.0, 0.05)
    alpha = clik_alpha(dt) if alpha is None else alpha
    check_range("alpha", alpha, 0.0, 1.0 / dt)  # the CLIK gain, alpha dt <= 1
    check_range("delta", delta, 0.0, 0.5)
    check_range("margin", margin, 0.0, lo_open=False)
    check_plan(plan, dt)
    c2 = float(check_finite("c2", check_shape("c2", c2, ())))
    if c2 == 0:
        raise InputError("c2=0 is out of range; allowed c2 != 0 (rad/s), it escapes theta2 = 0")
    check_path(arm, plan, margin)
    n = steps_for(plan.duration(), dt)
    coef, t0, t1 = _segment_tables(arm, plan)
    dtype = jnp.result_type(float)
    with float64():
        f64 = jnp.float64
        path = tuple(jnp.asarray(a, dtype=f64) for a in (coef, t0, t1))
        arm64 = jax.tree_util.tree_map(lambda f: jnp.asarray(f, f64), arm)
        ref = _clik(arm64, path, jnp.asarray(dt, f64), jnp.asarray(alpha, f64),
                    jnp.asarray(delta, f64), jnp.asarray(c2, f64), n)
        ref = Reference(*(np.asarray(a) for a in ref))
    return Reference(*(jnp.asarray(a, dtype) for a in ref))


def check_reference(ref: Reference) -> Reference:
    """Validate a concrete ``Reference``: t (n,), the others (n, 2), n >= 2, all finite."""
    if not isinstance(ref, Reference):
        raise InputError(f"reference must be a Reference, got {type(ref).__name__}")
    if not is_concrete(ref):
        return ref
    t = np.shape(ref.t)
    if len(t) != 1 or t[0] < 2:
        raise InputError(f"Reference.t: shape {t} is not allowed; expected (n,) with n >= 2")
    for f in Reference._fields[1:]:
        check_shape(f"Reference.{f}", getattr(ref, f), (t[0], 2))
    for f in Reference._fields:
        check_finite(f"Reference.{f}", getattr(ref, f))
    return ref
