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

SLOPE_MIN_POINTS = 3
DEFAULT_GRID = ("wo=50:1500:64", "wc=5:200:64")
QUICK_POINTS = 3  # LADRC_JAX_QUICK: values per axis
# a rollout "lost the reference" when it diverged (joint error > pi) or its Cartesian error
# exceeded half the octagon's circumradius; stable rollouts stay below ~10 mm
LOST_ERROR_M = 0.05


def register(subparsers) -> None:
    """Add the `sweep` parser to the ladrc-jax command line."""
    from ladrc_jax.cli import ESO_HELP, choices_epilog, out_options, positive_float, scenario_epilog
    from ladrc_jax.cli_files import add_file_options
    from ladrc_jax.observer import ESO_METHODS
    from ladrc_jax.rollout import INTEGRATORS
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
    p.add_argument("--armature", type=_nonneg, nargs=2, metavar=("J1", "J2"),
                   help="reflected actuator inertia (kg m^2); 0 0 is the bare arm")
    p.add_argument("--segment-time", type=positive_float, default=None,
                   help="octagon edge duration (s), no final hold; default: the full 9.5 s"
                   " plan (1 s edges)")
    p.add_argument("--steady-start", type=_nonneg, default=0.5,
                   help="start of the steady-state window T1 (s)")
    p.add_argument("--chunk", type=_pos_int, default=512, help="points per compiled batch")
    p.add_argument("--jacobian-samples", type=_nonneg_int, default=4,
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


def _nonneg(text: str) -> float:
    from ladrc_jax.cli import nonneg_float

    return nonneg_float(text)


def _int(text: str, lo: int) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed integers >= {lo}")
    return v


def _pos_int(text: str) -> int:
    return _int(text, 1)


def _nonneg_int(text: str) -> int:
    return _int(text, 0)


# ----------------------------------------------------------------------------------------
# summary


def _grid_axes(result) -> list[str]:
    return [d for d in result.dims if len(result.coords[d]) > 1]


def _squeeze(result):
    """A copy of the result with its length-1 grid axes dropped (grid mode only)."""
    from tuning.sweep import SweepResult

    if result.dims == ("point",):
        return result
    keep = [i for i, d in enumerate(result.dims) if len(result.coords[d]) > 1]
    drop = tuple(i for i in range(len(result.dims)) if i not in keep)
    data = {k: np.squeeze(v, axis=drop) if drop else v for k, v in result.data.items()}
    dims = tuple(result.dims[i] for i in keep)
    return SweepResult(dims, {d: result.coords[d] for d in dims}, data, result.extra_dims,
                       result.attrs)


def _wo_name(dims) -> str | None:
    return next((d for d in ("wo", "wo1", "wo2", "wo_wc") if d in dims), None)


def _wc_name(dims) -> str | None:
    return next((d for d in ("wc", "wc1", "wc2") if d in dims), None)


def _slice_at_middle(result, along: str):
    """(index tuple selecting a 1-D line along ``along``, label) at the middle of the others."""
    idx, label = [], []
    for d in result.dims:
        if d == along:
            idx.append(slice(None))
        else:
            m = len(result.coords[d]) // 2
            idx.append(m)
            label.append(f"{d}={result.coords[d][m]:.4g}")
    return tuple(idx), ", ".join(label)


def observer_slopes(result, wo_axis: str, idx: tuple) -> dict:
    """Fitted log-log slopes of the steady observer errors vs wo along one grid line.

    Fit range: the non-diverged points of the line. Returns {"slopes": (2, 3) list,
    "fit_range": [wo_min, wo_max]}.
    """
    from tuning.sweep import loglog_slope

    x = np.asarray(result.data["wo_eff"][idx])  # (n, 2)
    err = result.data["obs_err_max"][idx]  # (n, 2, 3)
    ok = result.data["diverged"][idx] < 0.5
    slopes = [[loglog_slope(x[ok, j], err[ok, j, i]) if ok.sum() >= SLOPE_MIN_POINTS
               else float("nan") for i in range(3)] for j in range(2)]
    rng = [float(x[ok].min()), float(x[ok].max())] if ok.any() else [None, None]
    return {"slopes": slopes, "fit_range": rng}


def summarise(result) -> dict:
    """Checks of a sweep: Theorem 1, monotonicity and its attribution, slopes, stability."""
    from tuning.assumptions import outside_assumptions
    from tuning.sweep import attribute, boundary_agreement, theorem1_check, theorem2_check

    r = _squeeze(result)
    d = r.data
    out: dict = {"dims": list(r.dims), "shape": list(r.shape), "attrs": r.attrs}
    out["diverged_fraction"] = float(np.mean(d["diverged"] > 0.5))
    for name, check in (("theorem1", theorem1_check), ("theorem2", theorem2_check)):
        out[name] = {k: v if isinstance(v, (str, dict)) else np.asarray(v).tolist()
                     for k, v in check(r).items()}
    out["outside_assumptions"] = outside_assumptions(r)
    wo, wc = _wo_name(r.dims), _wc_name(r.dims)
    mono = {}
    for name in (wo, wc):
        if name is None or r.dims == ("point",):
            continue
        ax = r.dims.index(name)
        a = attribute(r, ax)
        z3 = np.max(d["obs_err_max"][..., 2], axis=-1)
        a_obs = attribute(r, ax, z3)
        mono[name] = {"rms_error_monotone_fraction": a["monotone_fraction"],
                      "rms_error_failures": a["counts"],
                      "observer_z3_monotone_fraction": a_obs["monotone_fraction"],
                      "observer_z3_failures": a_obs["counts"]}
    out["monotonicity"] = mono
    if wo is not None and wo != "wo_wc" and r.dims != ("point",):
        idx, label = _slice_at_middle(r, wo)
        out["observer_slopes"] = {**observer_slopes(r, wo, idx), "at": label}
    rho = np.max(d["rho_linear"], axis=-1)
    div = d["diverged"] > 0.5
    stab = {"predicted_unstable_fraction": float(np.mean(rho >= 1))}
    lost = div | (np.nan_to_num(d["max_error_m"], nan=np.inf) > LOST_ERROR_M)
    stab["lost_fraction"] = float(np.mean(lost))
    if len(r.dims) == 2 and r.dims != ("point",):
        preds = [("linear", rho >= 1)]
        if np.all(np.isfinite(d["rho_loop"])):
            preds.append(("jacobian", d["rho_loop"] >= 1))
        for name, pred in preds:
            for obs_name, obs in (("diverged", div), ("lost", lost)):
                ba = boundary_agreement(pred, obs)
                stab[f"{name}_vs_{obs_name}_nonadjacent"] = ba["agreement"]
                stab[f"{name}_vs_{obs_name}_all"] = ba["agreement_all"]
            stab[f"{name}_n_nonadjacent"] = ba["n_cells"]
    out["stability"] = stab
    return out


# ----------------------------------------------------------------------------------------
# figures


def heatmap_figure(result):
    """RMS error over the first two multi-valued axes, with the rho = 1 contours."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    r = _squeeze(result)
    ya, xa = r.dims[0], r.dims[1]
    extra = tuple(len(r.coords[d]) // 2 for d in r.dims[2:])
    sel = (slice(None), slice(None)) + extra
    x, y = r.coords[xa], r.coords[ya]
    rms = np.asarray(r.data["rms_error_m"][sel], float) * 1e3
    div = r.data["diverged"][sel] > 0.5
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Patch

    from tuning.axis_labels import axis_label

    fig, ax = plt.subplots(figsize=(7.5, 6.4), layout="constrained")
    Z = np.where(div | ~np.isfinite(rms), np.nan, np.maximum(rms, 1e-12))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.75")
    mesh = ax.pcolormesh(x, y, Z, shading="nearest", cmap=cmap,
                         norm=LogNorm() if np.any(np.isfinite(Z)) else None)
    fig.colorbar(mesh, ax=ax, label="RMS Cartesian error (mm)")
    rho = np.max(r.data["rho_linear"][sel], axis=-1)
    handles = [Patch(color="0.75", label="diverged")] if np.any(div) else []
    if np.nanmin(rho) < 1 < np.nanmax(rho):
        ax.contour(x, y, rho, levels=[1.0], colors="w", linestyles="--", linewidths=1.5)
        handles.append(Line2D([], [], color="w", ls="--",
                              label=r"linear loop: spectral radius $\rho = 1$"))
    rl = r.data["rho_loop"][sel]
    if np.all(np.isfinite(rl)) and np.min(rl) < 1 < np.max(rl):
        ax.contour(x, y, rl, levels=[1.0], colors="r", linewidths=1.5)
        handles.append(Line2D([], [], color="r", label=r"nonlinear step Jacobian: $\rho = 1$"))
    for a, name in ((ax.set_xscale, xa), (ax.set_yscale, ya)):
        from tuning.sweep import axis_spacing

        if axis_spacing(name) == "log":
            a("log")
    ax.set_xlabel(axis_label(xa))
    ax.set_ylabel(axis_label(ya))
    if handles:  # below the axes: inside it would hide cells
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
                   facecolor="0.45", labelcolor="w")
    fixed = [f"{d}={result.coords[d][0]:.4g}" for d in result.dims
             if d != "point" and len(result.coords[d]) == 1]
    at = _math_at(", ".join([f"{d}={r.coords[d][i]:.4g}"
                             for d, i in zip(r.dims[2:], extra, strict=True)] + fixed))
    ax.set_title(f"RMS error, {r.attrs.get('eso')} observer, scenario {r.attrs.get('scenario')}"
                 + (f"\n({at})" if at else ""))
    return fig


def _math_at(label: str) -> str:
    """``"wc=32.6"`` as ``"$\\omega_c$ = 32.6"`` (a figure's fixed-axis note)."""
    from tuning.axis_labels import AXES_TABLE

    parts = []
    for item in filter(None, label.split(", ")):
        name, _, value = item.partition("=")
        sym = AXES_TABLE[name][1] if name in AXES_TABLE else rf"\mathrm{{{name}}}"
        parts.append(f"${sym}$ = {value}")
    return ", ".join(parts)


def observer_figure(result):
    """Measured steady observer errors vs wo (log-log) with the Theorem 1 bound."""
    import matplotlib.pyplot as plt

    from tuning.assumptions import outside_assumptions

    r = _squeeze(result)
    wo = _wo_name(r.dims)
    idx, label = _slice_at_middle(r, wo)
    x = r.data["wo_eff"][idx]
    err, sig = r.data["obs_err_max"][idx], r.data["sigma"][idx]
    ok = r.data["diverged"][idx] < 0.5
    slopes = observer_slopes(r, wo, idx)["slopes"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), layout="constrained")
    units = ("rad", "rad/s", "rad/s$^2$")
    for i, ax in enumerate(axes):
        for j, c in ((0, "tab:blue"), (1, "tab:red")):
            ax.loglog(x[ok, j], err[ok, j, i], "o-", ms=3, color=c,
                      label=f"joint {j + 1} measured (slope {slopes[j][i]:.2f})")
            ax.loglog(x[ok, j], sig[ok, j, i], "--", color=c,
                      label=rf"joint {j + 1} bound $\sigma_{i + 1}$ (38)")
        ax.set_xlabel(r"$\omega_o$ (rad/s)")
        ax.set_ylabel(rf"max $|\tilde\xi_{i + 1}|$ ({units[i]}), $t \geq T_1$")
        ax.set_title(rf"$i = {i + 1}$ (eq. 38: $O(\omega_o^{{-{3 - i}}})$)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    outside = outside_assumptions(r)
    note = (f"\noutside its assumptions: {'; '.join(o.split(' (')[0] for o in outside)}"
            if outside else "")
    fig.suptitle(rf"Theorem 1: steady observer error vs $\omega_o$ ({_math_at(label)}){note}")
    return fig


def tracking_figure(result):
    """Steady joint tracking error vs wc with the Theorem 2 bounds."""
    import matplotlib.pyplot as plt

    r = _squeeze(result)
    wc = _wc_name(r.dims)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    if "wo_wc" in r.dims:
        k = r.dims.index("wo_wc")
        lines = [(i, rf"$\omega_o/\omega_c$ = {v:g}") for i, v in enumerate(r.coords["wo_wc"])]
    else:
        lines = [(None, "")]
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(lines)))
    for (li, lab), col in zip(lines, colors, strict=True):
        if li is None:
            idx, label = _slice_at_middle(r, wc)
        else:
            idx = [len(r.coords[d]) // 2 for d in r.dims]
            idx[r.dims.index(wc)] = slice(None)
            idx[k] = li
            idx = tuple(idx)
            label = lab
        x = r.data["wc_eff"][idx][:, 1]
        ok = r.data["diverged"][idx] < 0.5
        for j, ax in enumerate(axes):
            e = r.data["track_err_max"][idx][:, j, 0]
            ax.loglog(x[ok], e[ok], "o-", ms=3, color=col, label=f"measured {label}")
            ax.loglog(x[ok], r.data["lambda_paper"][idx][ok, j, 0], ":", color=col,
                      label=rf"eq. (55) $\lambda_1$ {label}")
            ax.loglog(x[ok], r.data["lambda_steady"][idx][ok, j, 0], "--", color=col,
                      label=f"from (46) {label}")
    for j, ax in enumerate(axes):
        ax.set_xlabel(r"$\omega_c$ (rad/s)")
        ax.set_ylabel(rf"max $|e_1|$, joint {j + 1} (rad), $t \geq T_1$")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.suptitle(r"Theorem 2: tracking error vs $\omega_c$" + (
        "" if lines[0][0] is not None else f" ({_math_at(label)})"))
    return fig


# ----------------------------------------------------------------------------------------
# run


def run(args) -> int:
    from ladrc_jax.cli import UsageError, load_gains_file, prepare_out
    from ladrc_jax.cli_files import arm_from_args, reference_from_args, start_gains

    if args.float64:
        import jax

        jax.config.update("jax_enable_x64", True)
    import ladrc_jax as lj
    from ladrc_jax.io import json_safe, save_figure, write_json
    from tuning import sweep as sw

    out = prepare_out(args.out, args.force)
    specs = args.grid or list(DEFAULT_GRID)
    try:
        axes = [sw.parse_axis(s) for s in specs]
    except ValueError as exc:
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
    summary = summarise(result)
    summary["wall_time_s"] = wall
    figures = []
    if not args.no_figures and not args.list:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        multi = _grid_axes(result)
        if len(multi) >= 2:
            figures.append(("heatmap.png", heatmap_figure(result)))
        r = _squeeze(result)
        wo = _wo_name(r.dims)
        if wo is not None and wo != "wo_wc":
            figures.append(("observer_error.png", observer_figure(result)))
        if _wc_name(r.dims) is not None:
            figures.append(("tracking_error.png", tracking_figure(result)))
        for fname, fig in figures:
            save_figure(fig, out / fname)
            plt.close(fig)
    summary["files"] = ["sweep.npz", "sweep.csv", "summary.json"] + [f for f, _ in figures]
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
           f"{1e3 * LOST_ERROR_M:.0f} mm) {100 * st['lost_fraction']:.1f} %")
    for name in ("linear", "jacobian"):
        if f"{name}_vs_diverged_nonadjacent" in st:
            msg += (f"\n  boundary agreement, {name} prediction, on {st[f'{name}_n_nonadjacent']}"
                    f" cells not adjacent to it: vs diverged"
                    f" {100 * st[f'{name}_vs_diverged_nonadjacent']:.1f} %, vs lost"
                    f" {100 * st[f'{name}_vs_lost_nonadjacent']:.1f} %")
    lines.append(msg)
    lines.append(f"wrote {', '.join(s['files'])} in {out}/")
    return "\n".join(lines)
