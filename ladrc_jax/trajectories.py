"""References beyond the octagon: waypoints, a circle, and samples from a CSV file.

Every Cartesian path is turned into joint references by CLIK
(``clik.clik_reference``: eq. 15, RK4 at the period, the smooth escape when the path
starts on the singular set) after the workspace and singularity checks of the octagon: the
path must keep |l1 - l2| + margin <= r <= l1 + l2 - margin, except that a path may start on
the outer circle (the paper's hanging start A) and leave it.

- ``waypoint_reference``: rest-to-rest quintic legs (eq. 4-6) through a list of points, a
  duration per leg and a hold after each.
- ``circle_reference``: an approach leg to the circle, then ``turns`` turns whose polar
  angle follows a rest-to-rest quintic in time (the speed rises from and returns to zero,
  peaking at 1.875 times the mean), then a hold.
- ``csv_reference``: samples ``t, x, y`` (Cartesian, m) or ``t, q1, q2`` (joint, rad),
  resampled to the period by a C^2 cubic interpolating spline whose first and second
  derivatives give the velocity and acceleration (docs/trajectories.md).
"""

from __future__ import annotations

import csv
import os
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.clik import clik_reference
from ladrc_jax.errors import InputError
from ladrc_jax.kinematics import forward_kinematics, jacobian, jacobian_dot
from ladrc_jax.limits import padded_steps
from ladrc_jax.params import ArmParams, check_arm, check_range
from ladrc_jax.planner import cartesian_path, path_tables, quintic_coefficients
from ladrc_jax.reference import Reference
from ladrc_jax.time_warp import warp_lag

CLIK_DEFAULTS = dict(alpha=None, delta=0.05, c2=1.0, blend_time=0.15)  # alpha: clik_alpha(dt)


def hanging_start(arm: ArmParams) -> np.ndarray:
    """The paper's start A = (0, -(l1 + l2)) (m), on the singular outer circle."""
    return np.array([0.0, -(float(arm.l1) + float(arm.l2))])


def check_workspace(
    arm: ArmParams, pts, margin: float, what: str, start_on_boundary: bool = False
) -> None:
    """Refuse points outside |l1 - l2| + margin <= r <= l1 + l2 - margin (eq. 14).

    ``pts`` : (M, 2) densely sampled path points (m). With ``start_on_boundary`` the
    points before the path first comes inside the outer bound (the leg leaving A) may lie
    up to r = l1 + l2.
    """
    l1, l2 = float(arm.l1), float(arm.l2)
    r_in, r_out = abs(l1 - l2) + margin, l1 + l2 - margin
    r = np.hypot(pts[:, 0], pts[:, 1])
    if not np.all(np.isfinite(r)):
        raise InputError(f"{what}: the path is not finite")
    inside = np.flatnonzero(r <= r_out)
    first = int(inside[0]) if (start_on_boundary and inside.size) else 0
    if r.max() > l1 + l2 + 1e-12 or r[first:].max() > r_out:
        raise InputError(
            f"{what}: max radius {r[first:].max():.4f} m is out of range; allowed r <= l1 + l2 -"
            f" margin = {r_out:.4f} m (workspace boundary, singular circle of eq. 14)"
        )
    if r.min() < r_in:
        raise InputError(
            f"{what}: min radius {r.min():.4f} m is out of range; allowed r >= |l1 - l2| +"
            f" margin = {r_in:.4f} m (inner singular circle of eq. 14)"
        )


def _on_outer_circle(arm: ArmParams, p) -> bool:
    return bool(np.hypot(*p) >= float(arm.l1) + float(arm.l2) - 1e-9)


class WaypointPlan(NamedTuple):
    """Waypoints visited in order by rest-to-rest quintic legs.

    Attributes
    ----------
    points : (N, 2) waypoints (m).
    durations : (N,) duration of the leg that ends at each waypoint (s), > 0.
    holds : (N,) rest at each waypoint after arriving (s), >= 0; default none.
    start : (2,) start point (m); default None, the hanging start A (singular, escaped).
    """

    points: tuple
    durations: tuple
    holds: tuple | None = None
    start: tuple | None = None


def _waypoint_tables(arm: ArmParams, plan: WaypointPlan):
    """Segment tables (S, 6, 2), starts, ends of the legs and holds, and the points."""
    pts = np.asarray(plan.points, float).reshape(-1, 2)
    dur = np.asarray(plan.durations, float).reshape(-1)
    holds = np.zeros(len(pts)) if plan.holds is None else np.asarray(plan.holds, float)
    start = hanging_start(arm) if plan.start is None else np.asarray(plan.start, float)
    if pts.shape[0] < 1 or dur.shape != (len(pts),) or holds.shape != (len(pts),):
        raise InputError(
            f"waypoints: points {pts.shape}, durations {dur.shape}, holds"
            f" {holds.shape} are not allowed; expected (N, 2), (N,), (N,), N >= 1"
        )
    check_range("waypoints.durations", dur, 0.0)
    check_range("waypoints.holds", holds, 0.0, lo_open=False)
    ends, legs = [start], []
    for p, d, h in zip(pts, dur, holds, strict=True):
        legs.append((ends[-1], p, d))
        if h > 0:
            legs.append((p, p, h))
        ends.append(p)
    coef = np.zeros((len(legs), 6, 2))
    for j, (a, b, d) in enumerate(legs):
        for ax in range(2):
            coef[j, :, ax] = quintic_coefficients(0.0, d, a[ax], b[ax])
    t1 = np.cumsum([d for *_, d in legs])
    return coef, t1 - np.array([d for *_, d in legs]), t1, np.concatenate([start[None], pts])


def _dense_polyline(pts: np.ndarray, per_leg: int = 201) -> np.ndarray:
    """Points along the straight legs between consecutive ``pts``, in path order (a
    rest-to-rest quintic leg runs along the straight segment)."""
    s = np.linspace(0.0, 1.0, per_leg)[:, None]
    return np.concatenate([a + s * (b - a) for a, b in zip(pts[:-1], pts[1:], strict=True)])


def waypoint_reference(
    arm: ArmParams, dt: float, plan: WaypointPlan, *, margin: float = 0.02, **clik
) -> Reference:
    """Joint reference through ``plan``'s waypoints (CLIK; ``clik`` as in
    ``clik.clik_reference``: alpha, delta, c2, blend_time, escape, q0, elbow).

    Returns
    -------
    Reference of n = round((sum(durations + holds) + start_ramp / 2) / dt) + 1 samples.
    """
    check_arm(arm)
    check_range("dt", dt, 0.0, 0.05)
    check_range("margin", margin, 0.0, lo_open=False)
    coef, t0, t1, pts = _waypoint_tables(arm, plan)
    check_workspace(
        arm,
        _dense_polyline(pts),
        margin,
        "waypoints",
        start_on_boundary=_on_outer_circle(arm, pts[0]),
    )
    return _clik_of(arm, dt, float(t1[-1]), (coef, t0, t1), cartesian_path, clik)


@partial(jax.jit, static_argnums=(0, 2, 3, 4))
def _path_program(fn, tables, n: int, dt: float, start_ramp: float):
    """``path_tables`` of ``fn(t, *tables)``: one compiled program per path function and
    length (``fn`` a module-level function, so that it is the same key each time)."""
    return path_tables(lambda t: fn(t, *tables), n, dt, start_ramp)


def _clik_of(arm, dt, duration, tables, fn, clik):
    """CLIK of the path ``fn(t, *tables)``; a ``start_ramp`` in ``clik`` warps it
    (``time_warp.time_warp``) and lengthens it by the lag."""
    ramp = float(clik.get("start_ramp", 0.0))
    n = int(round((duration + warp_lag(ramp)) / dt)) + 1
    dtype = jnp.result_type(float)
    tables = tuple(jnp.asarray(a, dtype) for a in tables)
    # nearby lengths share the tables' programs; the first 2 n + 1 half steps are kept
    half_steps = _path_program(fn, tables, padded_steps(n), float(dt), ramp)
    P, V, A = (np.asarray(x)[: 2 * n + 1] for x in half_steps)
    return clik_reference(arm, dt, P, V, A, **{**CLIK_DEFAULTS, **clik})


class CirclePlan(NamedTuple):
    """A circle reached from the start by a quintic approach leg.

    Attributes
    ----------
    center : (x, y) centre (m). Default (0, -0.3).
    radius : radius (m). Default 0.1.
    period : mean duration of one turn (s). Default 4.
    turns : number of turns (> 0, fractions allowed). Default 1.
    start_angle : polar angle of the circle's first point about the centre (rad);
        default -pi/2 (the bottom point).
    direction : +1 counter-clockwise, -1 clockwise.
    approach_time : duration of the leg from the start to the circle (s). Default 1.
    hold_time : rest at the end (s). Default 0.5.
    start : (2,) start point (m); default None, the hanging start A.
    """

    center: tuple = (0.0, -0.3)
    radius: float = 0.1
    period: float = 4.0
    turns: float = 1.0
    start_angle: float = -np.pi / 2
    direction: int = 1
    approach_time: float = 1.0
    hold_time: float = 0.5
    start: tuple | None = None

    def duration(self) -> float:
        return self.approach_time + self.turns * self.period + self.hold_time


def _circle_path(t, approach, t_a, t_c, center, radius, phi0, sweep):
    """Approach quintic until t_a, the circle over [t_a, t_a + t_c], its end point after."""
    p_a, v_a, a_a = cartesian_path(t, *approach)
    tau = jnp.clip((t - t_a) / t_c, 0.0, 1.0)
    on = ((t > t_a) & (t < t_a + t_c))[..., None]
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / t_c
    d2s = 60 * tau * (1 - tau) * (1 - 2 * tau) / t_c**2
    phi = phi0 + sweep * s
    dphi, d2phi = (sweep * ds)[..., None], (sweep * d2s)[..., None]
    u = jnp.stack([jnp.cos(phi), jnp.sin(phi)], -1)
    n = jnp.stack([-jnp.sin(phi), jnp.cos(phi)], -1)
    p_c = center + radius * u
    v_c = radius * dphi * n
    a_c = radius * (d2phi * n - dphi**2 * u)
    circle = (t >= t_a)[..., None]
    return (
        jnp.where(circle, p_c, p_a),
        jnp.where(on, v_c, jnp.where(circle, 0.0, v_a)),
        jnp.where(on, a_c, jnp.where(circle, 0.0, a_a)),
    )


def _circle_path_of_tables(t, *tables):
    """``_circle_path`` with its tables flat, as ``_clik_of`` passes them."""
    return _circle_path(t, tables[:3], *tables[3:])


def circle_reference(
    arm: ArmParams, dt: float, plan: CirclePlan = CirclePlan(), *, margin: float = 0.02, **clik
) -> Reference:
    """Joint reference of ``plan``'s circle (CLIK; ``clik`` as in ``waypoint_reference``).

    Returns
    -------
    Reference of n = round((plan.duration() + start_ramp / 2) / dt) + 1 samples.
    """
    check_arm(arm)
    check_range("dt", dt, 0.0, 0.05)
    check_range("circle.radius", plan.radius, 0.0)
    check_range("circle.period", plan.period, dt, lo_open=False)
    check_range("circle.turns", plan.turns, 0.0)
    check_range("circle.approach_time", plan.approach_time, dt, lo_open=False)
    check_range("circle.hold_time", plan.hold_time, 0.0, lo_open=False)
    if plan.direction not in (1, -1):
        raise InputError(
            f"circle.direction={plan.direction!r} is not allowed; allowed 1"
            " (counter-clockwise) or -1 (clockwise)"
        )
    center = np.asarray(plan.center, float)
    start = hanging_start(arm) if plan.start is None else np.asarray(plan.start, float)
    first = center + plan.radius * np.array([np.cos(plan.start_angle), np.sin(plan.start_angle)])
    ang = plan.start_angle + np.linspace(0.0, 2 * np.pi, 721)
    ring = center + plan.radius * np.stack([np.cos(ang), np.sin(ang)], -1)
    approach = _dense_polyline(np.stack([start, first]))
    check_workspace(
        arm, approach, margin, "circle approach", start_on_boundary=_on_outer_circle(arm, start)
    )
    check_workspace(arm, ring, margin, "circle")
    coef = np.stack(
        [quintic_coefficients(0.0, plan.approach_time, start[ax], first[ax]) for ax in range(2)], -1
    )[None]
    approach = (coef, np.zeros(1), np.array([plan.approach_time]))
    sweep = plan.direction * 2 * np.pi * plan.turns
    tables = (
        *approach,
        plan.approach_time,
        plan.turns * plan.period,
        center,
        plan.radius,
        plan.start_angle,
        sweep,
    )
    return _clik_of(arm, dt, plan.duration(), tables, _circle_path_of_tables, clik)


CSV_COLUMNS = {"cartesian": ("t", "x", "y"), "joint": ("t", "q1", "q2")}
MIN_CSV_ROWS = 4


def read_samples(path: str | os.PathLike) -> tuple[str, np.ndarray, np.ndarray]:
    """(kind, t (m,), values (m, 2)) from a CSV with a header ``t, x, y`` or ``t, q1, q2``.

    Raises ValueError naming the file and the problem: missing columns, fewer than
    ``MIN_CSV_ROWS`` rows, values that are not finite numbers (with the row), time not
    strictly increasing (with the row).
    """
    name = Path(path).name
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise InputError(f"{name}: cannot be read ({exc.strerror})") from None
    if not rows:
        raise InputError(f"{name}: empty; expected a header t, x, y or t, q1, q2")
    header = [h.strip() for h in rows[0]]
    kind = next((k for k, cols in CSV_COLUMNS.items() if set(cols) <= set(header)), None)
    if kind is None:
        raise InputError(
            f"{name}: columns {header} are not allowed; expected t, x, y"
            " (Cartesian, m) or t, q1, q2 (joint, rad)"
        )
    idx = [header.index(c) for c in CSV_COLUMNS[kind]]
    data = np.full((len(rows) - 1, 3), np.nan)
    for i, row in enumerate(rows[1:]):
        try:
            data[i] = [float(row[j]) for j in idx]
        except (ValueError, IndexError):
            raise InputError(
                f"{name}: row {i + 2} is not allowed; expected 3 numbers in"
                f" {', '.join(CSV_COLUMNS[kind])}, got {row}"
            ) from None
    if len(data) < MIN_CSV_ROWS:
        raise InputError(f"{name}: {len(data)} rows is too short; allowed >= {MIN_CSV_ROWS}")
    bad = np.flatnonzero(~np.all(np.isfinite(data), axis=1))
    if bad.size:
        raise InputError(f"{name}: row {int(bad[0]) + 2} is not finite (NaN or inf)")
    back = np.flatnonzero(np.diff(data[:, 0]) <= 0)
    if back.size:
        raise InputError(
            f"{name}: t is not strictly increasing at row {int(back[0]) + 3}"
            f" (t = {data[back[0] + 1, 0]} after {data[back[0], 0]})"
        )
    return kind, data[:, 0], data[:, 1:]


def _spline(t, y, bc: str):
    try:
        from scipy.interpolate import CubicSpline
    except ModuleNotFoundError:
        raise InputError("csv plans need scipy (pip install 'ladrc-jax[csv]')") from None
    bc_type = {"clamped": "clamped", "natural": "natural", "not-a-knot": "not-a-knot"}[bc]
    return CubicSpline(t - t[0], y, axis=0, bc_type=bc_type)


CSV_BOUNDARY = ("clamped", "natural", "not-a-knot")


def csv_reference(
    arm: ArmParams,
    dt: float,
    path: str | os.PathLike,
    *,
    boundary: str = "clamped",
    margin: float = 0.02,
    **clik,
) -> Reference:
    """A reference from CSV samples, resampled every ``dt`` from t = 0 (the first sample).

    The samples are interpolated by a cubic spline (C^2; ``boundary`` "clamped": zero
    velocity at both ends, "natural": zero acceleration, "not-a-knot"); its derivatives give
    velocity and acceleration. Cartesian samples then go through CLIK (with the smooth
    escape when they start on the singular outer circle; ``clik`` as in
    ``waypoint_reference``); joint samples give q, qd, qdd directly and x = fk(q),
    xd = J qd, xdd = J qdd + J_dot qd.

    Returns
    -------
    Reference of n = floor((t_last - t_first) / dt) + 1 samples.
    """
    check_arm(arm)
    check_range("dt", dt, 0.0, 0.05)
    if boundary not in CSV_BOUNDARY:
        raise InputError(f"boundary={boundary!r} is not allowed; choose one of {CSV_BOUNDARY}")
    kind, t, y = read_samples(path)
    sp = _spline(t, y, boundary)
    span = t[-1] - t[0]
    n = int(np.floor(span / dt + 1e-9)) + 1
    if n < 2:
        raise InputError(f"{Path(path).name}: spans {span} s, shorter than dt={dt}")
    dtype = jnp.result_type(float)
    if kind == "cartesian":
        if clik.get("start_ramp", 0.0):
            raise InputError(
                "start_ramp is not allowed for csv plans (their samples set the timing); allowed 0"
            )
        th = np.minimum(np.arange(2 * n + 1) * (dt / 2), span)
        P, V, A = (sp(th, nu) for nu in (0, 1, 2))
        check_workspace(
            arm,
            sp(np.linspace(0.0, span, 20 * len(t))),
            margin,
            Path(path).name,
            start_on_boundary=_on_outer_circle(arm, P[0]),
        )
        return clik_reference(arm, dt, P, V, A, **{**CLIK_DEFAULTS, **clik})
    tk = np.arange(n) * dt
    q, qd, qdd = (jnp.asarray(sp(tk, nu), dtype) for nu in (0, 1, 2))
    J = jacobian(arm, q)
    xd = jnp.einsum("kij,kj->ki", J, qd)
    xdd = jnp.einsum("kij,kj->ki", J, qdd) + jnp.einsum("kij,kj->ki", jacobian_dot(arm, q, qd), qd)
    return Reference(jnp.asarray(tk, dtype), q, qd, qdd, forward_kinematics(arm, q), xd, xdd)
