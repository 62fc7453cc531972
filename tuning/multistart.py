"""Multi-start tuning: N starts around the default start, tuned as one batched program.

Starts. Start 0 is the (feasible) default start; starts 1 .. N-1 are drawn log-uniformly
within x/÷ ``SPREAD`` of it in every free natural coordinate (wc, wo/wc, b0 for LADRC; kp,
ki, kd for PID), intersected with the parameterisation's box, from ``PRNGKey(seed)``
(``Parameterization.around(...).sample``): the same seed gives the same starts.

Feasibility. A start that the limit refuses (the stability limit, or the loop constraints
of a ``tuning.constraints.MarginLimit``) is projected back along the segment (in theta)
towards start 0, which the limit accepts, by bisection on the limit's feasibility index
(``radius < rho_max``), all starts at once: each start becomes the point of its segment
nearest to it that the limit accepts, so every start is feasible before the first
iteration, as the single start is. A start that the limit accepts but whose rollout diverges
(objective or gradient not finite) is moved halfway towards start 0 until it does not (at
most 8 times). The iterations then keep each member feasible by the
accept / reject rule of ``tuning.fit``.

Tuning. ``run_members`` of ``tuning.fit`` runs the N members as one vmapped program per
iteration (each member with its own optimiser state, step scale and accept / reject);
nothing loops over the starts in Python. With several devices whose number divides N (the
command line makes one CPU device per core, ``ladrc_jax.xla_options.host_devices``), each
device runs that program on its block of the starts (``tuning.cache.row_shards``), and so do
the feasibility checks above.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from tuning.cache import row_shards
from tuning.parameterization import limit_applies

__all__ = ["SPREAD", "MultiStart", "spread_starts", "project_feasible", "summarise", "tune_starts"]

SPREAD = 2.0  # starts 1..N-1: log-uniform within x/÷ 2 of start 0
_BISECT = 30  # halvings of the segment towards start 0
_HALVINGS = 8  # a diverging start: at most 8 moves halfway towards start 0
BASIN_RTOL = 1e-3  # finals within 0.1 % of the best count as the best basin


class MultiStart(NamedTuple):
    """Summary of a multi-start run (``summarise``).

    Attributes
    ----------
    final : (N,) final objective per start.
    best : index of the start with the lowest final objective.
    default_in_best_basin : start 0 ends within ``BASIN_RTOL`` of the best.
    in_best_basin : number of starts that end within ``BASIN_RTOL`` of the best.
    projected : (N,) bool, start moved back into the feasible set.
    devices : devices the starts were split over (``tuning.cache.row_shards``).
    """

    final: np.ndarray
    best: int
    default_in_best_basin: bool
    in_best_basin: int
    projected: np.ndarray
    devices: int = 1

    def as_dict(self) -> dict:
        f = self.final[np.isfinite(self.final)]
        return {
            "n": int(len(self.final)),
            "spread_factor": SPREAD,
            "best_start": self.best,
            "best_objective": float(self.final[self.best]),
            "default_objective": float(self.final[0]),
            "median_objective": float(np.median(f)) if f.size else None,
            "worst_objective": float(np.max(f)) if f.size else None,
            "in_best_basin": self.in_best_basin,
            "basin_rtol": BASIN_RTOL,
            "default_in_best_basin": self.default_in_best_basin,
            "projected_starts": int(np.sum(self.projected)),
            "final_objective": self.final.tolist(),
            "devices": self.devices,
        }


def spread_starts(param, theta0, n: int, seed: int = 0) -> np.ndarray:
    """theta (n, param.n): ``theta0`` first, then n - 1 draws around it (module docstring)."""
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise InputError(f"starts={n!r} is out of range; allowed integers >= 1")
    theta0 = np.asarray(theta0, float).reshape(1, param.n)
    if n == 1:
        return theta0
    gains = param.to_gains(jnp.asarray(theta0[0]))
    box = param.around(type(gains)(*(np.asarray(f, float) for f in gains)), SPREAD)
    draws = box.sample(jax.random.PRNGKey(seed), n - 1)
    return np.concatenate([theta0, np.asarray(param.clip(jnp.asarray(draws)), float)])


def project_feasible(param, limit, thetas) -> tuple[np.ndarray, np.ndarray]:
    """Move refused starts towards start 0 (module docstring).

    Returns
    -------
    (theta (N, n), projected (N,) bool). InputError when start 0 is refused.
    """
    thetas = np.asarray(thetas, float)
    if not limit_applies(param, limit):
        return thetas, np.zeros(len(thetas), bool)
    from tuning.baselines import radius_program

    radius = radius_program(param, limit, row_shards(len(thetas)))
    dtype = jnp.result_type(float)

    def accepts(th):  # host arrays in and out
        return np.asarray(radius(np.asarray(th, dtype))) < limit.rho_max

    anchor = thetas[:1]

    def at(t):  # (N,) fraction of the way to start 0
        return (1.0 - t)[:, None] * thetas + t[:, None] * anchor

    ok = accepts(thetas)
    if not ok[0]:
        raise InputError(
            "start 0 is not accepted by the limit; restore it first"
            " (tuning.parameterization.check_start)"
        )
    lo, hi = np.zeros(len(thetas)), np.where(ok, 0.0, 1.0)
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        good = accepts(at(mid))
        hi = np.where(ok, hi, np.where(good, mid, hi))
        lo = np.where(ok, lo, np.where(good, lo, mid))
    return at(hi), ~ok


def finite_starts(objective, param, thetas, weights, optimizer, mode, limit):
    """Starts whose objective or gradient is not finite (a diverging rollout) moved halfway
    towards start 0, up to ``_HALVINGS`` times, evaluated by the compiled iteration of
    ``tuning.fit`` (a zero step), the program the run then uses. Returns (theta, moved,
    evaluation): the step's output at the returned theta, which the run starts from, or None
    when the halvings ran out before every start was finite."""
    from tuning.fit import batched_init, compile_step

    step = compile_step(objective, param, mode, limit, optimizer, row_shards(len(thetas)))
    th = np.array(thetas, float)
    moved = np.zeros(len(th), bool)
    dtype = jnp.result_type(float)
    init = batched_init(optimizer)
    for i in range(_HALVINGS):  # the arguments on the host: no program per operation
        t = np.asarray(th, dtype)
        z = np.zeros(len(th), dtype)
        args = (t, z, np.zeros_like(t), z, init(t), z, weights)
        if i == 0 and hasattr(step, "prefetch"):  # its programs loaded side by side
            step.prefetch(*args)
        out = step(*args)
        bad = ~np.asarray(out.ok)
        if not bad.any() or bad[0]:  # start 0 refused: the run reports it
            return th, moved, out
        th[bad] = 0.5 * (th[bad] + th[0])
        moved |= bad
    return th, moved, None


def summarise(final, projected, devices: int = 1) -> MultiStart:
    """``MultiStart`` of the final objectives (N,) of a run."""
    final = np.asarray(final, float)
    vals = np.where(np.isfinite(final), final, np.inf)
    best = int(np.argmin(vals))
    near = vals <= vals[best] + BASIN_RTOL * abs(vals[best])
    return MultiStart(final, best, bool(near[0]), int(near.sum()), np.asarray(projected, bool),
                      int(devices))


def member(recs: dict, i: int) -> dict:
    """The records of member i of ``run_members`` (member axis kept, length 1)."""
    return {k: (v[:, i : i + 1] if v.ndim >= 2 else v) for k, v in recs.items()}


def tune_starts(
    objective,
    param,
    start,
    optimizer,
    steps: int,
    n: int,
    *,
    seed: int = 0,
    mode: str = "forward",
    limit=None,
    **kw,
):
    """Tune ``n`` starts around ``start`` (feasible gains) as one batched run.

    ``kw`` goes to ``tuning.fit.run_members`` (checkpoint, callback, ...). Returns
    (``History`` of the best start, ``MultiStart``).
    """
    from tuning.fit import MIN_SCALE, batch_tree, history_of, run_members

    thetas, projected = project_feasible(
        param, limit, spread_starts(param, param.from_gains(start), n, seed)
    )
    dtype = jnp.result_type(float)
    weights = batch_tree(objective.weights, n, dtype)
    evaluated = None
    if mode != "auto" and not kw.get("resume"):
        thetas, moved, evaluated = finite_starts(objective, param, thetas, weights, optimizer,
                                                 mode, limit)
        projected = projected | moved
    kw = {
        "rollouts_per_grad": None,
        "checkpoint": None,
        "checkpoint_every": 0,
        "resume": False,
        "callback": None,
        "min_scale": MIN_SCALE,
        "meta": None,
        "evaluated": evaluated,
        **kw,
    }
    recs, mode, rpg, stop = run_members(
        objective,
        param,
        jnp.asarray(thetas, dtype),
        weights,
        optimizer,
        int(steps),
        mode=mode,
        limit=limit,
        **kw,
    )
    summary = summarise(recs["objective"][-1], projected, row_shards(n))
    best = history_of(param, member(recs, summary.best), mode, rpg, stop, squeeze=True)
    return best, summary
