"""Constrained tuning against random search with 10x its rollout budget, over seeds.

For each seed: the default constrained objective (scenario noise keys from the seed), the
gradient tuner from Table 1 (feasibility restoration, 200 iterations, forward mode, fixed
rollout cost), then a random search screened by the same constraints with 10x the tuner's
rollouts, log-uniform within x/÷ 1.5 of the tuner's feasible start (where about 1 design in 10
is feasible; in the full box about 1 in 4000 is). Prints both objectives (without the
barrier) and their ratio; the target is gradient <= 1.05 x random.

    python benchmarks/bench_constrained.py [--seeds 0 1 2] [--factor 10]
"""

from __future__ import annotations

import argparse
import json
import time

import ladrc_jax as lj  # noqa: F401  (XLA options first)
from tuning.baselines import random_search
from tuning.constraints import Constraints
from tuning.fit import default_optimizer, fit
from tuning.objective import make_objective
from tuning.parameterization import check_start, default_limit, parameterization


def one(seed: int, factor: float, iterations: int) -> dict:
    lad, _ = lj.paper_gains()
    obj = make_objective(seed=seed, constraints=Constraints())
    param = parameterization(lad)
    limit = default_limit(obj, "ladrc")
    start = check_start(param, limit, lad)
    t0 = time.perf_counter()
    h = fit(obj, start, default_optimizer(), iterations, param=param, mode="forward")
    t_fit = time.perf_counter() - t0
    grad = obj.breakdown(h.final_gains)["objective"]
    t0 = time.perf_counter()
    base = random_search(obj, param.around(start, 1.5), factor * float(h.rollouts[-1]),
                         seed=seed, start=start, limit=limit, max_draws_per_candidate=200)
    t_rs = time.perf_counter() - t0
    return {"seed": seed, "gradient": grad, "random": base.best_objective,
            "ratio": grad / base.best_objective, "gradient_rollouts": float(h.rollouts[-1]),
            "random_candidates": int(len(base.objective)), "random_discarded": base.discarded,
            "fit_s": t_fit, "random_s": t_rs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--factor", type=float, default=10.0)
    ap.add_argument("--iterations", type=int, default=200)
    args = ap.parse_args()
    rows = []
    for s in args.seeds:
        r = one(s, args.factor, args.iterations)
        rows.append(r)
        print(f"seed {s}: gradient {r['gradient']:.4g} ({r['gradient_rollouts']:.0f} rollouts,"
              f" {r['fit_s']:.0f} s), random x{args.factor:g} {r['random']:.4g}"
              f" ({r['random_candidates']} candidates, {r['random_discarded']} infeasible"
              f" draws, {r['random_s']:.0f} s): ratio {r['ratio']:.3f}", flush=True)
    print(json.dumps({"rows": rows, "max_ratio": max(r["ratio"] for r in rows)}))


if __name__ == "__main__":
    main()
