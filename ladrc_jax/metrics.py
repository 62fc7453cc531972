"""Tracking metrics and differentiable losses of a ``Trajectory``.

Cartesian error e_k = x_k - x_ref_k (m). A diverged run gets ``inf`` for every error and
torque figure (never NaN), and ``tracking_loss`` is ``inf`` with zero gradient there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.rollout import Trajectory

METRIC_KEYS = ("rms_error_m", "max_error_m", "rms_x_m", "rms_y_m", "max_x_m", "max_y_m",
               "rms_joint_rad", "iae_m_s", "rms_torque_Nm", "max_torque_Nm", "diverged")


def _sq_norm(e):
    return jnp.sum(e**2, axis=-1)


def metric_arrays(out: Trajectory) -> dict:
    """The metrics as JAX arrays (works under ``vmap``/``jit``)."""
    e = out.x - out.x_ref
    dt = out.t[..., 1] - out.t[..., 0]
    se = _sq_norm(e)
    # sqrt only of strictly positive values: no NaN gradient at exact zero error
    norm = jnp.where(se > 0, jnp.sqrt(jnp.where(se > 0, se, 1.0)), 0.0)
    m = {
        "rms_error_m": jnp.sqrt(jnp.mean(se, axis=-1)),
        "max_error_m": jnp.max(norm, axis=-1),
        "rms_x_m": jnp.sqrt(jnp.mean(e[..., 0] ** 2, axis=-1)),
        "rms_y_m": jnp.sqrt(jnp.mean(e[..., 1] ** 2, axis=-1)),
        "max_x_m": jnp.max(jnp.abs(e[..., 0]), axis=-1),
        "max_y_m": jnp.max(jnp.abs(e[..., 1]), axis=-1),
        "rms_joint_rad": jnp.sqrt(jnp.mean(_sq_norm(out.q - out.q_ref), axis=-1)),
        "iae_m_s": jnp.sum(norm, axis=-1) * dt,
        "rms_torque_Nm": jnp.sqrt(jnp.mean(_sq_norm(out.u), axis=-1)),
        "max_torque_Nm": jnp.max(jnp.abs(out.u), axis=(-2, -1)),
    }
    m = {k: jnp.where(out.diverged, jnp.inf, v) for k, v in m.items()}
    m["diverged"] = out.diverged
    return m


# one compiled program per trajectory shape, not one per operation
_metric_program = jax.jit(metric_arrays)


def tracking_metrics(out: Trajectory) -> dict:
    """Metrics of a rollout as Python floats (numpy arrays for a batch of rollouts).

    Keys: ``rms_error_m``, ``max_error_m`` (Euclidean Cartesian error, m), ``rms_x_m``,
    ``rms_y_m``, ``max_x_m``, ``max_y_m`` (per axis, m), ``rms_joint_rad`` (joint space),
    ``iae_m_s`` (integral of |e|, m s), ``rms_torque_Nm``, ``max_torque_Nm``, ``diverged``,
    ``diverged_time_s`` (None when it did not diverge). The reductions run as one compiled
    program per trajectory shape (``metric_arrays`` jitted).
    """
    m = {k: np.asarray(v) for k, v in _metric_program(out).items()}
    step = np.asarray(out.diverged_step)
    t = np.asarray(out.t)
    at = np.take_along_axis(t, np.maximum(step, 0)[..., None], axis=-1)[..., 0]
    m["diverged_time_s"] = np.where(step >= 0, at, np.nan)
    if np.ndim(m["rms_error_m"]) == 0:
        py = {k: (bool(v) if k == "diverged" else _shortest(v)) for k, v in m.items()}
        py["diverged_time_s"] = None if step < 0 else _shortest(at)
        return py
    return m


def _shortest(x) -> float:
    """A Python float printed as briefly as its own precision allows (0.041, not 0.04100000195)."""
    x = np.asarray(x)[()]
    return float(np.format_float_positional(x, unique=True)) if np.isfinite(x) else float(x)


def tracking_loss(out: Trajectory):
    """Mean squared Cartesian tracking error (m^2); differentiable, ``inf`` if diverged."""
    mse = jnp.mean(_sq_norm(out.x - out.x_ref), axis=-1)
    return jnp.where(out.diverged, jnp.inf, mse)
