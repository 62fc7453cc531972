"""Benchmark of identification from a log (`ladrc_jax.identify`, `ladrc-jax identify`).

    python benchmarks/bench_identify.py [--seconds 60] [--seeds 1] [--adam-steps 300]

A non-default arm (masses, armature, viscous and Coulomb friction, torque offset) follows
the default ``ladrc-jax excite`` plan under Table 1 PID at 1 kHz; the log has sensor noise
sigma = 1e-4 rad and actuator torque noise sigma = 0.02 N m. Prints, per seed:

1. wall time of the whole CLI pipeline's fit (``identify``: read nothing, least squares)
   cold (with compilation) and warm, target <= 30 s for a 60 s log on 2 cores;
2. the least-squares errors (base and friction, % of the true value) and condition number;
3. the refinement on the replay error: Levenberg-Marquardt (scipy ``least_squares``, JAX
   Jacobian) against optax Adam on the same mean squared replay error, their wall times,
   final replay RMS and parameter errors.

float64. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="log length (s)")
    p.add_argument("--seeds", type=int, default=1, help="noise seeds")
    p.add_argument("--adam-steps", type=int, default=300, help="optax Adam iterations")
    args = p.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    import ladrc_jax as lj
    from ladrc_jax import identify as idf
    from ladrc_jax.excitation import fourier_reference, optimize_excitation
    from ladrc_jax.logs import TrueArm, simulated_log
    from ladrc_jax.regressor import PARAM_NAMES, true_parameters

    jax.config.update("jax_enable_x64", True)
    print(f"jax {jax.__version__}, {jax.devices()[0].platform}, cpus {os.cpu_count()}")

    rod = lj.ArmParams(m1=1.1, m2=0.22, armature=(0.012, 0.011))
    pi_true = true_parameters(rod, (0.04, 0.02), (0.10, 0.04), (0.05, -0.03))
    period = 5.0
    plan, kappa = optimize_excitation(period, cycles=max(1, round(args.seconds / period)))
    ref = fourier_reference(plan, dt=1e-3)
    _, pid = lj.paper_gains()
    print(
        f"excitation: {plan.cycles} x {period:g} s, plan condition number {kappa:.3g},"
        f" {ref.t.shape[0]} samples"
    )

    def errors(pi):
        e = 100 * (np.asarray(pi) - pi_true) / np.abs(pi_true)
        return np.abs(e[:6]).max(), np.abs(e[6:10]).max(), e

    for seed in range(args.seeds):
        log = simulated_log(
            TrueArm(pi_true), pid, ref, noise_std=1e-4, torque_noise=0.02, seed=seed
        )
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            res, f = idf.identify(log)
            times.append(time.perf_counter() - t0)
        b, fr, e = errors(res.pi)
        print(
            f"\nseed {seed}: least squares cold {times[0]:.2f} s, warm {times[1]:.2f} s;"
            f" condition {res.ls.condition:.3g}; max error base {b:.2f} %, friction"
            f" {fr:.2f} %; replay RMS {1e3 * res.replay_rms:.4f} mrad"
        )
        print(
            "  errors (%): "
            + ", ".join(f"{n} {v:+.2f}" for n, v in zip(PARAM_NAMES, e, strict=True))
        )

        t0 = time.perf_counter()
        pi_lm, _, rms0, rms_lm = idf.refine(res.pi, log, f)
        t_lm = time.perf_counter() - t0
        b, fr, _ = errors(pi_lm)
        print(
            f"  refine, Levenberg-Marquardt: {t_lm:.2f} s, replay RMS {1e3 * rms0:.4f} ->"
            f" {1e3 * rms_lm:.4f} mrad; max error base {b:.2f} %, friction {fr:.2f} %"
        )

        pi_adam, rms_adam, t_adam = _adam(idf, res.pi, log, f, args.adam_steps, jnp)
        b, fr, _ = errors(pi_adam)
        print(
            f"  refine, optax Adam ({args.adam_steps} steps, relative parameters, lr 1e-3):"
            f" {t_adam:.2f} s, replay RMS {1e3 * rms_adam:.4f} mrad; max error base"
            f" {b:.2f} %, friction {fr:.2f} %"
        )


def _adam(idf, pi0, log, f, steps, jnp):
    """optax Adam on the mean squared windowed replay error, parameters relative to pi0."""
    import jax
    import numpy as np
    import optax

    wins = idf.windows(log, f, 0.2, 10.0)
    q0, qd0, tau = (jnp.asarray(a) for a in (wins.q0, wins.qd0, wins.tau))
    y = jnp.asarray(wins.y)
    scale = jnp.asarray(np.where(np.abs(pi0) > 1e-9, np.abs(pi0), 1e-3))

    def loss(x):
        q = idf.replay_windows(
            jnp.asarray(pi0) + scale * x, q0, qd0, tau, friction_vel=0.01, dt=float(log.dt)
        )
        return jnp.mean((q - y) ** 2)

    opt = optax.adam(1e-3)
    grad = jax.jit(jax.value_and_grad(loss))
    x = jnp.zeros_like(scale)
    state = opt.init(x)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, g = grad(x)
        upd, state = opt.update(g, state)
        x = optax.apply_updates(x, upd)
    value = float(loss(x))
    return np.asarray(pi0 + scale * x), float(np.sqrt(value)), time.perf_counter() - t0


if __name__ == "__main__":
    main()
