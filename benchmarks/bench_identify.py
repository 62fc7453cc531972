"""Benchmark of identification from a log (`ladrc_jax.identify`, `ladrc-jax identify`).

    python benchmarks/bench_identify.py [--seconds 60] [--seeds 1] [--adam-steps 300]
        [--tune [--tune-iterations 20] [--tune-args "..."]]

A non-default arm (masses, armature, viscous and Coulomb friction, torque offset) follows
the default ``ladrc-jax excite`` plan under Table 1 PID at 1 kHz; the log has sensor noise
sigma = 1e-4 rad and actuator torque noise sigma = 0.02 N m. Prints, per seed:

1. wall time of the whole CLI pipeline's fit (``identify``: read nothing, least squares)
   cold (with compilation) and warm, target <= 30 s for a 60 s log on 2 cores;
2. the least-squares errors (base and friction, % of the true value) and condition number;
3. the refinement on the replay error: Levenberg-Marquardt (scipy ``least_squares``, JAX
   Jacobian) against optax Adam on the same mean squared replay error, their wall times,
   final replay RMS and parameter errors;
4. with ``--tune`` (seed 0), the user's path from the log to tuned gains
   (``tune_on_identified``): the log as CSV, ``ladrc-jax identify``, ``ladrc-jax tune --arm
   DIR/arm.toml`` (``--baseline none``, loop constraints on, ``--tune-args`` appended), its
   ``gains.toml``; then the start and the tuned gains on a held-out circle (not the
   excitation, not the tuning octagon) on the identified and on the true arm: the tracking
   RMS of each and their ratio, target |RMS_identified / RMS_true - 1| <= 5 %.

float64. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

# held-out trajectory of the tuning check: a 0.1 m circle below the shoulder, one 4 s turn
HELDOUT_CIRCLE = dict(center=(0.0, -0.3), radius=0.1, period=4.0, approach_time=1.0, hold_time=0.5)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="log length (s)")
    p.add_argument("--seeds", type=int, default=1, help="noise seeds")
    p.add_argument("--adam-steps", type=int, default=300, help="optax Adam iterations")
    p.add_argument(
        "--tune",
        action="store_true",
        help="also tune on the identified arm and compare on the true arm",
    )
    p.add_argument("--tune-iterations", type=int, default=20, help="tune iterations")
    p.add_argument("--tune-args", default="", help="more ladrc-jax tune options (one string)")
    args = p.parse_args()

    import jax
    import jax.numpy as jnp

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

        if args.adam_steps > 0:
            pi_adam, rms_adam, t_adam = _adam(idf, res.pi, log, f, args.adam_steps, jnp)
            b, fr, _ = errors(pi_adam)
            print(
                f"  refine, optax Adam ({args.adam_steps} steps, relative parameters, lr"
                f" 1e-3): {t_adam:.2f} s, replay RMS {1e3 * rms_adam:.4f} mrad; max error"
                f" base {b:.2f} %, friction {fr:.2f} %"
            )
        if args.tune and seed == 0:
            with tempfile.TemporaryDirectory() as work:
                t0 = time.perf_counter()
                chk = tune_on_identified(
                    log,
                    idf.identified_arm(pi_true, lj.ArmParams()),
                    work,
                    args.tune_iterations,
                    shlex.split(args.tune_args),
                )
            print(f"\n  tune on the identified arm ({time.perf_counter() - t0:.1f} s):")
            print("\n".join("    " + line for line in chk.lines()))


class TuneCheck(NamedTuple):
    """Result of ``tune_on_identified``.

    Attributes
    ----------
    start, tuned : the tune's start (Table 1 after the feasibility restoration of the loop
        constraints) and final gains.
    objective : (start, final) tuning objective on the identified arm.
    rms_identified, rms_true : {"start": m, "tuned": m} tracking RMS on the held-out circle.
    """

    start: object
    tuned: object
    objective: tuple
    rms_identified: dict
    rms_true: dict

    def moved(self) -> float:
        """Largest |log(tuned / start)| over the gains wc, wo, b0 (0.1 = about 10 %)."""
        logs = [
            np.log(np.divide(getattr(self.tuned, k), getattr(self.start, k)))
            for k in ("wc", "wo", "b0")
        ]
        return float(np.max(np.abs(logs)))

    def ratio(self, which: str = "tuned") -> float:
        """RMS on the identified arm / RMS on the true arm."""
        return self.rms_identified[which] / self.rms_true[which]

    def lines(self) -> list:
        def gains(g):
            return ", ".join(f"{k} ({g[k][0]:.4g}, {g[k][1]:.4g})" for k in ("wc", "wo", "b0"))

        out = [
            f"objective on the identified arm {self.objective[0]:.4g} ->"
            f" {self.objective[1]:.4g}; gains moved by up to"
            f" {100 * (math.exp(self.moved()) - 1):.1f} %",
            f"start gains {gains(self.start._asdict())}",
            f"tuned gains {gains(self.tuned._asdict())}",
        ]
        for which in ("start", "tuned"):
            out.append(
                f"held-out circle, {which} gains: RMS {1e3 * self.rms_identified[which]:.5f} mm"
                f" on the identified arm, {1e3 * self.rms_true[which]:.5f} mm on the true arm;"
                f" ratio - 1 = {100 * (self.ratio(which) - 1):+.3f} % (target within 5 %)"
            )
        return out


def tune_on_identified(
    log, true_arm, work, iterations: int = 20, tune_args=(), dt: float = 1e-3
) -> TuneCheck:
    """From a log to tuned gains as a user gets them, and the gains on the true arm.

    ``log`` is written to ``work/log.csv``; ``ladrc-jax identify`` writes ``work/identify``,
    ``ladrc-jax tune --arm work/identify/arm.toml --iterations N --baseline none
    [tune_args]`` writes ``work/tune`` and its ``gains.toml``. The start and the tuned gains
    are then rolled out (RK4, nominal scenario) along ``HELDOUT_CIRCLE`` on the identified arm
    (read back from arm.toml) and on ``true_arm``.
    """
    import ladrc_jax as lj
    from ladrc_jax.cli import main
    from ladrc_jax.files import load_arm, load_gains
    from ladrc_jax.logs import write_log

    work = Path(work)
    write_log(work / "log.csv", log)
    arm_file = work / "identify" / "arm.toml"
    for argv in (
        ["identify", str(work / "log.csv"), "--out", str(arm_file.parent)],
        [
            "tune",
            "--arm",
            str(arm_file),
            "--iterations",
            str(iterations),
            "--baseline",
            "none",
            *tune_args,
            "--out",
            str(work / "tune"),
        ],
    ):
        if main(argv) != 0:
            raise RuntimeError(f"ladrc-jax {' '.join(argv)} failed")
    report = json.loads((work / "tune" / "report.json").read_text())
    ident = load_arm(arm_file)
    start = lj.LADRCGains(**report["initial"]["gains"])
    tuned = load_gains(work / "tune" / "gains.toml")
    ref = lj.circle_reference(true_arm, dt, lj.CirclePlan(**HELDOUT_CIRCLE))

    def rms(arm):
        return {
            k: lj.tracking_metrics(lj.simulate(arm, g, ref, dt=dt))["rms_error_m"]
            for k, g in (("start", start), ("tuned", tuned))
        }

    objective = (report["initial"]["objective"], report["final"]["objective"])
    return TuneCheck(start, tuned, objective, rms(ident), rms(true_arm))


def _adam(idf, pi0, log, f, steps, jnp):
    """optax Adam on the mean squared windowed replay error, parameters relative to pi0."""
    import jax
    import optax

    wins = idf.windows(log, f, 0.2, 10.0)
    arrays = tuple(jnp.asarray(a) for a in (wins.q0, wins.qd0, wins.tau, wins.y))
    scale = jnp.asarray(np.where(np.abs(pi0) > 1e-9, np.abs(pi0), 1e-3))

    def loss(x):
        err = idf.replay_errors(
            jnp.asarray(pi0) + scale * x, *arrays, friction_vel=0.01, dt=float(log.dt)
        )
        return jnp.mean(err**2)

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
