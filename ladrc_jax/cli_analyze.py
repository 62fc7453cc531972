"""``ladrc-jax analyze``: loop margins of each joint over the operating envelope.

``register(subparsers)`` adds the parser; ``run_analyze`` runs ``ladrc_jax.analysis`` in
float64 on the gains of the command line, writes margins.json and the Bode, Nyquist and
sensitivity figures (docs/outputs.md) and prints the worst margins per joint
(``WORST_ROWS``) and the coupled-arm margins at the worst points.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ladrc_jax.cli_args import (
    ESO_HELP,
    UsageError,
    finite_float,
    nonneg_float,
    out_options,
    positive_float,
    prepare_out,
)
from ladrc_jax.cli_files import (
    add_file_options,
    arm_from_args,
    gain_options,
    gains_from_args,
    reference_from_args,
)

__all__ = ["register", "WORST_ROWS", "run_analyze"]


def register(sub) -> None:
    """Add the ``analyze`` parser to the ladrc-jax command line."""
    from ladrc_jax.observer import ESO_METHODS

    p = sub.add_parser(
        "analyze",
        help="loop margins of each joint over the operating envelope",
        description="Gain, phase and delay margins, peak sensitivity and noise-to-torque gain"
        " of each joint's discrete loop (broken at the plant input) at every (theta2, payload)"
        " of the envelope, the worst per joint, and the loop-at-a-time margins of the coupled"
        " arm at the worst points. Writes margins.json and bode.png, nyquist.png,"
        " sensitivity.png. In the JSON, null margins mean: unstable point, or no such"
        " crossover (docs/margins.md).",
    )
    gain_options(p)
    p.add_argument("--dt", type=positive_float, default=1e-3, help="control period (s)")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help=ESO_HELP)
    p.add_argument(
        "--payload",
        type=nonneg_float,
        nargs="+",
        metavar="KG",
        default=[0.0, 0.75, 1.5],
        help="tip payloads (kg) (default 0 0.75 1.5)",
    )
    p.add_argument(
        "--theta2",
        type=finite_float,
        nargs="+",
        metavar="RAD",
        help="elbow angles (rad) (default: 16 evenly spaced from the smallest to the"
        " largest theta2 the default octagon reference visits, 0 included)",
    )
    out_options(p, "analyze_out")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_file_options(p)
    p.set_defaults(func=run_analyze, quick=_quick_analyze)


def _quick_analyze(args) -> None:
    """LADRC_JAX_QUICK: three elbow angles x the first and last payload."""
    args.theta2 = (args.theta2 or [0.5, 1.45, 2.2])[:3]
    args.payload = sorted({args.payload[0], args.payload[-1]})


def _fmt(v, spec):
    from ladrc_jax.io import text_value

    return text_value(v, spec)


WORST_ROWS = (
    ("upper gain margin (dB)", "gain_margin_up_db", "+.2f", "none (unbounded)"),
    ("lower gain margin (dB)", "gain_margin_down_db", "+.2f", "none (unbounded)"),
    ("phase margin (deg)", "phase_margin_deg", ".2f", "no gain crossover"),
    ("delay margin (ms)", "delay_margin_s", ".3f", "no gain crossover"),
    ("delay margin (samples)", "delay_margin_samples", ".2f", "no gain crossover"),
    ("peak sensitivity Ms", "ms", ".3f", "—"),
    ("noise -> torque (N m/rad)", "noise_to_torque", ".4g", "—"),
    ("spectral radius", "radius", ".5f", "—"),
)


def _analyze_text(report, out: Path) -> str:
    cfg = report["config"]
    eso = f", eso {cfg['eso']}" if cfg["eso"] else ""
    lines = [
        f"{cfg['controller'].upper()}{eso}, T = {cfg['dt'] * 1e3:g} ms:"
        f" {len(cfg['theta2'])} theta2 x {len(cfg['payloads'])} payloads"
        f" ({min(cfg['theta2']):.3f} .. {max(cfg['theta2']):.3f} rad;"
        f" {', '.join(f'{p:g}' for p in cfg['payloads'])} kg)"
    ]
    for j, w in report["worst"].items():
        state = (
            "all stable"
            if w["stable"]
            else f"{w['unstable_points']} UNSTABLE (margins over the stable ones)"
        )
        lines += [
            "",
            f"joint {j}: b = {w['b_min']:.4g} .. {w['b_max']:.4g} rad/s^2/(N m);"
            f" {w['points']} points, {state}",
            f"  {'worst':<27}{'value':>12}{'theta2 (rad)':>15}{'payload (kg)':>15}",
        ]
        for label, key, spec, none in WORST_ROWS:
            e = w[key]
            v = e["value"]
            if w["unstable_points"] == w["points"] and key != "radius":
                none = "no stable point"
            if key == "delay_margin_s" and v is not None:
                v = v * 1e3
            text = none if v is None else format(v, spec)
            lines.append(
                f"  {label:<27}{text:>12}{_fmt(e['theta2'], '.3f'):>15}"
                f"{_fmt(e['payload'], 'g'):>15}"
            )
    if report["coupled"]:
        lines += ["", "coupled arm (the other loop closed) at the worst points:"]
        for c in report["coupled"]:
            state = "" if c["stable"] else "  UNSTABLE"
            lines.append(
                f"  joint {c['joint']} at theta = ({c['theta1']:.3f}, {c['theta2']:.3f}) rad,"
                f" {c['payload']:g} kg: GM {_fmt(c['gain_margin_up_db'], '+.2f')} /"
                f" {_fmt(c['gain_margin_down_db'], '+.2f')} dB, PM"
                f" {_fmt(c['phase_margin_deg'], '.2f')} deg, Ms {_fmt(c['ms'], '.3f')}{state}"
            )
    lines += [
        "",
        f"wrote {out / 'margins.json'}, bode.png, nyquist.png, sensitivity.png"
        f" ({report['config']['wall_time_s']:.1f} s)",
    ]
    return "\n".join(lines)


def run_analyze(args) -> int:
    from ladrc_jax.precision import float64

    with float64():  # the gains as given, and the analysis, in float64
        return _run_analyze(args)


def _run_analyze(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ladrc_jax.analysis import analyze_with_figures
    from ladrc_jax.io import json_safe, save_figure, write_json
    from ladrc_jax.plots import margin_figures

    if args.dt > 0.05:
        raise UsageError(f"argument --dt: {args.dt} is out of range; allowed (0, 0.05]")
    arm = arm_from_args(args)
    gains = gains_from_args(args)
    out = prepare_out(args.out, args.force)
    reference = None if args.plan is None else reference_from_args(args, arm, args.dt)
    if (
        args.controller == "ladrc"
        and args.eso == "zoh"
        and not np.allclose(np.asarray(gains.alpha, float), (3.0, 3.0, 1.0))
    ):
        raise UsageError(
            f"argument --eso: zoh needs alpha = (3, 3, 1), the gains have alpha ="
            f" {np.asarray(gains.alpha, float).tolist()} (use --eso euler)"
        )
    report, curves = analyze_with_figures(
        arm, gains, args.dt, args.eso, args.payload, args.theta2, reference=reference
    )
    source = str(args.gains)
    report["config"].update(
        {
            "gains_source": source,
            "theta2_source": "--theta2"
            if args.theta2
            else f"--plan {args.plan}"
            if args.plan
            else "default octagon reference (margins.envelope)",
        }
    )
    kind = args.controller.upper()
    title = f"{kind} ({source}{', eso ' + args.eso if kind == 'LADRC' else ''})"
    for name, fig in margin_figures(curves, title).items():
        save_figure(fig, out / name)
        plt.close(fig)
    write_json(out / "margins.json", report)
    for j, w in report["worst"].items():
        if not w["stable"]:
            print(
                f"ladrc-jax analyze: warning: joint {j}: {w['unstable_points']} of"
                f" {w['points']} envelope points are unstable; their margins are null",
                file=sys.stderr,
            )
    if args.json:
        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(_analyze_text(report, out))
    return 0
