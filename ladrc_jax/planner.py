"""Trajectory planning, section 2.2 of the paper (eq. 3-15): the octagon plan.

The end effector moves from the hanging start A = (0, -(l1 + l2)) to the first vertex of a
regular octagon, then around the octagon back to that vertex, every leg a rest-to-rest
quintic polynomial (eq. 4-6; ``quintic_coefficients``, ``cartesian_path``). The path is
sampled at the half steps of the control period (``path_tables``) and turned into joint
references by closed-loop inverse kinematics with the smooth escape from the singular start
A (``ladrc_jax.clik``, Figure 2). The default octagon starts from rest: the whole plan is
followed at a warped time sigma(t) (``ladrc_jax.time_warp``, ``OctagonPlan.start_ramp``), so
the reference leaves A with zero velocity and acceleration on the same path and the rest of
the plan runs start_ramp / 2 late (``OctagonPlan.lag``).

The reference type and the CLIK and time-warp names are re-exported here (``Reference``,
``check_reference``, ``clik_reference``, ``clik_alpha``, ``ESCAPES``, ``time_warp``, ...).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.clik import (
    DEFAULT_CLIK_ALPHA,
    ESCAPES,
    clik_alpha,
    clik_reference,
    ik_branch,
    wrap_angle,
)
from ladrc_jax.errors import InputError
from ladrc_jax.limits import padded_steps, steps_for
from ladrc_jax.params import ArmParams, check_arm, check_finite, check_range, check_shape
from ladrc_jax.precision import float64
from ladrc_jax.reference import Reference, check_reference
from ladrc_jax.time_warp import chain_rule, septic_step, time_warp, warp_lag
from ladrc_jax.value_cache import cached

__all__ = [
    "DEFAULT_CLIK_ALPHA",
    "ESCAPES",
    "OctagonPlan",
    "Reference",
    "cartesian_path",
    "check_path",
    "check_plan",
    "check_reference",
    "clik_alpha",
    "clik_reference",
    "ik_branch",
    "octagon_reference",
    "path_tables",
    "quintic_coefficients",
    "septic_step",
    "time_warp",
    "warp_lag",
    "wrap_angle",
]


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
    start_ramp : time T_s (s) over which the path's rate rises from rest (``time_warp``).
        Default 0.25: the reference follows the path at sigma(t), starts at rest and every
        later time of the plan moves by the lag T_s / 2 = 0.125 s (``corner_times``,
        ``edge_times``, ``duration``). 0: the path's own timing from t = 0 (the escape
        leaves A at the paper's rate c2, a velocity step for an arm at rest).
    """

    center: tuple[float, float] = (0.0, -0.3)
    radius: float = 0.1
    approach_time: float = 1.0
    segment_time: float = 1.0
    hold_time: float = 0.5
    start_angle: float = -np.pi / 2
    start_ramp: float = 0.25

    def lag(self) -> float:
        """Delay (s) of the plan's times from the start ramp, T_s / 2 (``warp_lag``)."""
        return warp_lag(self.start_ramp)

    def vertices(self) -> np.ndarray:
        """(8, 2) octagon vertices (m), counter-clockwise from the first one."""
        ang = self.start_angle + np.arange(8) * np.pi / 4
        return np.stack(
            [
                self.center[0] + self.radius * np.cos(ang),
                self.center[1] + self.radius * np.sin(ang),
            ],
            axis=-1,
        )

    def corner_times(self) -> np.ndarray:
        """(9,) times at which the end effector rests at a vertex (s)."""
        return self.lag() + self.approach_time + np.arange(9) * self.segment_time

    def edge_times(self) -> np.ndarray:
        """(8,) times at which the end effector passes the middle of each edge (s)."""
        return self.lag() + self.approach_time + (np.arange(8) + 0.5) * self.segment_time

    def duration(self) -> float:
        return self.lag() + self.approach_time + 8 * self.segment_time + self.hold_time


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
        return [
            [t**k for k in range(6)],
            [k * t ** (k - 1) if k else 0.0 for k in range(6)],
            [k * (k - 1) * t ** (k - 2) if k > 1 else 0.0 for k in range(6)],
        ]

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


def path_tables(fn, n: int, dt: float, start_ramp: float = 0.0):
    """(P, V, A) of ``fn(t) -> (p, v, a)`` at the half steps t = j dt / 2, j = 0 .. 2n.

    With ``start_ramp`` = T_s > 0, of the warped path p(sigma(t)) (``time_warp``): position
    p(sigma), velocity v(sigma) sigma', acceleration a(sigma) sigma'^2 + v(sigma) sigma''.
    """
    t = jnp.arange(2 * n + 1, dtype=jnp.result_type(float)) * (dt / 2)
    if start_ramp == 0:
        return fn(t)
    s, ds, d2s = (x[:, None] for x in time_warp(t, start_ramp))
    p, v, a = fn(s[:, 0])
    return chain_rule(p, v, a, s, ds, d2s)


@partial(jax.jit, static_argnums=(3, 4, 5))
def _octagon_tables(coef, t0, t1, n: int, dt: float, start_ramp: float):
    """``path_tables`` of the piecewise-quintic path (one compiled program per length)."""
    return path_tables(lambda t: cartesian_path(t, coef, t0, t1), n, dt, start_ramp)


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
            f" margin = {r_out:.4f} m (workspace boundary, singular circle of eq. 14)"
        )
    if r_edge.min() < r_in:
        raise InputError(
            f"octagon: min radius {r_edge.min():.4f} m is out of range; allowed r >= |l1 - l2| +"
            f" margin = {r_in:.4f} m (inner singular circle of eq. 14)"
        )


def check_plan(plan: OctagonPlan, dt: float) -> OctagonPlan:
    """Validate an ``OctagonPlan`` for control period ``dt`` (s); returns it unchanged."""
    check_finite("plan.center", check_shape("plan.center", plan.center, (2,)))
    for f in ("radius", "approach_time", "segment_time", "hold_time", "start_angle", "start_ramp"):
        check_shape(f"plan.{f}", getattr(plan, f), ())
    check_finite("plan.start_angle", plan.start_angle)
    check_range("plan.radius", plan.radius, 0.0)
    for f in ("approach_time", "segment_time"):
        check_range(f"plan.{f}", getattr(plan, f), dt, lo_open=False)
    check_range("plan.hold_time", plan.hold_time, 0.0, lo_open=False)
    check_range("plan.start_ramp", plan.start_ramp, 0.0, lo_open=False)
    return plan


def octagon_reference(
    arm: ArmParams = ArmParams(),
    dt: float = 1e-3,
    *,
    plan: OctagonPlan = OctagonPlan(),
    alpha: float | None = None,
    delta: float = 0.05,
    c2: float = 1.0,
    margin: float = 0.02,
    blend_time: float = 0.15,
    ramp_time: float = 0.0,
    escape: str = "blend",
) -> Reference:
    """The paper's planned octagon as a ``Reference`` sampled every ``dt``.

    Parameters
    ----------
    arm : ArmParams
        Geometry (l1, l2) used for kinematics; masses are irrelevant here.
    dt : float
        Control period (s), 0 < dt <= 0.05.
    plan : OctagonPlan
        Octagon geometry and timing (documented defaults).
    alpha : float, optional
        CLIK error gain of eq. (15) (1/s), 0 < alpha * dt < 1; default ``clik_alpha(dt)``.
    delta : float
        Half-width of the singular band |theta2 - 2k pi| <= delta (rad); A lies in it.
    c2 : float
        Escape rate theta2_dot at A (rad/s); its sign picks the elbow branch.
    margin : float
        Required clearance of the octagon from the singular circles (m).
    blend_time, ramp_time, escape : the singular-start escape (``clik_reference``): by
        default a C^3 blend over 0.15 s from the paper's escape to the inverse kinematics.

    Returns
    -------
    Reference with n = round(duration / dt) + 1 samples (at most ``limits.MAX_STEPS``),
    planned in float64 (``clik_reference``); read back from ``ladrc_jax.value_cache`` when
    that is on and an earlier process planned the same.
    """
    check_arm(arm)
    check_range("dt", dt, 0.0, 0.05)  # alpha, delta, c2: checked by clik_reference
    check_range("margin", margin, 0.0, lo_open=False)
    check_plan(plan, dt)
    check_path(arm, plan, margin)
    inputs = (arm, float(dt), plan, alpha, delta, c2, margin, blend_time, ramp_time, escape)
    return cached("octagon_reference", inputs, lambda: _plan_reference(*inputs), Reference)


def _plan_reference(arm, dt, plan, alpha, delta, c2, margin, blend_time, ramp_time, escape):
    """``octagon_reference`` after its checks."""
    n = steps_for(plan.duration(), dt)
    coef, t0, t1 = _segment_tables(arm, plan)
    with float64():  # the path tables too: t = j dt / 2 in float32 is off by ~1e-7 s
        path = tuple(jnp.asarray(a, dtype=jnp.float64) for a in (coef, t0, t1))
        tables = _octagon_tables(*path, padded_steps(n), dt, float(plan.start_ramp))
        P, V, A = (np.asarray(x)[: 2 * n + 1] for x in tables)
    return clik_reference(
        arm,
        dt,
        P,
        V,
        A,
        q0=np.zeros(2),
        alpha=alpha,
        delta=delta,
        c2=c2,
        blend_time=blend_time,
        ramp_time=ramp_time,
        escape=escape,
        start_ramp=plan.start_ramp,
    )
