"""Logged joint data: reading and validating a CSV log, and simulating one.

A log is a CSV with a header row and the columns ``t, q1, q2, tau1, tau2`` (s, rad, rad,
N m, N m), optionally ``qd1, qd2`` (rad/s); other columns are ignored. ``tau`` is the
torque the controller commanded, ``q`` the measured angles.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.controllers import make_controller
from ladrc_jax.dynamics import accelerations
from ladrc_jax.errors import InputError
from ladrc_jax.io import atomic_write
from ladrc_jax.params import check_gains
from ladrc_jax.reference import Reference
from ladrc_jax.regressor import coefficients

REQUIRED = ("t", "q1", "q2", "tau1", "tau2")
OPTIONAL = ("qd1", "qd2")
MIN_DURATION = 2.0  # s
MIN_SAMPLES = 200
JITTER = 0.1  # allowed deviation of a sampling interval from the median, fraction of dt


class LogError(InputError):
    """A log that cannot be identified from; the message names the problem."""


class Log(NamedTuple):
    """A uniformly sampled log; arrays time-first.

    Attributes
    ----------
    t : (n,) s.  q : (n, 2) measured angles (rad).  tau : (n, 2) commanded torque (N m).
    qd : (n, 2) measured velocities (rad/s) or None.  dt : sampling period (s).
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None
    dt: float


def _table(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise LogError(f"{path}: cannot read the log ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"{path}: not a CSV text file ({exc})") from None
    if not rows:
        raise LogError(f"{path}: empty file; expected a header {', '.join(REQUIRED)}")
    return [c.strip() for c in rows[0]], rows[1:]


def read_log(path) -> Log:
    """Read and validate a CSV log; resample small timing jitter onto a uniform grid.

    Raises
    ------
    LogError
        Missing column, non-numeric cell, NaN or inf rows, non-increasing time, irregular
        sampling (an interval off the median by more than 10 %), or a log shorter than
        2 s or 200 samples; the message names the file, the column and the row.
    """
    path = Path(path)
    header, rows = _table(path)
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise LogError(
            f"{path}: missing column(s) {', '.join(missing)}; required"
            f" {', '.join(REQUIRED)} (optional {', '.join(OPTIONAL)})"
        )
    names = list(REQUIRED) + [c for c in OPTIONAL if c in header]
    if len([c for c in OPTIONAL if c in header]) == 1:
        raise LogError(f"{path}: only one of the optional columns qd1, qd2 is present")
    idx = [header.index(c) for c in names]
    data = np.empty((len(rows), len(names)))
    for i, r in enumerate(rows):
        for j, (c, k) in enumerate(zip(names, idx, strict=True)):
            try:
                data[i, j] = float(r[k])
            except (IndexError, ValueError):
                cell = r[k] if k < len(r) else ""
                raise LogError(
                    f"{path}: row {i + 2}, column {c}: {cell!r} is not a number"
                ) from None
    bad = np.flatnonzero(~np.all(np.isfinite(data), axis=1))
    if bad.size:
        shown = ", ".join(str(b + 2) for b in bad[:5]) + (" ..." if bad.size > 5 else "")
        raise LogError(f"{path}: {bad.size} row(s) with NaN or inf values (rows {shown})")
    return _uniform(path, dict(zip(names, data.T, strict=True)))


def _uniform(path, cols: dict) -> Log:
    t = cols["t"]
    n = t.size
    if n < 2:
        raise LogError(f"{path}: too short: {n} sample(s); need at least {MIN_SAMPLES}")
    steps = np.diff(t)
    back = np.flatnonzero(steps <= 0)
    if back.size:
        k = back[0] + 1
        raise LogError(
            f"{path}: time is not strictly increasing at row {k + 2}"
            f" (t = {t[k]:g} s after {t[k - 1]:g} s)"
        )
    dt = float(f"{np.median(steps):.9g}")  # the logged period, without the round-off of t
    off = np.flatnonzero(np.abs(steps - dt) > JITTER * dt)
    if off.size:
        k = off[0] + 1
        raise LogError(
            f"{path}: irregular sampling at row {k + 2}: interval"
            f" {steps[k - 1]:g} s against the median {dt:g} s (allowed +-10 %)"
        )
    duration = float(t[-1] - t[0])
    if n < MIN_SAMPLES or duration < MIN_DURATION:
        raise LogError(
            f"{path}: too short: {n} samples over {duration:g} s; need at least"
            f" {MIN_SAMPLES} samples and {MIN_DURATION:g} s"
        )
    m = int(math.floor(duration / dt + 1e-6)) + 1
    grid = t[0] + dt * np.arange(m)

    def on_grid(*keys):
        return np.stack([np.interp(grid, t, cols[k]) for k in keys], axis=-1)

    qd = on_grid("qd1", "qd2") if "qd1" in cols else None
    return Log(grid - t[0], on_grid("q1", "q2"), on_grid("tau1", "tau2"), qd, dt)


def write_log(path, log: Log) -> Path:
    """Write ``log`` as CSV (the format ``read_log`` reads), atomically."""
    cols = [log.t[:, None], log.q, log.tau] + ([log.qd] if log.qd is not None else [])
    names = list(REQUIRED) + (list(OPTIONAL) if log.qd is not None else [])
    data = np.concatenate(cols, axis=1)

    def write(f):
        f.write(",".join(names) + "\n")
        np.savetxt(f, data, delimiter=",", fmt="%.10g")

    return atomic_write(path, write)


class TrueArm(NamedTuple):
    """The plant of a simulated log, in identification parameters (``regressor.PARAM_NAMES``).

    Attributes
    ----------
    pi : (12,) base coefficients, viscous, Coulomb friction and torque offset (SI units).
    friction_vel : Coulomb velocity scale (rad/s).
    """

    pi: jax.Array
    friction_vel: float = 0.01


def plant_accelerations(pi, friction_vel, q, qd, tau):
    """qdd of the plant ``pi`` under commanded torque ``tau``: M^-1 (tau + offset - F - N - G)."""
    fric = pi[6:8] * qd + pi[8:10] * jnp.tanh(qd / friction_vel)
    return accelerations(coefficients(pi), q, qd, tau + pi[10:12] - fric)


def simulated_log(
    plant: TrueArm, gains, ref: Reference, *, noise_std=1e-4, torque_noise=0.0, seed: int = 0
) -> Log:
    """A closed-loop experiment on ``plant`` following ``ref``, logged like a real one.

    The controller (``gains``: PID or LADRC) reads q plus Gaussian noise ``noise_std`` (rad);
    the actuator applies the commanded torque plus Gaussian noise ``torque_noise`` (N m);
    RK4 with the torque held over each period. The log holds the noisy angles and the
    commanded torque, like an encoder and a controller log.
    """
    check_gains(gains)
    t = np.asarray(ref.t)
    dt = float(t[1] - t[0])
    n = t.size
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    dtype = jnp.result_type(float)
    noise = jnp.asarray(noise_std, dtype) * jax.random.normal(k1, (n, 2), dtype)
    tnoise = jnp.asarray(torque_noise, dtype) * jax.random.normal(k2, (n, 2), dtype)
    gains = type(gains)(*(jnp.asarray(g, dtype) for g in gains))
    y, u = _closed_loop_log(
        jnp.asarray(plant.pi, dtype), float(plant.friction_vel), gains, ref, noise, tnoise, dt
    )
    return Log(t - t[0], np.asarray(y), np.asarray(u), None, dt)


def _closed_loop_log(pi, friction_vel, gains, ref, noise, tnoise, dt):
    from ladrc_jax.loop import PlantState, integrate

    ctrl = make_controller(gains, dt)

    @jax.jit
    def run(pi, gains, ref, noise, tnoise):
        params, c0 = ctrl.init(gains, ref.q[0] + noise[0])

        def step(carry, x):
            plant, c = carry
            qr, qdr, qddr, nk, tk = x
            y = plant.q + nk
            c, u, _ = ctrl.step(params, c, y, (qr, qdr, qddr), lambda v: (v, False))
            tau = u + tk
            plant = integrate(
                lambda q, qd: plant_accelerations(pi, friction_vel, q, qd, tau), plant, dt, "rk4", 1
            )
            return (plant, c), (y, u)

        p0 = PlantState(ref.q[0], jnp.zeros_like(ref.q[0]))
        _, out = jax.lax.scan(step, (p0, c0), (ref.q, ref.qd, ref.qdd, noise, tnoise))
        return out

    return run(pi, gains, ref, noise, tnoise)
