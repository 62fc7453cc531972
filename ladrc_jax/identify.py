"""Identification of the arm from a log: filtered-derivative least squares, optionally
refined on the simulation error over short replay windows (multiple shooting).

1. ``least_squares``: the angles through a zero-phase Butterworth low-pass
   (``scipy.signal.filtfilt``, order 4, cutoff ``cutoff`` Hz); velocities and accelerations
   by central differences of the filtered angles; the torque centred on the sample instants
   (``centred_torque``) and, like every regressor column, through the same low-pass
   (parallel filtering); decimated to about 4 samples per cutoff period so the residuals are
   close to white; weighted least squares on u = Y(q, qd, qdd) pi (one weight per joint, its
   residual standard deviation). The numerical rank of the column-normalised regressor is
   checked first.
2. ``refine``: the logged torques are replayed through the model from the filtered state
   at the start of each window of ``window`` s by the loop engine (``run_loop`` with the
   replay controller ``controllers.ReplayTorques`` and the reducer of the simulation error
   ``replay_error_reducer``: RK4, torque held over each period, as every rollout), and the
   angle error over all windows is minimised by
   Levenberg-Marquardt (``scipy.optimize.least_squares``) with the Jacobian from
   ``jax.jacfwd``. Short windows keep the open-loop replay from drifting.

The summary, residual CSV and replay figure of a result are in ``identify_report``.
See docs/identification.md for the equations and the choices.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.logs import Log, LogError
from ladrc_jax.loop import Reducer
from ladrc_jax.params import ArmParams, check_range
from ladrc_jax.regressor import PARAM_NAMES, regressor

RCOND = 1e-3  # singular values of the normalised regressor below RCOND * s_max: rank loss


class Filtered(NamedTuple):
    """Filtered signals of a log, each (n, 2): q (rad), qd (rad/s), qdd (rad/s^2), tau (N m)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


class LeastSquares(NamedTuple):
    """Result of ``least_squares``.

    Attributes
    ----------
    pi, se : (12,) estimate and standard error, ordered as ``PARAM_NAMES`` (SI units).
    condition : condition number of the column-normalised weighted regressor.
    residual_rms : (2,) torque residual per joint (N m).
    rows : number of samples used.
    """

    pi: np.ndarray
    se: np.ndarray
    condition: float
    residual_rms: np.ndarray
    rows: int


def filtered(log: Log, cutoff: float = 10.0, order: int = 4) -> Filtered:
    """Zero-phase low-passed angles and torques; derivatives by central differences."""
    check_range("cutoff", cutoff, 0.0, 0.45 / log.dt)

    def lp(x):
        return _lowpass(x, log.dt, cutoff, order)

    q = lp(log.q)
    qd = lp(log.qd) if log.qd is not None else np.gradient(q, log.dt, axis=0)
    return Filtered(q, qd, np.gradient(qd, log.dt, axis=0), lp(centred_torque(log.tau)))


def centred_torque(tau: np.ndarray) -> np.ndarray:
    """Torque at the sample instants: row k of a log is held over [t_k, t_k+1), so the torque
    centred on t_k is the mean of rows k-1 and k (row 0 kept)."""
    out = np.array(tau, dtype=float)
    out[1:] = 0.5 * (tau[1:] + tau[:-1])
    return out


def _lowpass(x, dt: float, cutoff: float, order: int):
    """Zero-phase Butterworth low-pass of ``x`` along axis 0 (forward and backward)."""
    from scipy.signal import butter, filtfilt

    b, a = butter(order, 2.0 * cutoff * dt)
    return filtfilt(b, a, x, axis=0)


def _edge(log: Log, cutoff: float) -> int:
    """Samples trimmed at each end (filter transients): 3 cutoff periods."""
    return int(np.ceil(3.0 / cutoff / log.dt))


def check_identifiable(Y: np.ndarray, names=PARAM_NAMES, rcond: float = RCOND) -> float:
    """Condition number of the column-normalised ``Y`` (rows, p); ``LogError`` if rank-deficient.

    A column of (near) zeros (norm below 1e-6 of the largest), or a null direction (singular
    value below ``rcond`` s_max), makes the parameters with a weight above 0.1 in that
    direction not identifiable; they are named.
    """
    norms = np.linalg.norm(Y, axis=0)
    zero = norms <= 1e-6 * norms.max()
    Yn = Y / np.where(zero, 1.0, norms)
    _, s, vt = np.linalg.svd(Yn[:, ~zero], full_matrices=False)
    weak = s < rcond * s[0]
    bad = set(np.flatnonzero(zero))
    kept = np.flatnonzero(~zero)
    for v in vt[weak]:
        bad |= set(kept[np.abs(v) > 0.1])
    if bad:
        rank = int(np.sum(~weak))
        raise LogError(
            f"the data do not excite the model: regressor rank {rank} of {len(names)}"
            f" (rcond {rcond:g}); not identifiable: "
            f"{', '.join(names[i] for i in sorted(bad))}"
            " (move every joint in both directions, e.g. ladrc-jax excite)"
        )
    return float(s[0] / s[-1])


def least_squares(
    log: Log, *, friction_vel: float = 0.01, cutoff: float = 10.0, order: int = 4
) -> tuple[LeastSquares, Filtered]:
    """Weighted least squares on the inverse-dynamics regressor with filtered derivatives.

    Returns
    -------
    (LeastSquares, Filtered): the estimate and the filtered signals (full rate).
    """
    f = filtered(log, cutoff, order)
    e = _edge(log, cutoff)
    step = max(1, int(np.floor(1.0 / (4.0 * cutoff * log.dt))))
    sl = slice(e, f.q.shape[0] - e, step)
    if f.q[sl].shape[0] < 3 * len(PARAM_NAMES):
        raise LogError(
            f"too short: {f.q[sl].shape[0]} samples after trimming the filter"
            " transients; need a longer log"
        )
    Y_full = np.asarray(regressor(f.q, f.qd, f.qdd, friction_vel))
    Y = _lowpass(Y_full, log.dt, cutoff, order)[sl]  # (m, 2, p)
    tau = f.tau[sl]
    check_identifiable(Y.reshape(-1, Y.shape[-1]))
    pi = np.linalg.lstsq(Y.reshape(-1, Y.shape[-1]), tau.ravel(), rcond=None)[0]
    sigma = np.maximum(np.std(tau - Y @ pi, axis=0), 1e-12)  # per joint
    Yw = (Y / sigma[None, :, None]).reshape(-1, Y.shape[-1])
    tw = (tau / sigma).ravel()
    cond = check_identifiable(Yw)
    pi, *_ = np.linalg.lstsq(Yw, tw, rcond=None)
    r = tw - Yw @ pi
    s2 = float(r @ r) / max(1, r.size - pi.size)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(Yw.T @ Yw)))
    res = (tau - Y @ pi).reshape(-1, 2)
    return LeastSquares(pi, se, cond, np.sqrt(np.mean(res**2, axis=0)), int(tau.shape[0])), f


# --- simulation error -------------------------------------------------------------------------


def replay_error_reducer() -> Reducer:
    """Reducer of the simulation error of a replay whose reference holds the logged angles:
    q - q_r at every step after the first, (W, 2) rad for a reference of W + 1 samples.

    Record k holds the state at t_k; record 0 is the shooting state itself (the filtered
    state, not the measurement), so the error starts at record 1.
    """
    return Reducer(
        lambda carry0: (),
        lambda acc, rec: (acc, rec.q - rec.q_r),
        lambda acc, outs, carry: outs[1:],
    )


def _replay_error(pi, friction_vel, dt, q0, qd0, tau, y):
    """Replayed minus measured angles at the W samples after the start (q0, qd0) (rad).

    One ``run_loop``: the replay controller plays ``tau`` (W, 2) on the arm ``pi`` (nominal
    scenario with Coulomb scale ``friction_vel``: no noise, no limit, no disturbance); the
    reference is the measured angles ``y`` (W, 2) after the start, so the divergence guard
    stops a replay more than pi rad away from the log. The loop runs W + 1 periods; the
    command of the last one is never observed.
    """
    from ladrc_jax.controllers import ReplayTorques
    from ladrc_jax.loop import PlantState, run_loop
    from ladrc_jax.reference import Reference
    from ladrc_jax.scenarios import scenario

    angles = jnp.concatenate([q0[None], y])
    zeros = jnp.zeros_like(angles)
    t = dt * jnp.arange(angles.shape[0], dtype=angles.dtype)
    ref = Reference(t, angles, zeros, zeros, None, None, None)
    gains = ReplayTorques(jnp.concatenate([tau, tau[-1:]]))
    s = scenario("nominal", friction_vel=friction_vel)
    return run_loop(
        identified_arm(pi), gains, ref, s, replay_error_reducer(), dt=dt, start=PlantState(q0, qd0)
    )


@partial(jax.jit, static_argnames=("friction_vel", "dt"))
def replay_errors(pi, q0, qd0, tau, y, *, friction_vel, dt):
    """Simulation error of each window: ``q0, qd0`` (K, 2) start states, ``tau`` (K, W, 2)
    held torques, ``y`` (K, W, 2) measured angles after each start; returns the (K, W, 2)
    replayed minus measured angles (rad)."""
    return jax.vmap(_replay_error, (None, None, None, 0, 0, 0, 0))(
        pi, friction_vel, dt, q0, qd0, tau, y
    )


def _replay_flat(pi, q0, qd0, tau, y, friction_vel, dt):
    return replay_errors(pi, q0, qd0, tau, y, friction_vel=friction_vel, dt=dt).ravel()


_replay_jacobian = jax.jit(jax.jacfwd(_replay_flat), static_argnames=("friction_vel", "dt"))


class Windows(NamedTuple):
    """Replay windows cut from a log: starts (K,), start states (K, 2), torques (K, W, 2),
    measured angles after each start (K, W, 2)."""

    start: np.ndarray
    q0: np.ndarray
    qd0: np.ndarray
    tau: np.ndarray
    y: np.ndarray


def windows(log: Log, f: Filtered, window: float, cutoff: float) -> Windows:
    """Consecutive windows of ``window`` s started from the filtered state (multiple shooting)."""
    w = max(2, int(round(window / log.dt)))
    e = _edge(log, cutoff)
    starts = np.arange(e, log.q.shape[0] - e - w, w)
    if starts.size == 0:
        raise LogError(f"too short for replay windows of {window:g} s")
    idx = starts[:, None] + np.arange(w)[None, :]
    return Windows(starts, f.q[starts], f.qd[starts], log.tau[idx], log.q[idx + 1])


def refine(
    pi0,
    log: Log,
    f: Filtered,
    *,
    friction_vel: float = 0.01,
    window: float = 0.2,
    cutoff: float = 10.0,
    max_nfev: int = 20,
):
    """Levenberg-Marquardt on the windowed simulation error, started at ``pi0``.

    Returns
    -------
    (pi, se, rms0, rms): the refined (12,) parameters, their standard errors from the
    Gauss-Newton covariance s^2 (J^T J)^-1, and the RMS angle error (rad) of the replay
    before and after.
    """
    from scipy.optimize import least_squares as lsq

    wins = windows(log, f, window, cutoff)
    dtype = jnp.result_type(float)
    args = tuple(jnp.asarray(a, dtype) for a in (wins.q0, wins.qd0, wins.tau, wins.y))
    kw = dict(friction_vel=float(friction_vel), dt=float(log.dt))

    def resid(p):
        return np.asarray(_replay_flat(jnp.asarray(p, dtype), *args, **kw))

    def jac(p):
        return np.asarray(_replay_jacobian(jnp.asarray(p, dtype), *args, **kw))

    rms0 = float(np.sqrt(np.mean(resid(pi0) ** 2)))
    sol = lsq(
        resid,
        np.asarray(pi0, float),
        jac=jac,
        method="lm",
        x_scale="jac",
        max_nfev=max_nfev,
    )
    r = sol.fun
    s2 = float(r @ r) / max(1, r.size - sol.x.size)
    se = np.sqrt(s2 * np.diag(np.linalg.pinv(sol.jac.T @ sol.jac)))
    return sol.x, se, rms0, float(np.sqrt(np.mean(r**2)))


class Identification(NamedTuple):
    """Result of ``identify``; parameter vectors ordered as ``PARAM_NAMES`` (SI units).

    Attributes
    ----------
    pi, se : (12,) final estimate and its standard error.
    ls : ``LeastSquares`` (the linear step).
    replay_rms_ls, replay_rms : windowed replay angle RMS (rad) at the least-squares and the
        final estimate (equal when not refined).
    window : replay window (s).  friction_vel : Coulomb velocity scale (rad/s).
    """

    pi: np.ndarray
    se: np.ndarray
    ls: LeastSquares
    replay_rms_ls: float
    replay_rms: float
    window: float
    friction_vel: float


def identify(
    log: Log,
    *,
    friction_vel: float = 0.01,
    cutoff: float = 10.0,
    window: float = 0.2,
    refine_fit: bool = False,
    max_nfev: int = 20,
) -> tuple[Identification, Filtered]:
    """Identify the 12 parameters from ``log``: least squares, optionally refined.

    The refinement lowers the replay error but, on closed-loop logs with actuator noise, it
    moves the parameters away from the truth (docs/identification.md, "Refinement"), so the
    least-squares estimate is the default.

    Parameters
    ----------
    log : ``logs.Log``.  friction_vel : Coulomb velocity scale (rad/s).
    cutoff : low-pass cutoff (Hz).  window : replay window (s).
    refine_fit : run the simulation-error refinement.  max_nfev : its evaluation budget.

    Raises
    ------
    LogError
        Rank-deficient regressor (names the parameters) or a log too short.
    """
    check_range("friction_vel", friction_vel, 0.0)
    check_range("window", window, 2 * log.dt, 10.0)
    ls, f = least_squares(log, friction_vel=friction_vel, cutoff=cutoff)
    if not refine_fit:
        rms = replay_rms(ls.pi, log, f, friction_vel=friction_vel, window=window, cutoff=cutoff)
        return Identification(ls.pi, ls.se, ls, rms, rms, window, friction_vel), f
    pi, se, rms0, rms = refine(
        ls.pi, log, f, friction_vel=friction_vel, window=window, cutoff=cutoff, max_nfev=max_nfev
    )
    return Identification(pi, se, ls, rms0, rms, window, friction_vel), f


def replay_rms(
    pi,
    log: Log,
    f: Filtered,
    *,
    friction_vel: float = 0.01,
    window: float = 0.2,
    cutoff: float = 10.0,
) -> float:
    """RMS angle error (rad) of the windowed replay of ``log`` under ``pi``."""
    _, q, y = replayed(pi, log, f, friction_vel=friction_vel, window=window, cutoff=cutoff)
    return float(np.sqrt(np.mean((q - y) ** 2)))


def replayed(pi, log: Log, f: Filtered, *, friction_vel: float, window: float, cutoff: float):
    """(sample indices (m,), replayed angles (m, 2), measured angles (m, 2)) of every window."""
    wins = windows(log, f, window, cutoff)
    err = replay_errors(
        jnp.asarray(pi),
        *(jnp.asarray(a) for a in (wins.q0, wins.qd0, wins.tau, wins.y)),
        friction_vel=float(friction_vel),
        dt=float(log.dt),
    )
    idx = (wins.start[:, None] + 1 + np.arange(wins.y.shape[1])[None, :]).ravel()
    y = wins.y.reshape(-1, 2)
    return idx, y + np.asarray(err).reshape(-1, 2), y


def identified_arm(pi, arm: ArmParams = ArmParams()) -> ArmParams:
    """``arm`` (its lengths, g and payload kept) with ``pi`` as base, friction and offset.

    ``pi`` may be a JAX array (traced too: the replay differentiates through it); anything
    else becomes a float NumPy array.
    """
    if not isinstance(pi, jax.Array):
        pi = np.asarray(pi, float)
    return arm._replace(base=pi[:6], viscous=pi[6:8], coulomb=pi[8:10], tau_offset=pi[10:12])
