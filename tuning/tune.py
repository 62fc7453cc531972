"""The steps of a tuning run, as ``ladrc-jax tune`` chains them: build the problem, make the
start feasible, tune (one start or N batched starts), the search baseline, tuned PID.

Each step is a function of values (no command-line namespace); ``tuning.cli_tune`` parses the
arguments and calls them in order, and ``tuning.tune_report`` turns the results into
``report.json`` and the printed summary.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.value_cache import cached
from tuning.cache import memoised
from tuning.fit import DEFAULT_PATIENCE

__all__ = [
    "SEARCH_FACTOR",
    "Problem",
    "Start",
    "make_problem",
    "feasible_start",
    "tune",
    "search_baseline",
    "tune_pid",
]

SEARCH_FACTOR = 1.5  # constrained search baseline: box x/÷ 1.5 around the feasible start


class Problem(NamedTuple):
    """The objective of a run and its held-out counterpart.

    Attributes
    ----------
    objective : ``tuning.objective.Objective`` (with its loop constraints, if any).
    heldout : ``make_heldout(objective, seed + 1000)``.
    cache : dict kept with the objective: starts made feasible, by (kind, gains source).
    """

    objective: Any
    heldout: Any
    cache: dict


class Start(NamedTuple):
    """A feasible start: its parameterisation, the limit that screens steps, the gains."""

    param: Any
    limit: Any
    gains: Any


def make_problem(
    arm, scenarios, *, seed: int, plan, config, constraints, reference, source=""
) -> Problem:
    """Objective and held-out objective; built once per distinct set of values in a process
    (repeated runs reuse their compiled programs). ``reference`` is a function returning the
    tuning reference; ``source`` names where it came from (part of the key)."""
    from tuning.objective import check_specs, make_heldout, make_objective

    check_specs(scenarios)  # a bad name fails before the reference is computed

    def build():
        obj = make_objective(
            arm,
            scenarios=scenarios,
            seed=seed,
            plan=plan,
            config=config,
            dt=1e-3,
            constraints=constraints,
            reference=reference(),
        )
        return {"objective": obj, "heldout": make_heldout(obj, seed + 1000)}

    key = (
        type(arm)(*(None if x is None else np.asarray(x, float) for x in arm)),
        tuple(scenarios),
        seed,
        plan,
        config,
        constraints,
        str(source),
    )
    cached = memoised("tune objectives", key, build)
    return Problem(cached["objective"], cached["heldout"], cached)


def feasible_start(
    problem: Problem, kind: str, gains, on_unstable: str = "refuse", source=""
) -> Start:
    """The parameterisation and limit of ``kind`` ("ladrc" / "pid") and ``gains`` moved into
    the stability region / feasible set (``tuning.parameterization.check_start``); kept in
    ``problem.cache`` by (kind, source, on_unstable), and on disk by the values of the
    limit and the gains (``ladrc_jax.value_cache``, when on). Raises ``ConstraintError`` or
    ``InputError`` when no feasible start is found."""
    from tuning.parameterization import check_start, default_limit, parameterization

    key = (kind, str(source), on_unstable)
    if key not in problem.cache:
        param = parameterization(gains)
        limit = default_limit(problem.objective, kind)
        inputs = (kind, param, limit, gains, on_unstable)
        moved = cached("feasible_start", inputs,
                       lambda: check_start(param, limit, gains, on_unstable), type(gains))
        problem.cache[key] = Start(param, limit, moved)
    return problem.cache[key]


def tune(
    problem: Problem,
    start: Start,
    *,
    lr: float,
    iterations: int,
    mode: str,
    starts: int = 1,
    seed: int = 0,
    patience=DEFAULT_PATIENCE,
    **kw,
):
    """Tune from ``start``: ``tuning.fit.fit`` for one start, ``tuning.multistart`` for
    ``starts`` > 1 (its rollout count per start), with ``default_optimizer(lr, patience)``.
    ``kw``: checkpoint, checkpoint_every, resume, callback, meta, stage. Returns
    (``History`` of the (best) start, ``MultiStart`` or None)."""
    import jax

    from tuning.fit import default_optimizer, fit

    # transferred as they are (jnp.asarray would compile a copy of each host array)
    gains = type(start.gains)(*(jax.device_put(f) for f in start.gains))
    opt = default_optimizer(lr, patience=patience)
    if starts == 1:
        return fit(
            problem.objective,
            gains,
            opt,
            iterations,
            param=start.param,
            mode=mode,
            limit=start.limit,
            on_unstable="checked",  # feasible_start checked it
            **kw,
        ), None
    from tuning.multistart import tune_starts

    hist, summary = tune_starts(
        problem.objective,
        start.param,
        gains,
        opt,
        iterations,
        starts,
        seed=seed,
        mode=mode,
        limit=start.limit,
        **kw,
    )
    return hist._replace(rollouts=hist.rollouts / starts), summary


def search_baseline(problem: Problem, start: Start, method: str, budget: float, seed: int):
    """Random or grid search at ``budget`` rollouts; with loop constraints in the box
    x/÷ ``SEARCH_FACTOR`` around the start (feasible designs are about 1 in 4000 log-uniform
    draws of the full box, 1 in 10 of that one). Returns (``SearchResult``, the searched
    ``Parameterization``), or (None, None) for method "none"."""
    from tuning.baselines import grid_search, random_search

    if method == "none":
        return None, None
    if method not in ("random", "grid"):
        raise InputError(f"baseline={method!r} is not allowed; choose random, grid or none")
    param = (
        start.param.around(start.gains, SEARCH_FACTOR)
        if hasattr(start.limit, "constraints")
        else start.param
    )
    search = random_search if method == "random" else grid_search
    kw = {"seed": seed} if method == "random" else {}
    return search(
        problem.objective, param, budget, start=start.gains, limit=start.limit, **kw
    ), param


def tune_pid(problem: Problem, gains, *, lr: float, iterations: int, mode: str, source="",
             patience=DEFAULT_PATIENCE) -> dict:
    """Tuned PID from ``gains`` on the same objective, constraints, iteration budget and
    step sizes:
    {"final", "design", "constraints", "iterations", "rollouts"}, or {"error": text} when
    no feasible PID start is found."""
    from tuning.report import design_summary
    from tuning.tune_report import constraint_side, side

    try:
        start = feasible_start(problem, "pid", gains, "refuse", source)
    except InputError as e:  # reported; the LADRC run stands
        return {"error": f"pid: {e}"}
    hist, _ = tune(problem, start, lr=lr, iterations=iterations, mode=mode,
                   patience=patience)
    obj, final = problem.objective, hist.final_gains
    return {
        "final": side(obj, start.param, final),
        "design": design_summary(obj.arm, final, dt=obj.dt, options=obj.options),
        "constraints": None
        if not hasattr(start.limit, "constraints")
        else constraint_side(start.limit, final),
        "iterations": hist.iterations,
        "rollouts": float(hist.rollouts[-1]),
    }
