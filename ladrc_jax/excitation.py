"""Excitation trajectories for identification: finite Fourier series per joint.

    q_j(t) = q0_j + sum_{l=1}^{L} a_jl / (l wf) sin(l wf t) - b_jl / (l wf) cos(l wf t) + c_j

with wf = 2 pi / period; c_j makes q_j(0) = q0_j. The first harmonic's coefficients are
set from the others so that qd(0) = 0 and qdd(0) = 0: the plan starts, and every period
restarts, at rest in velocity and acceleration. ``optimize_excitation`` chooses the
coefficients that minimise the condition number of the column-normalised regressor
(``ladrc_jax.regressor``) over one period, inside the joint, velocity and acceleration
limits (quadratic penalty, L-BFGS-B with a JAX gradient). See docs/identification.md.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.kinematics import forward_kinematics, jacobian, jacobian_dot
from ladrc_jax.params import ArmParams, check_range
from ladrc_jax.reference import Reference
from ladrc_jax.regressor import regressor


class FourierPlan(NamedTuple):
    """A periodic excitation trajectory.

    Attributes
    ----------
    period : float, s.  cycles : int, number of periods played.
    q0 : (2,) rad, angles at t = 0 (and at every period start).
    a, b : (2, L) rad/s, velocity amplitudes of the cos / sin terms of harmonic l.
    """

    period: float
    cycles: int
    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray


class Limits(NamedTuple):
    """Bounds the excitation must respect (per joint)."""

    q_min: tuple = (-1.6, -2.6)  # rad
    q_max: tuple = (1.6, 2.6)  # rad
    qd_max: tuple = (3.0, 3.0)  # rad/s
    qdd_max: tuple = (20.0, 20.0)  # rad/s^2


def rest_start(a, b):
    """Set harmonic 1 so that sum_l a_l = 0 (qd(0) = 0) and sum_l l b_l = 0 (qdd(0) = 0)."""
    l = jnp.arange(1, a.shape[-1] + 1)
    a = a.at[:, 0].set(-jnp.sum(a[:, 1:], axis=-1))
    b = b.at[:, 0].set(-jnp.sum(l[1:] * b[:, 1:], axis=-1))
    return a, b


@jax.jit
def fourier_samples(period, q0, a, b, t):
    """(q, qd, qdd) of the series at times ``t`` (n,), each (n, 2); rad, rad/s, rad/s^2."""
    wf = 2 * jnp.pi / period
    lw = wf * jnp.arange(1, a.shape[-1] + 1)
    s, c = jnp.sin(t[:, None] * lw), jnp.cos(t[:, None] * lw)  # (n, L)
    q = q0 + (s @ (a / lw).T) - (c @ (b / lw).T) + jnp.sum(b / lw, axis=-1)
    qd = c @ a.T + s @ b.T
    qdd = (-s * lw) @ a.T + (c * lw) @ b.T
    return q, qd, qdd


def check_plan(plan: FourierPlan) -> FourierPlan:
    """Validate a ``FourierPlan``; raises ``ValueError`` naming the field."""
    check_range("FourierPlan.period", plan.period, 0.0)
    if not (isinstance(plan.cycles, (int, np.integer)) and plan.cycles >= 1):
        raise InputError(f"FourierPlan.cycles={plan.cycles!r} is out of range; allowed int >= 1")
    a, b = np.asarray(plan.a, float), np.asarray(plan.b, float)
    if a.ndim != 2 or a.shape[0] != 2 or a.shape != b.shape:
        raise InputError(
            f"FourierPlan.a, b: shapes {a.shape}, {b.shape} are not allowed; expected equal (2, L)"
        )
    if np.shape(plan.q0) != (2,):
        raise InputError(f"FourierPlan.q0: shape {np.shape(plan.q0)} is not allowed; expected (2,)")
    for name, v in (("q0", plan.q0), ("a", a), ("b", b)):
        if not np.all(np.isfinite(v)):
            raise InputError(f"FourierPlan.{name}={np.asarray(v).tolist()} must be finite")
    return plan


def fourier_reference(
    plan: FourierPlan, arm: ArmParams = ArmParams(), dt: float = 1e-3
) -> Reference:
    """The ``Reference`` of ``plan`` sampled every ``dt`` over ``cycles`` periods.

    Returns
    -------
    Reference with n = round(cycles period / dt) + 1 samples; Cartesian fields from the
    arm's kinematics (x = fk(q), xd = J qd, xdd = J qdd + Jdot qd).
    """
    check_plan(plan)
    check_range("dt", dt, 0.0, 0.05)
    n = int(round(plan.cycles * plan.period / dt)) + 1
    dtype = jnp.result_type(float)
    t = jnp.arange(n, dtype=dtype) * dt
    q, qd, qdd = fourier_samples(
        plan.period,
        jnp.asarray(plan.q0, dtype),
        jnp.asarray(plan.a, dtype),
        jnp.asarray(plan.b, dtype),
        t,
    )
    J = jacobian(arm, q)
    xd = jnp.einsum("nij,nj->ni", J, qd)
    xdd = jnp.einsum("nij,nj->ni", J, qdd) + jnp.einsum("nij,nj->ni", jacobian_dot(arm, q, qd), qd)
    return Reference(t, q, qd, qdd, forward_kinematics(arm, q), xd, xdd)


def normalized_condition(Y) -> jax.Array:
    """Condition number of ``Y`` (rows, p) after scaling each column to unit 2-norm."""
    Y = Y / jnp.linalg.norm(Y, axis=0)
    s = jnp.linalg.svd(Y, compute_uv=False)
    return s[0] / s[-1]


def _excitation_cost(x, period, L, limits, samples, friction_vel, weight):
    q0, a, b = x[:2], x[2 : 2 + 2 * L].reshape(2, L), x[2 + 2 * L :].reshape(2, L)
    a, b = rest_start(a, b)
    t = jnp.linspace(0.0, period, samples, endpoint=False)
    q, qd, qdd = fourier_samples(period, q0, a, b, t)
    Y = regressor(q, qd, qdd, friction_vel).reshape(-1, 12)
    lo, hi, vmax, amax = (jnp.asarray(v) for v in limits)
    over = (
        jnp.sum(jax.nn.relu(q - hi) ** 2 + jax.nn.relu(lo - q) ** 2)
        + jnp.sum(jax.nn.relu(jnp.abs(qd) - vmax) ** 2)
        + jnp.sum(jax.nn.relu(jnp.abs(qdd) - amax) ** 2) / jnp.max(amax / vmax) ** 2
    )
    return jnp.log(normalized_condition(Y)) + weight * over / samples


_cost_and_grad = jax.jit(
    jax.value_and_grad(_excitation_cost),
    static_argnames=("period", "L", "samples", "friction_vel", "weight"),
)


def optimize_excitation(
    period: float = 5.0,
    harmonics: int = 5,
    cycles: int = 12,
    *,
    limits: Limits = Limits(),
    friction_vel: float = 0.01,
    seed: int = 0,
    restarts: int = 3,
    samples: int = 200,
    maxiter: int = 150,
):
    """Fourier coefficients minimising the normalised regressor's condition number.

    Parameters
    ----------
    period : s.  harmonics : L >= 2.  cycles : periods the plan plays.
    limits : joint range, |qd| and |qdd| bounds (rad, rad/s, rad/s^2).
    friction_vel : Coulomb velocity scale of the regressor (rad/s).
    seed, restarts : random starts of L-BFGS-B (the best feasible one is kept).
    samples : points per period the condition number is evaluated on.

    Returns
    -------
    (FourierPlan, condition number) — the plan lies inside ``limits`` (checked on a fine
    grid; a small violation is removed by scaling the amplitudes down).
    """
    from scipy.optimize import minimize

    check_range("period", period, 0.0)
    if not (isinstance(harmonics, int) and 2 <= harmonics <= 20):
        raise InputError(f"harmonics={harmonics!r} is out of range; allowed integers [2, 20]")
    lo, hi, vmax, amax = (np.asarray(v, float) for v in limits)
    if np.any(hi <= lo):
        raise InputError(f"limits: q_max={hi.tolist()} must exceed q_min={lo.tolist()} (rad)")
    check_range("limits.qd_max", vmax, 0.0)
    check_range("limits.qdd_max", amax, 0.0)
    L = harmonics
    cost = partial(
        _cost_and_grad,
        period=float(period),
        L=L,
        limits=(lo, hi, vmax, amax),
        samples=samples,
        friction_vel=float(friction_vel),
        weight=1e4,
    )
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(restarts):
        amp = 0.5 * vmax[:, None] / L * rng.standard_normal((2, 2 * L))
        x0 = np.concatenate([(lo + hi) / 2 + 0.1 * (hi - lo) * rng.uniform(-1, 1, 2), amp.ravel()])
        res = minimize(
            lambda x: tuple(np.asarray(v, float) for v in cost(x)),
            x0,
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": maxiter},
        )
        plan = _feasible(_plan_of(res.x, L, period, cycles), limits)
        kappa = plan_condition(plan, friction_vel, samples)
        if best is None or kappa < best[1]:
            best = (plan, kappa)
    return best


def _plan_of(x, L, period, cycles) -> FourierPlan:
    a, b = rest_start(
        jnp.asarray(x[2 : 2 + 2 * L]).reshape(2, L), jnp.asarray(x[2 + 2 * L :]).reshape(2, L)
    )
    return FourierPlan(
        float(period), int(cycles), np.asarray(x[:2], float), np.asarray(a), np.asarray(b)
    )


def plan_extremes(plan: FourierPlan, samples: int = 4000):
    """(q min, q max, max |qd|, max |qdd|) over one period, each (2,)."""
    t = jnp.linspace(0.0, plan.period, samples, endpoint=False)
    q, qd, qdd = (
        np.asarray(v)
        for v in fourier_samples(
            plan.period, jnp.asarray(plan.q0), jnp.asarray(plan.a), jnp.asarray(plan.b), t
        )
    )
    return q.min(0), q.max(0), np.abs(qd).max(0), np.abs(qdd).max(0)


def _feasible(plan: FourierPlan, limits: Limits) -> FourierPlan:
    """Scale the amplitudes (and pull q0 inside) until the plan respects ``limits``."""
    lo, hi, vmax, amax = (np.asarray(v, float) for v in limits)
    q0 = np.clip(plan.q0, lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
    plan = plan._replace(q0=q0)
    qmin, qmax, v, acc = plan_extremes(plan)
    room = np.minimum(
        (hi - q0) / np.maximum(qmax - q0, 1e-12), (q0 - lo) / np.maximum(q0 - qmin, 1e-12)
    )
    s = np.minimum(1.0, 0.999 * np.minimum.reduce([room, vmax / v, amax / acc]))[:, None]
    return plan._replace(a=np.asarray(plan.a) * s, b=np.asarray(plan.b) * s)


def plan_condition(plan: FourierPlan, friction_vel: float = 0.01, samples: int = 400) -> float:
    """Normalised condition number of the regressor over one period of ``plan``."""
    t = jnp.linspace(0.0, plan.period, samples, endpoint=False)
    q, qd, qdd = fourier_samples(
        plan.period, jnp.asarray(plan.q0), jnp.asarray(plan.a), jnp.asarray(plan.b), t
    )
    return float(normalized_condition(regressor(q, qd, qdd, friction_vel).reshape(-1, 12)))


def plan_rows(plan: FourierPlan) -> list:
    """The ``[plan]`` rows (key, value, unit) of a "fourier" plan file (``files.save_plan``)."""
    check_plan(plan)
    return [
        ("period", float(plan.period), "s"),
        ("cycles", int(plan.cycles), "periods"),
        ("q0", np.asarray(plan.q0, float).tolist(), "rad, angles at every period start"),
        ("a", np.asarray(plan.a, float).tolist(), "rad/s, cos amplitudes, joint x harmonic"),
        ("b", np.asarray(plan.b, float).tolist(), "rad/s, sin amplitudes, joint x harmonic"),
    ]


def build_fourier(t, arm: ArmParams, dt: float, path) -> Reference:
    """``files.PLAN_KINDS["fourier"]``: the ``Reference`` of a "fourier" ``[plan]`` table.

    Keys: period (s), cycles, q0 (2,) rad, a and b (2, L) rad/s; the series starts every
    period at q0 with zero velocity and acceleration, so harmonic 1 of a and b is set from
    the others when the file is read (``rest_start``).
    """
    t.allow(["kind", "period", "cycles", "q0", "a", "b"])
    a = t.numbers("a", "rad/s", (2, -1))
    b = t.numbers("b", "rad/s", (2, -1))
    if a.shape != b.shape or a.shape[1] < 2:
        raise InputError(
            f"a, b: shapes {a.shape}, {b.shape} are not allowed; expected equal (2, L) with L >= 2"
        )
    a, b = (np.asarray(v) for v in rest_start(jnp.asarray(a), jnp.asarray(b)))
    plan = FourierPlan(
        t.number("period", "s", lo=0.0, lo_open=True),
        t.integer("cycles", "periods", lo=1),
        t.numbers("q0", "rad", (2,)),
        a,
        b,
    )
    return fourier_reference(plan, arm, dt)
