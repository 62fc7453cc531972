"""Search baselines at an equal rollout budget: random search and grid search.

Both search the same box as the gradient tuner (``Parameterization``), log-uniformly, and
spend a budget given in forward rollouts: one candidate costs S rollouts (S scenarios), so a
budget B buys floor(B / S) candidates. Candidates outside the discrete stability region
(``StabilityLimit``) are discarded before any rollout and cost nothing, exactly as the
gradient tuner never rolls out such a point. Candidate 0 of both searches is the start gains
(the point the gradient tuner starts from), so both best-so-far curves start at the same
value. Candidates are evaluated in ``vmap``-ed batches.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.program_cache import LEAF
from tuning.cache import chunked_map, memoised_program, row_shards
from tuning.fit import batch_tree
from tuning.objective import Objective
from tuning.parameterization import Parameterization, limit_applies

METHODS = ("random", "grid")


class SearchResult(NamedTuple):
    """Outcome of a search; candidate axis m in evaluation order.

    Attributes
    ----------
    method : "random" or "grid".
    best_gains : gains NamedTuple ((2,) fields) of the best candidate.
    best_objective : float.
    theta : (m, n) candidates.  objective : (m,) their objective (inf where not finite).
    best_so_far : (m,) running minimum.  rollouts : (m,) cumulative rollouts.
    budget : rollouts allowed.  discarded : candidates dropped as unstable (not rolled out).
    """

    method: str
    best_gains: Any
    best_objective: float
    theta: np.ndarray
    objective: np.ndarray
    best_so_far: np.ndarray
    rollouts: np.ndarray
    budget: float
    discarded: int


def _check_budget(objective: Objective, budget) -> int:
    if not (np.isfinite(budget) and budget >= 0):
        raise InputError(f"budget={budget} is out of range; allowed [0, inf) rollouts")
    return int(budget // objective.n_scenarios)


def evaluate(objective: Objective, param: Parameterization, thetas, *, weights=None,
             batch: int = 32) -> np.ndarray:
    """Objective of each candidate theta (m, n), in vmapped batches; non-finite -> inf."""
    thetas = np.asarray(thetas)
    m = thetas.shape[0]
    if m == 0:
        return np.zeros(0)
    w = objective.weights if weights is None else weights
    batch = max(1, min(int(batch), m))
    fn = _batch_fn(objective, param, row_shards(batch))
    dtype = jnp.result_type(float)
    wb = batch_tree(w, batch, dtype)
    out = chunked_map(lambda th: fn(th, wb), thetas, batch, lambda h: jnp.asarray(h, dtype))
    vals = np.asarray(out, float)
    return np.where(np.isfinite(vals), vals, np.inf)


def _batch_fn(objective, param, shards: int = 1):
    """The candidates' values, (theta (B, n), w (B, ...)) -> (B,); loop constraints screen
    candidates, so no barrier in the value. An ``Objective`` runs the batch's rollouts on one
    lane axis (``Objective.batched``)."""
    if isinstance(objective, Objective):
        def values(theta, w):
            return objective.batched(jax.vmap(param.to_gains)(theta), w, barrier=False)
    else:
        def values(theta, w):
            return jax.vmap(lambda t, wi: objective(param.to_gains(t), wi))(theta, w)

    # keyed by the map theta -> gains alone: another box (around another start) computes the same
    return memoised_program("search value", (objective, param.mapping), lambda: values, LEAF,
                            shards)


_RADIUS_CHUNK = 512
_SURVIVOR_CHUNK = 64


def _stable(param, limit, thetas) -> np.ndarray:
    """Bool (m,): inside the stability limit (all True without a limit or for PID).

    Under loop constraints the draws are first screened on the envelope points of extreme
    input gain (``_screen``) and only the survivors checked on the whole envelope: the same
    answer, at a fraction of the cost (most draws fail at an extreme point)."""
    thetas = np.asarray(thetas)
    if not limit_applies(param, limit) or len(thetas) == 0:
        return np.ones(len(thetas), bool)
    screen = _screen(limit)
    if screen is None:
        return _radius(param, limit, thetas, _RADIUS_CHUNK) < limit.rho_max
    ok = _radius(param, screen, thetas, _RADIUS_CHUNK) < limit.rho_max
    if ok.any():
        ok[ok] = _radius(param, limit, thetas[ok], _SURVIVOR_CHUNK) < limit.rho_max
    return ok


def radius_program(param, limit, shards: int = 1):
    """Compiled (m, n) theta -> (m,) largest feasibility index of ``limit`` over the joints
    (the m rows split over ``shards`` devices)."""
    return memoised_program("search radius", (param.mapping, limit), lambda: jax.vmap(
        lambda th: jnp.max(limit.radius(param.to_gains(th)))), LEAF, shards)


def _radius(param, limit, thetas, chunk) -> np.ndarray:
    """(m,) largest feasibility index of ``limit`` over the joints, in chunks."""
    fn = radius_program(param, limit, row_shards(chunk))
    put = lambda h: jnp.asarray(h, jnp.result_type(float))  # noqa: E731
    return chunked_map(fn, thetas, chunk, put)


def _screen(limit):
    """``limit`` on its envelope points of smallest and largest input gain of each joint, or
    None (no envelope, or no fewer points). It refuses no design that the whole envelope
    admits: its soft minima of margins over fewer points are no smaller (-tau log sum exp),
    its soft maxima of Ms and noise gain no larger, stability at fewer points is no harder
    and its largest spectral radius no larger."""
    b = getattr(limit, "b", None)
    if b is None:
        return None
    b = np.asarray(b)
    rows = sorted({int(pick(b[:, j])) for j in range(b.shape[1])
                   for pick in (np.argmin, np.argmax)})
    return None if len(rows) >= b.shape[0] else dataclasses.replace(limit, b=b[rows])


def _result(method, objective, param, thetas, vals, budget, discarded) -> SearchResult:
    best_so_far = np.minimum.accumulate(vals) if len(vals) else np.zeros(0)
    rollouts = objective.n_scenarios * np.arange(1, len(vals) + 1, dtype=float)
    i = int(np.argmin(vals)) if len(vals) else 0
    gains = param.to_gains(jnp.asarray(thetas[i]))
    gains = type(gains)(*(np.asarray(f) for f in gains))
    return SearchResult(method, gains, float(vals[i]) if len(vals) else np.inf,
                        np.asarray(thetas), vals, best_so_far, rollouts, float(budget),
                        int(discarded))


def random_search(objective: Objective, param: Parameterization, budget: float, *,
                  seed: int = 0, start=None, limit=None, weights=None,
                  batch: int = 32, max_draws_per_candidate: int = 100) -> SearchResult:
    """Log-uniform random search in the box of ``param``.

    Parameters
    ----------
    budget : rollouts to spend (candidates = floor(budget / S)).
    seed : PRNG seed of the candidates.
    start : gains evaluated as candidate 0 (the gradient tuner's start); optional.
    limit : ``StabilityLimit``; unstable draws are discarded (not counted) and redrawn.
    max_draws_per_candidate : give up (ValueError) after this many discarded draws per
        candidate.
    """
    n_cand = _check_budget(objective, budget)
    key = jax.random.PRNGKey(seed)
    thetas = [] if start is None else [param.from_gains(start)]
    discarded = 0
    while len(thetas) < n_cand:
        key, sub = jax.random.split(key)
        draw = param.sample(sub, _RADIUS_CHUNK)
        for th, good in zip(draw, _stable(param, limit, draw), strict=True):
            if len(thetas) >= n_cand:
                break
            if good:
                thetas.append(th)
            else:
                discarded += 1
        if discarded > max_draws_per_candidate * n_cand + 1000:
            raise InputError("random search: almost no candidate in the box is inside the"
                             " stability region; narrow the bounds")
    thetas = np.asarray(thetas[:n_cand]).reshape(-1, param.n)
    vals = evaluate(objective, param, thetas, weights=weights, batch=batch)
    return _result("random", objective, param, thetas, vals, budget, discarded)


def grid_points(param: Parameterization, n_candidates: int) -> int:
    """Points per free coordinate of the largest full grid with at most n_candidates points."""
    p = max(int(np.floor(max(n_candidates, 1) ** (1.0 / param.n) + 1e-9)), 1)
    while (p + 1) ** param.n <= n_candidates:
        p += 1
    return p


def grid_search(objective: Objective, param: Parameterization, budget: float, *,
                start=None, limit=None, weights=None, batch: int = 32) -> SearchResult:
    """Full log-spaced grid in the box, as fine as the budget allows (same points per
    coordinate); unstable grid points are dropped. With ``start``, it is candidate 0 and the
    grid gets one candidate less."""
    n_cand = _check_budget(objective, budget)
    head = [] if start is None else [param.from_gains(start)]
    room = max(n_cand - len(head), 0)
    if room >= 2:
        # the grid is refined until its stable points fill the budget
        p = grid_points(param, room)
        while (p + 1) ** param.n <= 64 * room:
            if int(_stable(param, limit, param.grid(p + 1)).sum()) > room:
                break
            p += 1
        g = param.grid(p)
        ok = _stable(param, limit, g)
        grid, discarded = g[ok][:room], int(np.sum(~ok))
    else:
        grid, discarded = np.zeros((0, param.n)), 0
    thetas = np.concatenate([np.asarray(head).reshape(-1, param.n), grid])[:n_cand]
    vals = evaluate(objective, param, thetas, weights=weights, batch=batch)
    return _result("grid", objective, param, thetas, vals, budget, discarded)
