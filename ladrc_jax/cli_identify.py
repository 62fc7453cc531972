"""``ladrc-jax identify LOG.csv --out DIR`` and ``ladrc-jax excite --out plan.toml``.

identify writes into DIR: arm.toml (load with ``ladrc_jax.files.load_arm``), summary.json
(parameters, standard errors, condition number, residuals, b(theta2) range),
residuals.csv (measured and replayed angles, windowed) and identify.png. Errors in the log
(missing column, non-monotone time, NaN rows, too short, rank-deficient regressor) exit 2
with one line naming the problem.
"""

from __future__ import annotations

import time
from pathlib import Path

from ladrc_jax.cli_args import UsageError, out_options, positive_float, prepare_out
from ladrc_jax.errors import InputError


def register(sub) -> None:
    """Add the ``identify`` and ``excite`` subcommands."""
    p = sub.add_parser(
        "identify",
        help="fit the arm's parameters to a logged experiment",
        description="Least squares on the inverse-dynamics regressor with zero-phase filtered"
        " derivatives (optionally refined on the simulation error of short replay windows,"
        " --refine). The log is a CSV"
        " with columns t, q1, q2, tau1, tau2 (s, rad, N m; optional qd1, qd2 in rad/s).",
    )
    p.add_argument("log", type=Path, help="CSV log")
    out_options(p, "identify_out")
    p.add_argument(
        "--lengths",
        type=positive_float,
        nargs=2,
        metavar=("L1", "L2"),
        default=(0.3, 0.2),
        help="link lengths (m), for the kinematics",
    )
    p.add_argument(
        "--friction-vel",
        type=positive_float,
        default=0.01,
        help="Coulomb velocity scale v of tanh(qd / v) (rad/s)",
    )
    p.add_argument("--cutoff", type=positive_float, default=10.0, help="low-pass cutoff (Hz)")
    p.add_argument("--window", type=positive_float, default=0.2, help="replay window (s)")
    p.add_argument(
        "--refine",
        action="store_true",
        help="refine on the replay error (lower replay RMS; see docs/identification.md)",
    )
    p.set_defaults(func=run_identify)

    q = sub.add_parser(
        "excite",
        help="write a Fourier excitation plan for identification",
        description="A finite Fourier series per joint, starting at rest, inside the joint,"
        " velocity and acceleration limits, optimised for the condition number of the"
        " column-normalised regressor; written as a plan file (kind = fourier).",
    )
    q.add_argument("--out", type=Path, default=Path("excite.toml"), metavar="FILE",
                   help="plan file to write; an existing one is refused without --force")
    q.add_argument("--force", action="store_true", help="replace an existing --out file")
    q.add_argument("--period", type=positive_float, default=5.0, help="period (s)")
    q.add_argument("--cycles", type=int, default=12, help="periods played")
    q.add_argument("--harmonics", type=int, default=5, help="harmonics per joint")
    two = dict(nargs=2, metavar=("J1", "J2"))
    q.add_argument("--q-min", type=float, default=(-1.6, -2.6), help="joint minima (rad)", **two)
    q.add_argument("--q-max", type=float, default=(1.6, 2.6), help="joint maxima (rad)", **two)
    q.add_argument(
        "--qd-max", type=positive_float, default=(3.0, 3.0), help="speed limits (rad/s)", **two
    )
    q.add_argument(
        "--qdd-max",
        type=positive_float,
        default=(20.0, 20.0),
        help="acceleration limits (rad/s^2)",
        **two,
    )
    q.add_argument(
        "--friction-vel", type=positive_float, default=0.01, help="Coulomb velocity scale (rad/s)"
    )
    q.add_argument("--seed", type=int, default=0, help="random starts' seed")
    q.add_argument("--restarts", type=int, default=3, help="random starts of the optimiser")
    q.set_defaults(func=run_excite, quick=_quick_excite)


def _quick_excite(args) -> None:
    """LADRC_JAX_QUICK: 2 periods, one start of the optimiser."""
    args.cycles = min(args.cycles, 2)
    args.restarts = 1


def run_excite(args) -> int:
    from ladrc_jax import excitation as ex
    from ladrc_jax.files import save_plan

    if args.cycles < 1:
        raise InputError(f"--cycles={args.cycles} is out of range; allowed integers >= 1")
    if args.out.is_dir() or (args.out.exists() and not args.force):
        what = "is a directory" if args.out.is_dir() else "exists; pass --force to replace it"
        raise UsageError(f"argument --out: {args.out} {what}")
    limits = ex.Limits(
        tuple(args.q_min), tuple(args.q_max), tuple(args.qd_max), tuple(args.qdd_max)
    )
    plan, kappa = ex.optimize_excitation(
        args.period,
        args.harmonics,
        args.cycles,
        limits=limits,
        friction_vel=args.friction_vel,
        seed=args.seed,
        restarts=max(1, args.restarts),
    )
    lo, hi, v, a = ex.plan_extremes(plan)
    save_plan(
        args.out,
        "fourier",
        ex.plan_rows(plan),
        header=f"Fourier excitation; normalised regressor condition number {kappa:.3g}",
    )
    print(
        f"wrote {args.out}: {args.cycles} x {args.period:g} s, {args.harmonics} harmonics,"
        f" condition number {kappa:.3g}"
    )
    for j in range(2):
        print(
            f"  joint {j + 1}: q {lo[j]:.3f} .. {hi[j]:.3f} rad, |qd| <= {v[j]:.3f} rad/s,"
            f" |qdd| <= {a[j]:.3f} rad/s^2"
        )
    return 0


def run_identify(args) -> int:
    import ladrc_jax as lj
    from ladrc_jax import identify as idf
    from ladrc_jax import identify_report as report
    from ladrc_jax.files import save_arm
    from ladrc_jax.io import write_json
    from ladrc_jax.logs import read_log
    from ladrc_jax.theory import input_gain_range

    start = time.perf_counter()
    log = read_log(args.log)
    res, f = idf.identify(
        log,
        friction_vel=args.friction_vel,
        cutoff=args.cutoff,
        window=args.window,
        refine_fit=args.refine,
    )
    arm = idf.identified_arm(res.pi, lj.ArmParams(l1=args.lengths[0], l2=args.lengths[1]))
    lj.check_arm(arm)
    out = prepare_out(args.out, args.force)
    save_arm(out / "arm.toml", arm, header=f"identified from {args.log.name}")
    summary = report.summary(res, log, arm)
    summary["b_range"] = input_gain_range(arm)
    summary["wall_s"] = time.perf_counter() - start
    write_json(out / "summary.json", summary)
    report.write_residuals(out / "residuals.csv", res, log, f, args.cutoff)
    report.save_replay_figure(out / "identify.png", res, log, f, args.cutoff)
    print("\n".join(report.summary_lines(summary)))
    print(f"wrote {out}/arm.toml, summary.json, residuals.csv, identify.png")
    return 0
