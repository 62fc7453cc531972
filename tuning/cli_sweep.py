"""`ladrc-jax sweep` subcommand (registered through the ladrc_jax.commands entry point).

    ladrc-jax sweep --grid wo=50:1500:64 --grid wc=5:200:64 [--scenario NAME]
                    [--eso zoh|euler|euler_delayed] [--dt S] [--out DIR] [--json]

``--grid NAME=LO:HI:N`` adds an axis of N values (log-spaced for the bandwidths ``wc*``,
``wo*`` and ``b0*``, linear otherwise; ``lin:`` / ``log:`` before LO chooses) and
``--grid NAME=V1,V2,...`` one of listed values. ``wc``, ``wo``, ``b0`` tie both joints;
``wc1`` / ``wc2`` (etc.) set one joint and leave the other at the base gains (Table 1 by
default); ``wo_wc`` sets wo = ratio x wc; ``b0_ratio`` sets b0 = ratio x the true input gain
at theta2 = 90 deg; ``payload``, ``noise``, ``u_max`` and ``dt`` are scenario / timing axes
(``tuning.sweep``). The grid is the Cartesian product in the order given (``--list`` zips
axes of equal length instead).

Written to ``--out``: ``sweep.npz`` and ``sweep.csv`` (every field at every point),
``summary.json`` (the checks below), and figures:

``summary.json`` compares the predicted stability (spectral radius >= 1) with the rollouts
on the cells not adjacent to the predicted boundary, against two observations: diverged
(joint error > pi rad) and lost (diverged, or max Cartesian error > ``LOST_ERROR_M``; some
unstable loops settle into a large bounded oscillation instead of diverging).

- ``heatmap.png``: RMS Cartesian error over the first two axes with more than one value,
  diverged cells grey, the predicted stability boundary (spectral radius 1 of the linear
  per-joint loop, dashed; of the nonlinear step Jacobian, solid) drawn on it;
- ``observer_error.png``: measured steady observer errors vs wo (log-log, both joints) at
  the middle value of the other axis, with the Theorem 1 bound and fitted slopes;
- ``tracking_error.png``: steady joint tracking error vs wc at the middle wo (or at each
  wo/wc when ``wo_wc`` is an axis) with the Theorem 2 bounds.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def register(subparsers) -> None:
    """Add the `sweep` parser to the ladrc-jax command line."""
    from ladrc_jax.cli import int_at_least, nonneg_float, positive_float
    from ladrc_jax.cli_files import add_file_options
    from ladrc_jax.loop import INTEGRATORS
    from ladrc_jax.observer import ESO_METHODS
    from ladrc_jax.scenarios import SCENARIOS

    p = subparsers.add_parser(
        "sweep", help="vectorised grid sweep: errors, theorem bounds, stability region",
        description="Sweep gains / scenario fields over a grid, check Theorems 1-2 and the"
        " predicted stability boundary; write arrays (npz, csv), summary.json and figures.")
    p.add_argument("--grid", action="append", metavar="NAME=LO:HI:N", default=None,
                   help="an axis (repeatable); default wo=50:1500:64 and wc=5:200:64")
    p.add_argument("--list", action="store_true", help="zip the axes instead of a grid")
    p.add_argument("--scenario", choices=SCENARIOS, default="nominal")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help="observer discretisation")
    p.add_argument("--integrator", choices=INTEGRATORS, default="rk4", help="plant integrator")
    p.add_argument("--dt", type=positive_float, default=None,
                   help="control period (s); default 0.001")
    add_file_options(p, gains=True)
    p.add_argument("--armature", type=nonneg_float, nargs=2, metavar=("J1", "J2"),
                   help="reflected actuator inertia (kg m^2); 0 0 is the bare arm")
    p.add_argument("--segment-time", type=positive_float, default=None,
                   help="octagon edge duration (s), no final hold; default: the full 9.5 s"
                   " plan (1 s edges)")
    p.add_argument("--steady-start", type=nonneg_float, default=0.5,
                   help="start of the steady-state window T1 (s)")
    p.add_argument("--chunk", type=int_at_least(1), default=512, help="points per compiled batch")
    p.add_argument("--jacobian-samples", type=int_at_least(0), default=4,
                   help="reference samples for the nonlinear-loop Jacobian (0: skip)")
    p.add_argument("--float64", action="store_true",
                   help="compute in float64 (recommended for the theorem checks: float32"
                   " round-off of q, ~2e-7 rad, acts like measurement noise on the observer)")
    p.add_argument("--out", type=Path, default=Path("sweep_out"), help="output directory")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-figures", action="store_true", help="write arrays only")
    p.set_defaults(func=run)


def run(args) -> int:
    from ladrc_jax.cli import UsageError, load_gains_file
    from ladrc_jax.cli_files import arm_from_args, reference_from_args, start_gains

    if args.float64:
        import jax

        jax.config.update("jax_enable_x64", True)
    import ladrc_jax as lj
    from ladrc_jax.io import json_safe, prepare_output_dir, write_json
    from tuning import sweep as sw
    from tuning.sweep_plots import write_figures

    specs = args.grid or ["wo=50:1500:64", "wc=5:200:64"]
    try:
        axes = [sw.parse_axis(s) for s in specs]
    except lj.InputError as exc:
        raise UsageError(f"argument --grid: {exc}") from None
    names = [a.name for a in axes]
    if "dt" in names and args.dt is not None:
        raise UsageError("argument --dt: not allowed together with --grid dt=...")
    dt = 1e-3 if args.dt is None else args.dt
    arm = arm_from_args(args)
    plan = lj.OctagonPlan() if args.segment_time is None else lj.OctagonPlan(
        segment_time=args.segment_time, hold_time=0.0)
    if args.plan is not None and args.segment_time is not None:
        raise UsageError("argument --segment-time: not allowed together with --plan")
    reference = None if args.plan is None else (
        lambda dt_v: reference_from_args(args, arm, dt_v))
    gains = start_gains(args.gains)[0]
    if isinstance(args.gains, Path) and not isinstance(load_gains_file(args.gains),
                                                       lj.LADRCGains):
        raise UsageError(f"argument --gains: {args.gains} holds PID gains; sweep takes LADRC"
                         " gains")
    prepare_output_dir(args.out)
    t0 = time.perf_counter()
    result = sw.sweep(axes, mode="list" if args.list else "grid", arm=arm, gains=gains,
                      scenario=args.scenario, plan=plan, reference=reference, dt=dt, eso=args.eso,
                      integrator=args.integrator, steady_start=args.steady_start,
                      chunk_size=args.chunk, jacobian_samples=args.jacobian_samples)
    wall = time.perf_counter() - t0
    result.attrs["wall_time_s"] = wall
    result.attrs["grid"] = specs
    out = args.out
    sw.save_npz(result, out / "sweep.npz")
    sw.save_csv(result, out / "sweep.csv")
    summary = sw.summarise(result)
    summary["wall_time_s"] = wall
    figures = [] if args.no_figures or args.list else write_figures(result, out)
    summary["files"] = ["sweep.npz", "sweep.csv", "summary.json"] + figures
    write_json(out / "summary.json", summary)
    if args.json:
        print(json.dumps(json_safe(summary), allow_nan=False))
    else:
        print(_text(summary, out))
    return 0


def _text(s: dict, out: Path) -> str:
    from tuning import sweep as sw

    lines = [f"sweep over {' x '.join(s['dims'])} = {s['shape']} points"
             f" in {s['wall_time_s']:.1f} s; diverged {100 * s['diverged_fraction']:.1f} %"]
    t1 = s["theorem1"]
    lines.append(f"Theorem 1: all six observer errors below sigma_i at "
                 f"{100 * t1['all_below_fraction']:.1f} % of {t1['n_points']} regime points;"
                 f" max err/sigma (joint x i) = {np.round(t1['max_ratio'], 3).tolist()}")
    t2 = s["theorem2"]
    lines.append(f"Theorem 2 (restarted at steady_start): |e1|, |e2| below the bound at "
                 f"{100 * t2['all_below_fraction']:.1f} % of {t2['n_points']} regime points;"
                 f" max err/bound (joint x i) = {np.round(t2['max_ratio'], 3).tolist()}")
    for name, m in s["monotonicity"].items():
        lines.append(f"monotone in {name}: RMS error {100 * m['rms_error_monotone_fraction']:.1f}"
                     f" % (failures {m['rms_error_failures']}), observer z3 error"
                     f" {100 * m['observer_z3_monotone_fraction']:.1f} %"
                     f" (failures {m['observer_z3_failures']})")
    if "observer_slopes" in s:
        o = s["observer_slopes"]
        lines.append(f"log-log slopes of observer errors vs wo (joint x i) at {o['at']}, "
                     f"wo in {np.round(o['fit_range'], 1).tolist()}:"
                     f" {np.round(o['slopes'], 2).tolist()}")
    st = s["stability"]
    msg = (f"predicted unstable {100 * st['predicted_unstable_fraction']:.1f} %, diverged"
           f" {100 * s['diverged_fraction']:.1f} %, lost (diverged or error > "
           f"{1e3 * sw.LOST_ERROR_M:.0f} mm) {100 * st['lost_fraction']:.1f} %")
    for name in ("linear", "jacobian"):
        if f"{name}_vs_diverged_nonadjacent" in st:
            msg += (f"\n  boundary agreement, {name} prediction, on {st[f'{name}_n_nonadjacent']}"
                    f" cells not adjacent to it: vs diverged"
                    f" {100 * st[f'{name}_vs_diverged_nonadjacent']:.1f} %, vs lost"
                    f" {100 * st[f'{name}_vs_lost_nonadjacent']:.1f} %")
    lines.append(msg)
    lines.append(f"wrote {', '.join(s['files'])} in {out}/")
    return "\n".join(lines)
