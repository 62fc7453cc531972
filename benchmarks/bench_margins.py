"""Benchmark of the loop-margin analysis (`ladrc_jax.margins`, `ladrc-jax analyze`).

    python benchmarks/bench_margins.py [--designs 10000] [--chunk 2500] [--repeats 3]

1. ``analyze`` over the default envelope (16 theta2 along the octagon x 3 payloads, both
   joints: 96 loops), Table 1 LADRC: the jitted ``envelope_margins`` call plus
   ``worst_case``, compile time and warm wall time (target < 2 s); and the whole report of
   ``ladrc_jax.analysis.analyze`` (envelope, worst, coupled checks at the worst points, no
   figures), warm;
2. the margins of DESIGNS random LADRC designs (log-uniform wc, wo, b0 per joint, b around
   b0), both joints, vmapped in chunks of CHUNK designs: compile time and warm wall time
   (target < 5 s).

float64 throughout (what the analysis runs in). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time


def _peak_rss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2**20


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--designs", type=int, default=10_000)
    p.add_argument("--chunk", type=int, default=2500, help="designs per vmapped call")
    p.add_argument("--repeats", type=int, default=3, help="warm repetitions (best is printed)")
    args = p.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    import ladrc_jax as lj  # before anything runs JAX: it sets the XLA options
    from ladrc_jax import analysis
    from ladrc_jax import margins as mg

    jax.config.update("jax_enable_x64", True)

    print(f"jax {jax.__version__}, devices {len(jax.devices())} ({jax.devices()[0].platform}),"
          f" dtype {jnp.result_type(float)}, cpus {os.cpu_count()}")

    # 1. the analysis over the default envelope
    arm = lj.ArmParams()
    lad, _ = lj.paper_gains("simulation")
    t0 = time.perf_counter()
    ref = lj.octagon_reference(arm)
    env = mg.envelope(arm, ref)
    t_env = time.perf_counter() - t0
    fn = analysis.envelope_margins_fn("zoh")

    def run_envelope():
        m = jax.block_until_ready(fn(lad, env, 1e-3))
        return mg.worst_case(m)

    t0 = time.perf_counter()
    w = run_envelope()
    t_cold = time.perf_counter() - t0
    warm, _ = _best(run_envelope, args.repeats)
    t_compile = t_cold - warm
    n_loops = env.b.size
    print(f"analyze, default envelope ({env.theta2.size} theta2 x {env.payload.size} payloads"
          f" x 2 joints = {n_loops} loops), eso zoh, 512-point grid:")
    print(f"  envelope (octagon reference + b) {t_env:.2f} s; first envelope_margins call"
          f" {t_cold:.2f} s, of which compilation ~{t_compile:.2f} s (first minus warm)")
    print(f"  warm envelope_margins + worst_case: {warm * 1e3:.0f} ms"
          f" ({warm / n_loops * 1e6:.0f} us per loop; target < 2 s)")
    print(f"  worst PM {np.round(w['phase_margin_deg'], 2).tolist()} deg,"
          f" Ms {np.round(w['ms'], 3).tolist()}")
    analysis.analyze(arm, lad, 1e-3, reference=ref)  # compiles the coupled check
    full, _ = _best(lambda: analysis.analyze(arm, lad, 1e-3, reference=ref), args.repeats)
    report = analysis.analyze(arm, lad, 1e-3, reference=ref)
    print(f"  warm analysis.analyze (points, worst, {len(report['coupled'])} coupled loops,"
          f" no figures, reference given): {full:.2f} s")

    # 2. random designs, both joints, vmapped
    n, chunk = args.designs, min(args.chunk, args.designs)
    rng = np.random.default_rng(0)
    wo = 10 ** rng.uniform(np.log10(50.0), np.log10(1500.0), (n, 2))
    wc = wo * 10 ** rng.uniform(-1.5, -0.3, (n, 2))
    b0 = 10 ** rng.uniform(0.5, 2.5, (n, 2))
    b = b0 * 10 ** rng.uniform(-0.5, 0.5, (n, 2))

    @jax.jit
    @jax.vmap
    def both(wc, wo, b0, b):
        g = lj.LADRCGains(wc, wo, b0)
        ms = [mg.joint_margins(g, j, b[j], 1e-3, "zoh") for j in range(2)]
        return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *ms)

    def run_designs():
        outs = []
        for s in range(0, n, chunk):
            sl = slice(s, s + chunk)
            args_ = [x[sl] for x in (wc, wo, b0, b)]
            if args_[0].shape[0] < chunk:  # pad the last chunk to the compiled shape
                args_ = [np.concatenate([x, np.repeat(x[-1:], chunk - x.shape[0], 0)])
                         for x in args_]
            outs.append(jax.block_until_ready(both(*args_)))
        return outs

    t0 = time.perf_counter()
    outs = run_designs()
    t_cold = time.perf_counter() - t0
    warm, times = _best(run_designs, args.repeats)
    t_compile = t_cold - warm
    stable = np.concatenate([np.asarray(o.stable) for o in outs])[:n]
    print(f"{n} random LADRC designs x 2 joints = {2 * n} loops, vmapped in chunks of {chunk},"
          f" eso zoh, float64:")
    print(f"  first run {t_cold:.2f} s, of which compilation ~{t_compile:.2f} s"
          " (first minus warm)")
    print(f"  warm {warm:.2f} s ({2 * n / warm:.0f} loops/s; target < 5 s); runs"
          f" {[round(t, 2) for t in times]} s; stable {stable.mean():.3f}")
    print(f"peak RSS of the process {_peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
