"""What the theorems take, measured on a run or given a priori by the reference.

From a ``Trajectory``: the observer errors xi tilde (``observer_errors``, at one time
``observer_error_at``, their steady maximum ``steady_observer_error``, xi_sum(0)
``initial_error_sum``), the tracking errors e (``tracking_errors``, ``tracking_error_at``,
``steady_tracking_error``) and delta = sup |df/dt| (``disturbance_rate``). A priori, from the
planned reference and the inverse dynamics: the total disturbance f* and its rate
(``reference_disturbance``, ``reference_disturbance_rate``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ladrc_jax.dynamics import bias_forces, mass_matrix

__all__ = [
    "inverse_dynamics_torque",
    "reference_disturbance",
    "reference_disturbance_rate",
    "observer_errors",
    "initial_error_sum",
    "is_first_sample",
    "observer_error_at",
    "tracking_error_at",
    "disturbance_rate",
    "steady_observer_error",
    "tracking_errors",
    "steady_tracking_error",
]


def inverse_dynamics_torque(true_arm, scenario, q, qd, qdd, t):
    """u* (2,) (N m) that gives the scenario's plant the acceleration qdd at (q, qd, t):
    M(q) qdd + N(q, qd) + G(q) + friction(qd) - d(t)."""
    from ladrc_jax import scenarios as sc

    return (
        mass_matrix(true_arm, q) @ qdd
        + bias_forces(true_arm, q, qd)
        + sc.friction(scenario, qd)
        - sc.disturbance(scenario, t)
    )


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

    u = jax.vmap(lambda *x: inverse_dynamics_torque(true_arm, s, *x))(ref.q, ref.qd, ref.qdd, ref.t)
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
