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

DEFAULT_GRID = ("wo=50:1500:64", "wc=5:200:64")
QUICK_POINTS = 3  # LADRC_JAX_QUICK: values per axis


def register(subparsers) -> None:
    """Add the `sweep` parser to the ladrc-jax command line."""
    from ladrc_jax.cli import (
        ESO_HELP,
        choices_epilog,
        int_at_least,
        nonneg_float,
        out_options,
        positive_float,
        scenario_epilog,
    )
    from ladrc_jax.cli_files import add_file_options
    from ladrc_jax.loop import INTEGRATORS
    from ladrc_jax.observer import ESO_METHODS
    from ladrc_jax.scenarios import SCENARIOS
    from tuning.axis_labels import axis_help
    from tuning.sweep import AXES

    p = subparsers.add_parser(
        "sweep", help="vectorised grid sweep: errors, theorem bounds, stability region",
        description="Sweep gains / scenario fields over a grid, check Theorems 1-2 and the"
        " predicted stability boundary; write arrays (npz, csv), summary.json and figures"
        " (docs/outputs.md). A check outside a theorem's assumptions (b0 != b, noise, a torque"
        " limit, pulses, an Euler observer, wo T > 0.6, float32) is printed as such.",
        epilog=choices_epilog("grid axes (--grid NAME=LO:HI:N, log-spaced for wc, wo, b0 and"
                              " their per-joint forms, linear otherwise; or NAME=V1,V2,...)",
                              {a: axis_help(a) for a in AXES}) + "\n\n" + scenario_epilog())
    p.add_argument("--grid", action="append", metavar="NAME=LO:HI:N", default=None,
                   help="an axis (repeatable; names listed below; lin: or log: before LO"
                   f" chooses the spacing) (default: {' and '.join(DEFAULT_GRID)})")
    p.add_argument("--list", action="store_true", help="zip the axes instead of a grid")
    p.add_argument("--scenario", choices=SCENARIOS, default="nominal", metavar="NAME",
                   help="base scenario, one of: " + ", ".join(SCENARIOS) + " (listed below)")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help=ESO_HELP)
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
    out_options(p, "sweep_out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-figures", action="store_true", help="write arrays only")
    p.set_defaults(func=run, quick=quick)


def _quick_axis(spec: str) -> str:
    """An axis spec cut to at most ``QUICK_POINTS`` values (left as is if malformed)."""
    name, _, rhs = spec.partition("=")
    if "," in rhs:
        return f"{name}={','.join(rhs.split(',')[:QUICK_POINTS])}"
    head, _, n = rhs.rpartition(":")
    return f"{name}={head}:{min(int(n), QUICK_POINTS)}" if head and n.isdigit() else spec


def quick(args) -> None:
    """LADRC_JAX_QUICK: at most 3 values per axis, a 2.7 s octagon, 2 Jacobian samples."""
    args.grid = [_quick_axis(s) for s in (args.grid or DEFAULT_GRID)]
    args.segment_time = args.segment_time or 0.3
    args.jacobian_samples = min(args.jacobian_samples, 2)


def run(args) -> int:
    from ladrc_jax.cli import UsageError, load_gains_file, prepare_out
    from ladrc_jax.cli_files import arm_from_args, reference_from_args, start_gains

    if args.float64:
        import jax

        jax.config.update("jax_enable_x64", True)
    import ladrc_jax as lj
    from ladrc_jax.io import json_safe, write_json
    from tuning import sweep as sw
    from tuning.sweep_plots import write_figures

    specs = args.grid or list(DEFAULT_GRID)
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
    out = prepare_out(args.out, args.force)
    t0 = time.perf_counter()
    result = sw.sweep(axes, mode="list" if args.list else "grid", arm=arm, gains=gains,
                      scenario=args.scenario, plan=plan, reference=reference, dt=dt, eso=args.eso,
                      integrator=args.integrator, steady_start=args.steady_start,
                      chunk_size=args.chunk, jacobian_samples=args.jacobian_samples)
    wall = time.perf_counter() - t0
    result.attrs["wall_time_s"] = wall
    result.attrs["grid"] = specs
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


def _values(a, spec: str) -> str:
    """A nested list of numbers as text, ``—`` where there is none (null, NaN)."""
    from ladrc_jax.io import text_value

    if isinstance(a, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_values(v, spec) for v in a) + "]"
    return text_value(None if a is None else float(a), spec)


def outside_lines(reasons: list) -> list:
    """Text lines saying that the sweep lies outside the theorems' assumptions, and how."""
    if not reasons:
        return []
    return (["outside the assumptions of Theorems 1-2 (continuous time, b0 = b, y = q, no"
             " torque limit, bounded df/dt); their checks below count only the points inside:"]
            + [f"  - {r}" for r in reasons])


def _text(s: dict, out: Path) -> str:
    from tuning import sweep as sw

    lines = [f"sweep over {' x '.join(s['dims'])} = {s['shape']} points"
             f" in {s['wall_time_s']:.1f} s; diverged {100 * s['diverged_fraction']:.1f} %"]
    lines += outside_lines(s["outside_assumptions"])
    for key, name, what, ratio in (
            ("theorem1", "Theorem 1", "all six observer errors below sigma_i", "err/sigma"),
            ("theorem2", "Theorem 2 (restarted at steady_start)", "|e1|, |e2| below the bound",
             "err/bound")):
        t = s[key]
        if not t["n_points"]:
            lines.append(f"{name}: not checked, no point of the sweep lies in its regime")
            continue
        lines.append(f"{name}: {what} at {100 * t['all_below_fraction']:.1f} % of"
                     f" {t['n_points']} regime points; max {ratio} (joint x i) ="
                     f" {_values(t['max_ratio'], '.3g')}")
    for name, m in s["monotonicity"].items():
        lines.append(f"monotone in {name}: RMS error {100 * m['rms_error_monotone_fraction']:.1f}"
                     f" % (failures {json.dumps(m['rms_error_failures'])}), observer z3 error"
                     f" {100 * m['observer_z3_monotone_fraction']:.1f} %"
                     f" (failures {json.dumps(m['observer_z3_failures'])})")
    if "observer_slopes" in s:
        o = s["observer_slopes"]
        lines.append(f"log-log slopes of observer errors vs wo (joint x i) at {o['at']}, "
                     f"wo in {_values(o['fit_range'], '.1f')}: {_values(o['slopes'], '.2f')}")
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
