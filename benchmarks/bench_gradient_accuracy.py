"""Accuracy and cost of the tuner's gradient modes in float32, against float64.

    python benchmarks/bench_gradient_accuracy.py      # about 2 minutes on 2 cores

The default tuning objective (5 scenarios, loop constraints) and its gradient in the
optimiser's coordinates, by forward mode (``jax.jacfwd``) and reverse mode (checkpointed
steps), at two points: the tuner's feasible start (Table 1 moved into the feasible set, far
from the optimum) and the default run's tuned gains (near it, where the gradient is small).
Each precision runs in its own process (``jax_enable_x64`` is process-wide); the float64
forward-mode gradient is the reference. Prints, per point and mode, the error's norm
relative to the reference's norm, and the float32 seconds of one value and gradient.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

TUNED = {"wc": [20.11, 30.10], "wo": [323.4, 489.0], "b0": [13.82, 35.41]}
MODES = ("forward", "reverse")


def child(x64: bool) -> dict:
    """{point: {mode: gradient list}, "seconds": {mode: s}} in one precision."""
    import jax

    jax.config.update("jax_enable_x64", x64)
    import jax.numpy as jnp

    import ladrc_jax as lj
    import tuning
    from tuning.fit import _compile_eval, batch_tree

    lad, _ = lj.paper_gains("simulation")
    objective = tuning.make_objective(constraints=tuning.Constraints())
    start = tuning.fit(objective, lad, steps=0, mode="forward").final_gains
    tuned = lad._replace(**{k: jnp.asarray(v) for k, v in TUNED.items()})
    param = tuning.parameterization(lad)
    w = batch_tree(objective.weights, 1, jnp.result_type(float))
    out = {"seconds": {}}
    for name, gains in (("feasible start", start), ("tuned", tuned)):
        theta = jnp.asarray(param.from_gains(gains))[None]
        out[name] = {}
        for mode in MODES:
            fn = _compile_eval(objective, param, mode, None)
            _, g, _ = jax.block_until_ready(fn(theta, w))
            t0 = time.perf_counter()
            jax.block_until_ready(fn(theta, w))
            out["seconds"][mode] = min(out["seconds"].get(mode, np.inf),
                                       time.perf_counter() - t0)
            out[name][mode] = np.asarray(g[0], float).tolist()
    return out


def run(x64: bool) -> dict:
    code = f"import json, sys; sys.path.insert(0, {str(sys.path[0])!r}); " \
           f"from bench_gradient_accuracy import child; print(json.dumps(child({x64})))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    f32, f64 = run(False), run(True)
    print(f"{'point':<16}{'mode':<9}{'|g32 - g64| / |g64|':>21}{'|g64|':>10}   float32 gradient")
    for point in ("feasible start", "tuned"):
        ref = np.asarray(f64[point]["forward"])
        for mode in MODES:
            g = np.asarray(f32[point][mode])
            err = np.linalg.norm(g - ref) / np.linalg.norm(ref)
            print(f"{point:<16}{mode:<9}{err:>21.4f}{np.linalg.norm(ref):>10.3g}   "
                  f"{np.array2string(g, precision=2, max_line_width=200)}")
        rev = np.linalg.norm(np.asarray(f64[point]["reverse"]) - ref) / np.linalg.norm(ref)
        print(f"{'':<16}float64 reverse vs forward: {rev:.1e}")
    s = f32["seconds"]
    print(f"float32 value and gradient, one start: forward {s['forward'] * 1e3:.1f} ms, reverse"
          f" {s['reverse'] * 1e3:.1f} ms (forward / reverse {s['forward'] / s['reverse']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
