"""Tracking-vs-effort Pareto front: K tuning runs, ``vmap``-ed over K effort weights, in one loop.

Member k minimises the objective with the effort terms (``Weights.effort`` and
``Weights.increment``, the torque chatter that noise causes) multiplied by ``lambda_k``;
tracking and saturation weights stay. Every member has its own optimiser state and step
scale and the same rejection rule as ``fit``. The front is each member's final (tracking,
effort) pair, both unweighted: RMS Cartesian error (m) and RMS torque increment (N m per
sample), averaged over the scenario set.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from tuning.fit import MIN_SCALE, History, default_optimizer, history_of, run_members
from tuning.objective import Objective, Weights
from tuning.parameterization import check_start, default_limit, parameterization


class ParetoFront(NamedTuple):
    """Result of ``pareto_front``; member axis K.

    Attributes
    ----------
    scale : (K,) multipliers lambda_k of the effort weights.
    gains : gains NamedTuple with (K, 2) fields (final iterates).
    objective : (K,) final weighted objective of each member (its own weights).
    track_rms_m : (K,) RMS Cartesian error, mean over scenarios of per-scenario RMS (m).
    increment_rms_Nm : (K,) RMS torque increment per sample, mean over scenarios (N m).
    effort_rms_Nm : (K,) RMS torque, mean over scenarios (N m).
    history : History with (N+1, K) arrays.
    """

    scale: np.ndarray
    gains: Any
    objective: np.ndarray
    track_rms_m: np.ndarray
    increment_rms_Nm: np.ndarray
    effort_rms_Nm: np.ndarray
    history: History


def effort_scales(k: int, low: float = 0.1, high: float = 10.0) -> np.ndarray:
    """K multipliers log-spaced over [low, high] (K = 1 gives 1)."""
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise InputError(f"pareto K={k!r} is out of range; allowed integers >= 1")
    return np.ones(1) if k == 1 else np.geomspace(low, high, k)


def pareto_front(objective: Objective, init, scales, steps: int = 200, optimizer=None, *,
                 mode: str = "auto", param=None, freeze=(), bounds=None, limit: Any = "auto",
                 on_unstable: str = "refuse", rollouts_per_grad=None,
                 callback=None) -> ParetoFront:
    """Tune K members at once, member k with effort weights scaled by ``scales[k]``.

    Parameters
    ----------
    objective : the objective whose ``weights`` are the base.
    init : start gains shared by every member.
    scales : (K,) positive multipliers (``effort_scales``).
    steps, optimizer, mode, param, freeze, bounds, limit, on_unstable, rollouts_per_grad,
    callback : as in ``fit``.

    Returns
    -------
    ParetoFront
    """
    scales = np.atleast_1d(np.asarray(scales, dtype=float))
    if scales.ndim != 1 or np.any(~(scales > 0)) or np.any(~np.isfinite(scales)):
        raise InputError(f"pareto scales={scales.tolist()} are out of range; allowed (0, inf)")
    optimizer = default_optimizer() if optimizer is None else optimizer
    param = parameterization(init, freeze, bounds) if param is None else param
    if isinstance(limit, str):
        limit = default_limit(objective, param.kind)
    init = check_start(param, limit, init, on_unstable)
    base = objective.weights
    k = len(scales)
    weights = Weights(jnp.full(k, base.track), jnp.asarray(base.effort * scales),
                      jnp.asarray(base.increment * scales), jnp.full(k, base.saturation))
    theta0 = np.repeat(param.from_gains(init)[None], k, axis=0)
    recs, mode, rpg, stop = run_members(
        objective, param, theta0, weights, optimizer, int(steps), mode=mode, limit=limit,
        rollouts_per_grad=rollouts_per_grad, checkpoint=None, checkpoint_every=0, resume=False,
        callback=callback, min_scale=MIN_SCALE, meta=None)
    hist = history_of(param, recs, mode, rpg, stop, squeeze=False)
    final = jnp.asarray(hist.theta[-1])
    gains = jax.vmap(param.to_gains)(final)
    # one member at a time through the objective's compiled terms (shared with breakdown)
    per = [objective.concrete_terms(param.to_gains(final[i])) for i in range(k)]
    t = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *per)
    div = t.diverged

    def rms(x):
        return np.where(div.any(axis=-1), np.inf, np.mean(np.sqrt(x), axis=-1))

    return ParetoFront(scales, type(gains)(*(np.asarray(f) for f in gains)),
                       np.asarray(hist.objective[-1]), rms(t.track), rms(t.increment),
                       rms(t.effort), hist)
