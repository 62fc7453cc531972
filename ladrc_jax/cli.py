"""Command-line interface: ``ladrc-jax demo | simulate | ...``.

Exit status: 0 success; 2 bad input: an argument, a file, an output directory that cannot be
written or that exists and is not empty without ``--force`` (``ladrc_jax.errors.InputError``,
a one-line message naming it); 3 the simulation diverged (``simulate``: its metrics are then
null and ``diverged`` true); 1 a bug (the traceback is printed); 128 + N killed by signal N
after saving what can be saved (130 for Ctrl-C, 143 for SIGTERM). Every file and key written
is listed in docs/outputs.md. With the environment variable ``LADRC_JAX_QUICK=1`` every
command runs with short settings (fewer iterations and points, a shorter path): a smoke test
of an installation, not results. Other packages add subcommands through the entry-point group
``ladrc_jax.commands``: each entry point is a function ``register(subparsers)`` that adds a
parser and sets ``func=callable(args) -> int`` as its default.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import textwrap
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from ladrc_jax.cli_files import add_file_options, arm_from_args, reference_from_args, start_gains
from ladrc_jax.errors import InputError

EXIT_DIVERGED = 3
# set to 1: every command runs with short settings (a smoke test of an installation);
# each parser's ``quick`` default shortens its own arguments
QUICK_ENV = "LADRC_JAX_QUICK"
PAPER_TABLES = ("simulation", "experiment")
LADRC_KEYS, PID_KEYS = ("wc", "wo", "b0"), ("kp", "ki", "kd")


class UsageError(InputError):
    """A bad command-line value; reported in one line with exit status 2."""


class HelpFormatter(argparse.HelpFormatter):
    """Descriptions and epilogs wrapped line by line, indented lines (tables of choices) kept
    as written; every option with a default whose help does not already name it gets
    "(default: ...)" appended."""

    def _fill_text(self, text, width, indent):
        return "\n".join(indent + line if line.startswith("  ") or not line.strip()
                         else textwrap.fill(line, width, initial_indent=indent,
                                            subsequent_indent=indent)
                         for line in text.splitlines())

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.default in (None, False, argparse.SUPPRESS) or not action.option_strings
                or "default" in text):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def choices_epilog(title: str, rows: dict) -> str:
    """A help epilog listing ``{name: one-line description}`` under ``title``."""
    width = max(map(len, rows)) + 2
    return "\n".join([f"{title}:"] + [f"  {k:<{width}}{v}" for k, v in rows.items()])


def scenario_epilog() -> str:
    """The ``--scenario`` names with what each switches on (``scenarios.describe``)."""
    from ladrc_jax.scenarios import descriptions

    return choices_epilog("scenarios (--scenario NAME)", descriptions())


def out_options(p: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR`` and ``--force`` (overwrite the files of an existing directory)."""
    p.add_argument("--out", type=Path, default=Path(default), metavar="DIR",
                   help="output directory; an existing non-empty one is refused without"
                   f" --force (default: {default})")
    p.add_argument("--force", action="store_true",
                   help="write into an existing --out directory, replacing its files")


def prepare_out(out: Path, force: bool, resume: bool = False) -> Path:
    """Create ``out`` and check that it can be written (``io.prepare_output_dir``); a
    UsageError if it is a file, or an existing non-empty directory without ``force``
    (``resume``: a run continued in its own directory)."""
    from ladrc_jax.io import prepare_output_dir

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"argument --out: {str(out)!r} is not a writable directory (it exists"
                         " and is not a directory)")
    if out.is_dir() and any(out.iterdir()) and not (force or resume):
        raise UsageError(f"argument --out: {out} exists and is not empty; choose another"
                         " --out or pass --force to replace its files")
    return prepare_output_dir(out)


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed (0, inf)")
    return v


def nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed [0, inf)")
    return v


def nonzero_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if v == 0 or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed nonzero finite")
    return v


def int_at_least(lo: int):
    """An argparse type: an integer >= ``lo``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed integers >= {lo}")
        return v

    return parse


ESO_HELP = ("observer discretisation: zoh (exact zero-order-hold current observer), euler"
            " (forward Euler fed the current sample), euler_delayed (forward Euler that has"
            " seen y only up to the previous sample, the paper's ode1)")


def _sim_options(p: argparse.ArgumentParser) -> None:
    from ladrc_jax.loop import INTEGRATORS
    from ladrc_jax.observer import ESO_METHODS

    p.add_argument("--dt", type=positive_float, default=1e-3, help="control period (s)")
    p.add_argument("--integrator", choices=INTEGRATORS, default="rk4",
                   help="plant integrator: rk4 (classical Runge-Kutta), euler (explicit),"
                   " semi_implicit (symplectic Euler)")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help=ESO_HELP)


def _add_demo(sub) -> None:
    from ladrc_jax.scenarios import descriptions
    from ladrc_jax.study import DEMO_SCENARIOS

    p = sub.add_parser(
        "demo", help="reproduce the paper's simulation study (Table 1 gains)",
        description="Run nominal, payload, corner_steps and edge_steps with Table 1 LADRC and"
        " PID (ladrc_jax.paper_study); print a table, write DIR/metrics.json and, per scenario,"
        " tracking_<scenario>.png and error_<scenario>.png (docs/outputs.md).",
        epilog=choices_epilog("scenarios", {k: v for k, v in descriptions().items()
                                            if k in DEMO_SCENARIOS}))
    out_options(p, "demo_out")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    _sim_options(p)
    add_file_options(p, gains=True)
    p.set_defaults(func=run_demo)


def gains_source(text: str):
    """``--gains``: a table name (``simulation``, ``experiment``) or a gains file (a Path):
    TOML (``ladrc_jax.files``) or JSON."""
    if text in PAPER_TABLES:
        return text
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither {' nor '.join(PAPER_TABLES)} nor an existing gains file")
    return path


def _gain_options(p: argparse.ArgumentParser) -> None:
    """--controller --gains --wc --wo --b0 --kp --ki --kd --armature (simulate, analyze)."""
    p.add_argument("--controller", choices=("ladrc", "pid"), default=None,
                   help="ladrc (LESO + state-error feedback, eq. 22-23) or pid (default: the"
                   " gains file's kind, else ladrc)")
    p.add_argument("--gains", type=gains_source, default="simulation", metavar="SOURCE",
                   help="start from Table 1 (simulation), Table 3 (experiment), a gains TOML"
                   " file (docs/files.md; tune writes one) or a JSON file:"
                   ' {"wc": [..], "wo": [..], "b0": [..]} (or kp, ki, kd, tf for PID) or a'
                   " tuning report.json (its final gains) (default: simulation)")
    two = dict(nargs=2, metavar=("J1", "J2"))
    for name, kind, what in (("wc", positive_float, "controller bandwidths (rad/s)"),
                             ("wo", positive_float, "observer bandwidths (rad/s)"),
                             ("b0", nonzero_float, "input gains (rad/s^2/(N m))"),
                             ("kp", nonneg_float, "PID proportional gains (N m/rad)"),
                             ("ki", nonneg_float, "PID integral gains (N m/(rad s))"),
                             ("kd", nonneg_float, "PID derivative gains (N m s/rad)")):
        p.add_argument(f"--{name}", type=kind, help=f"{what} (default: from --gains)", **two)
    p.add_argument("--armature", type=nonneg_float, **two,
                   help="reflected actuator inertia (kg m^2); 0 0 is the bare Table 2 arm"
                   " (default: the armature that makes b = Table 1's b0 at theta2 = 90 deg)")


def _add_simulate(sub) -> None:
    from ladrc_jax.scenarios import SCENARIOS

    p = sub.add_parser(
        "simulate", help="one rollout; prints metrics",
        description="Simulate one controller in one scenario on the default octagon and print"
        " its metrics (keys in docs/outputs.md). A diverged run prints null metrics with"
        f" diverged true and exits with status {EXIT_DIVERGED}.",
        epilog=scenario_epilog())
    _gain_options(p)
    p.add_argument("--scenario", type=scenario_source(SCENARIOS), default="nominal",
                   metavar="NAME|FILE", help="operating conditions: one of "
                   + ", ".join(SCENARIOS) + " (listed below) or a scenario file (TOML,"
                   " docs/files.md)")
    p.add_argument("--payload", type=nonneg_float, metavar="KG",
                   help="tip payload (kg); overrides the scenario's (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _sim_options(p)
    add_file_options(p)
    p.set_defaults(func=run_simulate)


def scenario_source(names):
    """``--scenario``: one of ``names`` or an existing scenario file (a Path)."""
    def parse(text: str):
        if text in names:
            return text
        if Path(text).is_file():
            return Path(text)
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from"
                                         f" {', '.join(names)}, or give a scenario file)")
    return parse


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed finite")
    return v


def _add_analyze(sub) -> None:
    from ladrc_jax.observer import ESO_METHODS

    p = sub.add_parser(
        "analyze", help="loop margins of each joint over the operating envelope",
        description="Gain, phase and delay margins, peak sensitivity and noise-to-torque gain"
        " of each joint's discrete loop (broken at the plant input) at every (theta2, payload)"
        " of the envelope, the worst per joint, and the loop-at-a-time margins of the coupled"
        " arm at the worst points. Writes margins.json and bode.png, nyquist.png,"
        " sensitivity.png. In the JSON, null margins mean: unstable point, or no such"
        " crossover (docs/margins.md).")
    _gain_options(p)
    p.add_argument("--dt", type=positive_float, default=1e-3, help="control period (s)")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help=ESO_HELP)
    p.add_argument("--payload", type=nonneg_float, nargs="+", metavar="KG",
                   default=[0.0, 0.75, 1.5], help="tip payloads (kg) (default 0 0.75 1.5)")
    p.add_argument("--theta2", type=finite_float, nargs="+", metavar="RAD",
                   help="elbow angles (rad) (default: 16 evenly spaced from the smallest to the"
                   " largest theta2 the default octagon reference visits, 0 included)")
    out_options(p, "analyze_out")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_file_options(p)
    p.set_defaults(func=run_analyze, quick=_quick_analyze)


def _quick_analyze(args) -> None:
    """LADRC_JAX_QUICK: three elbow angles x the first and last payload."""
    args.theta2 = (args.theta2 or [0.5, 1.45, 2.2])[:3]
    args.payload = sorted({args.payload[0], args.payload[-1]})


def build_parser() -> Parser:
    parser = Parser(prog="ladrc-jax",
                    description="Differentiable two-link arm under LADRC and PID (JAX).")
    from ladrc_jax import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    _add_demo(sub)
    _add_simulate(sub)
    _add_analyze(sub)
    from ladrc_jax.cli_identify import register

    register(sub)
    for ep in sorted(entry_points(group="ladrc_jax.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def _numbers(path, key, value, n):
    """``value`` as n finite floats (a number is repeated), else a UsageError naming
    ``path`` and ``key``."""
    arr = np.atleast_1d(np.asarray(value, dtype=object))
    if arr.ndim == 1 and arr.size == 1 and n > 1:
        arr = np.repeat(arr, n)
    ok = arr.ndim == 1 and arr.size == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in arr)
    if not ok:
        raise UsageError(f"argument --gains: {path}: key {key!r} must be a list of {n} finite"
                         f" numbers, got {json.dumps(value)[:60]}")
    return arr.astype(float)


def load_gains_file(path: Path):
    """LADRCGains or PIDGains from a JSON file: the gains object itself, or a tuning report
    whose gains are at ``report["final"]["gains"]``. Errors name the file and the key."""
    from ladrc_jax.params import LADRCGains, PIDGains, check_gains

    if Path(path).suffix.lower() == ".toml":
        from ladrc_jax.files import load_gains

        try:
            return load_gains(path)
        except InputError as exc:
            raise UsageError(f"argument --gains: {exc}") from None
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"argument --gains: {path}: cannot be read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"argument --gains: {path}: not valid JSON ({exc})") from None
    prefix = ""
    if isinstance(data, dict) and "final" in data:  # a tuning report
        final = data["final"]
        if not isinstance(final, dict) or not isinstance(final.get("gains"), dict):
            raise UsageError(f"argument --gains: {path}: key 'final.gains' is missing or not"
                             " an object (a tuning report holds its gains there)")
        data, prefix = final["gains"], "final.gains."
    if not isinstance(data, dict):
        raise UsageError(f"argument --gains: {path}: expected a JSON object with keys wc, wo,"
                         " b0 (LADRC) or kp, ki, kd (PID)")
    is_lad, is_pid = bool(set(LADRC_KEYS) & set(data)), bool(set(PID_KEYS) & set(data))
    if is_lad == is_pid:
        what = "both LADRC and PID keys" if is_lad else "no gains"
        raise UsageError(f"argument --gains: {path}: {what}; expected keys wc, wo, b0 (LADRC)"
                         f" or kp, ki, kd (PID){' under final.gains' if prefix else ''}")
    cls, required, optional = ((LADRCGains, LADRC_KEYS, {"alpha": 3}) if is_lad
                               else (PIDGains, PID_KEYS, {"tf": 2}))
    for key in data:
        if key not in required and key not in optional:
            raise UsageError(f"argument --gains: {path}: key {prefix + key!r} is not allowed;"
                             f" allowed {', '.join((*required, *optional))}")
    fields = {}
    for key in required:
        if key not in data:
            raise UsageError(f"argument --gains: {path}: key {prefix + key!r} is missing")
        fields[key] = _numbers(path, prefix + key, data[key], 2)
    for key, n in optional.items():
        if key in data:
            fields[key] = _numbers(path, prefix + key, data[key], n)
    gains = cls(**fields)
    try:
        check_gains(gains)
    except InputError as exc:
        field = re.search(r"Gains\.(\w+)", str(exc))
        key = prefix + (field.group(1) if field else "")
        raise UsageError(f"argument --gains: {path}: key {key!r}: {exc}") from None
    return gains


def _gains_from_args(args):
    """The gains of --gains with --wc ... --kd applied; sets ``args.controller`` when it was
    not given (the kind of the gains file, else ladrc)."""
    import jax.numpy as jnp

    from ladrc_jax.params import LADRCGains, as_arrays, check_gains, paper_gains

    if isinstance(args.gains, Path):
        base = as_arrays(load_gains_file(args.gains))
        kind = "ladrc" if isinstance(base, LADRCGains) else "pid"
        if args.controller not in (None, kind):
            raise UsageError(f"argument --gains: {args.gains} holds {kind.upper()} gains; not"
                             f" allowed with --controller {args.controller}")
        args.controller = kind
        g = base
    else:
        args.controller = args.controller or "ladrc"
        lad, pid = paper_gains(args.gains)
        g = lad if args.controller == "ladrc" else pid
    names = LADRC_KEYS if args.controller == "ladrc" else PID_KEYS
    other = {"ladrc": PID_KEYS, "pid": LADRC_KEYS}[args.controller]
    for name in other:
        if getattr(args, name) is not None:
            raise UsageError(f"argument --{name}: not allowed with --controller {args.controller}")
    dtype = g[0].dtype
    upd = {n: jnp.asarray(getattr(args, n), dtype) for n in names if getattr(args, n) is not None}
    g = g._replace(**upd)
    try:
        check_gains(g)
    except InputError as exc:
        raise UsageError(f"argument --gains: {exc}") from None
    return g


def _metric_lines(m: dict) -> str:
    """``key: value`` lines of a JSON-safe dict, values as in JSON (true, false, —)."""
    from ladrc_jax.io import text_value

    return "\n".join(f"{k:>18}: {text_value(v)}" for k, v in m.items())


def run_simulate(args) -> int:
    import ladrc_jax as lj
    from ladrc_jax.io import json_safe

    arm = arm_from_args(args)
    gains = _gains_from_args(args)
    if isinstance(args.scenario, Path):
        try:
            scen = lj.load_scenario(args.scenario)
        except InputError as exc:
            raise UsageError(f"argument --scenario: {exc}") from None
        if args.payload is not None:
            scen = scen._replace(payload=np.asarray(args.payload, scen.payload.dtype))
    else:
        over = {} if args.payload is None else {"payload": args.payload}
        scen = lj.scenario(args.scenario, **over)
    ref = reference_from_args(args, arm, args.dt)
    out = lj.simulate(arm, gains, ref, scen, dt=args.dt, integrator=args.integrator, eso=args.eso)
    m = json_safe({"controller": args.controller, "scenario": str(args.scenario),
                   **lj.tracking_metrics(out)})
    if m["diverged"]:
        print(f"ladrc-jax simulate: the simulation diverged at t = {m['diverged_time_s']:.3f} s"
              f" (a joint error beyond pi rad); its metrics are null, exit status"
              f" {EXIT_DIVERGED}", file=sys.stderr)
    print(json.dumps(m, allow_nan=False) if args.json else _metric_lines(m))
    return EXIT_DIVERGED if m["diverged"] else 0


def run_demo(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ladrc_jax.io import json_safe, save_figure, write_json
    from ladrc_jax.study import paper_study, study_table

    out = prepare_out(args.out, args.force)
    arm = arm_from_args(args)
    lad, pid = start_gains(args.gains)
    label = {"simulation": "Table 1", "experiment": "Table 3"}.get(str(args.gains),
                                                                   Path(args.gains).name)
    reference = None if args.plan is None else reference_from_args(args, arm, args.dt)
    study = paper_study(arm, {"LADRC": lad, "PID": pid}, reference=reference, dt=args.dt,
                        integrator=args.integrator, eso=args.eso, label=label, progress=True)
    for fname, fig in study.figures.items():
        save_figure(fig, out / fname)
        plt.close(fig)
    config = {**study.config, "gains_source": str(args.gains),
              "plan_file": None if args.plan is None else str(args.plan)}
    write_json(out / "metrics.json", {"results": study.results, "config": config})
    if args.json:
        print(json.dumps(json_safe(study.results), allow_nan=False))
    else:
        print(study_table(study.results))
        print(f"\nwrote {out / 'metrics.json'} and {len(study.figures)} figures in {out}/"
              f" ({study.config['wall_time_s']:.1f} s)")
    return 0


def _fmt(v, spec):
    from ladrc_jax.io import text_value

    return text_value(v, spec)


WORST_ROWS = (("upper gain margin (dB)", "gain_margin_up_db", "+.2f", "none (unbounded)"),
              ("lower gain margin (dB)", "gain_margin_down_db", "+.2f", "none (unbounded)"),
              ("phase margin (deg)", "phase_margin_deg", ".2f", "no gain crossover"),
              ("delay margin (ms)", "delay_margin_s", ".3f", "no gain crossover"),
              ("delay margin (samples)", "delay_margin_samples", ".2f", "no gain crossover"),
              ("peak sensitivity Ms", "ms", ".3f", "—"),
              ("noise -> torque (N m/rad)", "noise_to_torque", ".4g", "—"),
              ("spectral radius", "radius", ".5f", "—"))


def _analyze_text(report, out: Path) -> str:
    cfg = report["config"]
    eso = f", eso {cfg['eso']}" if cfg["eso"] else ""
    lines = [f"{cfg['controller'].upper()}{eso}, T = {cfg['dt'] * 1e3:g} ms:"
             f" {len(cfg['theta2'])} theta2 x {len(cfg['payloads'])} payloads"
             f" ({min(cfg['theta2']):.3f} .. {max(cfg['theta2']):.3f} rad;"
             f" {', '.join(f'{p:g}' for p in cfg['payloads'])} kg)"]
    for j, w in report["worst"].items():
        state = ("all stable" if w["stable"]
                 else f"{w['unstable_points']} UNSTABLE (margins over the stable ones)")
        lines += ["", f"joint {j}: b = {w['b_min']:.4g} .. {w['b_max']:.4g} rad/s^2/(N m);"
                  f" {w['points']} points, {state}",
                  f"  {'worst':<27}{'value':>12}{'theta2 (rad)':>15}{'payload (kg)':>15}"]
        for label, key, spec, none in WORST_ROWS:
            e = w[key]
            v = e["value"]
            if w["unstable_points"] == w["points"] and key != "radius":
                none = "no stable point"
            if key == "delay_margin_s" and v is not None:
                v = v * 1e3
            text = none if v is None else format(v, spec)
            lines.append(f"  {label:<27}{text:>12}{_fmt(e['theta2'], '.3f'):>15}"
                         f"{_fmt(e['payload'], 'g'):>15}")
    if report["coupled"]:
        lines += ["", "coupled arm (the other loop closed) at the worst points:"]
        for c in report["coupled"]:
            state = "" if c["stable"] else "  UNSTABLE"
            lines.append(
                f"  joint {c['joint']} at theta = ({c['theta1']:.3f}, {c['theta2']:.3f}) rad,"
                f" {c['payload']:g} kg: GM {_fmt(c['gain_margin_up_db'], '+.2f')} /"
                f" {_fmt(c['gain_margin_down_db'], '+.2f')} dB, PM"
                f" {_fmt(c['phase_margin_deg'], '.2f')} deg, Ms {_fmt(c['ms'], '.3f')}{state}")
    lines += ["", f"wrote {out / 'margins.json'}, bode.png, nyquist.png, sensitivity.png"
              f" ({report['config']['wall_time_s']:.1f} s)"]
    return "\n".join(lines)


def run_analyze(args) -> int:
    from ladrc_jax.analysis import _x64

    with _x64():  # the gains as given, and the analysis, in float64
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
    gains = _gains_from_args(args)
    out = prepare_out(args.out, args.force)
    reference = None if args.plan is None else reference_from_args(args, arm, args.dt)
    if (args.controller == "ladrc" and args.eso == "zoh"
            and not np.allclose(np.asarray(gains.alpha, float), (3.0, 3.0, 1.0))):
        raise UsageError(f"argument --eso: zoh needs alpha = (3, 3, 1), the gains have alpha ="
                         f" {np.asarray(gains.alpha, float).tolist()} (use --eso euler)")
    report, curves = analyze_with_figures(arm, gains, args.dt, args.eso, args.payload,
                                          args.theta2, reference=reference)
    source = str(args.gains)
    report["config"].update({"gains_source": source,
                             "theta2_source": "--theta2" if args.theta2 else
                             f"--plan {args.plan}" if args.plan else
                             "default octagon reference (margins.envelope)"})
    kind = args.controller.upper()
    title = f"{kind} ({source}{', eso ' + args.eso if kind == 'LADRC' else ''})"
    for name, fig in margin_figures(curves, title).items():
        save_figure(fig, out / name)
        plt.close(fig)
    write_json(out / "margins.json", report)
    for j, w in report["worst"].items():
        if not w["stable"]:
            print(f"ladrc-jax analyze: warning: joint {j}: {w['unstable_points']} of"
                  f" {w['points']} envelope points are unstable; their margins are null",
                  file=sys.stderr)
    if args.json:
        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(_analyze_text(report, out))
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ladrc_jax.compile_cache import cli_compilation_cache

    cli_compilation_cache()  # before the first compilation (README: compilation cache)
    if os.environ.get(QUICK_ENV, "0") not in ("", "0") and getattr(args, "quick", None):
        args.quick(args)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:  # bad input of any kind; other exceptions are bugs
        msg = " ".join(str(exc).split()) or type(exc).__name__
        print(f"ladrc-jax {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", 2)  # tuning.checkpoint.Terminated carries it
        print("ladrc-jax: interrupted", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
