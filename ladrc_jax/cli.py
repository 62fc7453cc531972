"""Command-line interface: ``ladrc-jax demo | simulate | ...``.

Exit status: 0 success; 2 bad input: an argument, a file, an output directory that cannot be
written or that exists and is not empty without ``--force`` (``ladrc_jax.errors.InputError``,
a one-line message naming it); 3 the simulation diverged (``simulate``: its metrics are then
null and ``diverged`` true); 1 a bug (the traceback is printed); 128 + N killed by signal N
after saving what can be saved (130 for Ctrl-C, 143 for SIGTERM). Every file and key written
is listed in docs/outputs.md. With the environment variable ``LADRC_JAX_QUICK=1`` every
command runs with short settings (fewer iterations and points, a shorter path): a smoke test
of an installation, not results. Every command keeps its compiled programs in a cache
directory, pruned at its end to a size limit (``ladrc_jax.compile_cache``: ``LADRC_JAX_CACHE``,
``LADRC_JAX_CACHE_MAX_MB``), and runs with Python's garbage collector set to collect less
often (``ladrc_jax.gc_thresholds``; the thresholds before are restored). Other packages add
subcommands through the entry-point group ``ladrc_jax.commands``: each entry point is a
function ``register(subparsers)`` that adds a parser and sets ``func=callable(args) -> int``
as its default.

This module holds ``demo``, ``simulate``, ``build_parser`` and ``main``; the parser's building
blocks are ``ladrc_jax.cli_args``, the file and gains options ``ladrc_jax.cli_files``, and
``analyze`` and ``identify`` are ``ladrc_jax.cli_analyze`` and ``ladrc_jax.cli_identify``
(the shared names are importable from here too).
"""

from __future__ import annotations

import json
import os
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from ladrc_jax.cli_args import (
    ESO_HELP,
    QUICK_ENV,
    HelpFormatter,
    Parser,
    UsageError,
    choices_epilog,
    finite_float,
    int_at_least,
    nonneg_float,
    nonzero_float,
    out_options,
    positive_float,
    prepare_out,
    scenario_epilog,
    scenario_source,
    sim_options,
)
from ladrc_jax.cli_files import (
    PAPER_TABLES,
    add_file_options,
    arm_from_args,
    gain_options,
    gains_from_args,
    gains_source,
    load_gains_file,
    reference_from_args,
    start_gains,
)
from ladrc_jax.errors import InputError
from ladrc_jax.gc_thresholds import fewer_collections

__all__ = [
    "EXIT_DIVERGED", "build_parser", "main", "run_demo", "run_simulate",
    # re-exported from cli_args and cli_files
    "ESO_HELP", "QUICK_ENV", "HelpFormatter", "Parser", "UsageError", "choices_epilog",
    "finite_float", "int_at_least", "nonneg_float", "nonzero_float", "out_options",
    "positive_float", "prepare_out", "scenario_epilog", "scenario_source", "sim_options",
    "PAPER_TABLES", "add_file_options", "arm_from_args", "gain_options", "gains_from_args",
    "gains_source", "load_gains_file", "reference_from_args", "start_gains",
]  # fmt: skip

EXIT_DIVERGED = 3


def _add_demo(sub) -> None:
    from ladrc_jax.scenarios import descriptions
    from ladrc_jax.study import DEMO_SCENARIOS

    p = sub.add_parser(
        "demo",
        help="reproduce the paper's simulation study (Table 1 gains)",
        description="Run nominal, payload, corner_steps and edge_steps with Table 1 LADRC and"
        " PID (ladrc_jax.paper_study); print a table, write DIR/metrics.json and, per scenario,"
        " tracking_<scenario>.png and error_<scenario>.png (docs/outputs.md).",
        epilog=choices_epilog(
            "scenarios", {k: v for k, v in descriptions().items() if k in DEMO_SCENARIOS}
        ),
    )
    out_options(p, "demo_out")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    sim_options(p)
    add_file_options(p, gains=True)
    p.set_defaults(func=run_demo)


def _add_simulate(sub) -> None:
    from ladrc_jax.scenarios import SCENARIOS

    p = sub.add_parser(
        "simulate",
        help="one rollout; prints metrics",
        description="Simulate one controller in one scenario on the default octagon and print"
        " its metrics (keys in docs/outputs.md). A diverged run prints null metrics with"
        f" diverged true and exits with status {EXIT_DIVERGED}.",
        epilog=scenario_epilog(),
    )
    gain_options(p)
    p.add_argument(
        "--scenario",
        type=scenario_source(SCENARIOS),
        default="nominal",
        metavar="NAME|FILE",
        help="operating conditions: one of "
        + ", ".join(SCENARIOS)
        + " (listed below) or a scenario file (TOML,"
        " docs/files.md)",
    )
    p.add_argument(
        "--payload",
        type=nonneg_float,
        metavar="KG",
        help="tip payload (kg); overrides the scenario's (default: the scenario's)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    sim_options(p)
    add_file_options(p)
    p.set_defaults(func=run_simulate)


def build_parser() -> Parser:
    parser = Parser(
        prog="ladrc-jax", description="Differentiable two-link arm under LADRC and PID (JAX)."
    )
    from ladrc_jax import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    _add_demo(sub)
    _add_simulate(sub)
    from ladrc_jax import cli_analyze, cli_identify

    cli_analyze.register(sub)
    cli_identify.register(sub)
    for ep in sorted(entry_points(group="ladrc_jax.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def _metric_lines(m: dict) -> str:
    """``key: value`` lines of a JSON-safe dict, values as in JSON (true, false, —)."""
    from ladrc_jax.io import text_value

    return "\n".join(f"{k:>18}: {text_value(v)}" for k, v in m.items())


def run_simulate(args) -> int:
    import ladrc_jax as lj
    from ladrc_jax.io import json_safe

    arm = arm_from_args(args)
    gains = gains_from_args(args)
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
    m = json_safe(
        {"controller": args.controller, "scenario": str(args.scenario), **lj.tracking_metrics(out)}
    )
    if m["diverged"]:
        print(
            f"ladrc-jax simulate: the simulation diverged at t = {m['diverged_time_s']:.3f} s"
            f" (a joint error beyond pi rad); its metrics are null, exit status"
            f" {EXIT_DIVERGED}",
            file=sys.stderr,
        )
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
    label = {"simulation": "Table 1", "experiment": "Table 3"}.get(
        str(args.gains), Path(args.gains).name
    )
    reference = None if args.plan is None else reference_from_args(args, arm, args.dt)
    study = paper_study(
        arm,
        {"LADRC": lad, "PID": pid},
        reference=reference,
        dt=args.dt,
        integrator=args.integrator,
        eso=args.eso,
        label=label,
        progress=True,
    )
    for fname, fig in study.figures.items():
        save_figure(fig, out / fname)
        plt.close(fig)
    config = {
        **study.config,
        "gains_source": str(args.gains),
        "plan_file": None if args.plan is None else str(args.plan),
    }
    write_json(out / "metrics.json", {"results": study.results, "config": config})
    if args.json:
        print(json.dumps(json_safe(study.results), allow_nan=False))
    else:
        print(study_table(study.results))
        print(
            f"\nwrote {out / 'metrics.json'} and {len(study.figures)} figures in {out}/"
            f" ({study.config['wall_time_s']:.1f} s)"
        )
    return 0


def main(argv=None) -> int:
    with fewer_collections():  # tracing and compiling: fewer full collections
        return _main(argv)


def _main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ladrc_jax.compile_cache import cli_cache_limit, cli_compilation_cache

    try:
        limit = cli_cache_limit()
    except InputError as exc:
        print(f"ladrc-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    cache = cli_compilation_cache()  # before the first compilation (README: compilation cache)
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
    finally:
        _prune(cache, limit)


def _prune(cache, limit: float) -> None:
    """Keep the cache directory within ``limit`` bytes (``compile_cache.cli_prune``); a
    directory that cannot be scanned or written is left as it is."""
    from ladrc_jax.compile_cache import cli_prune

    if cache is not None:
        try:
            cli_prune(cache, limit)
        except OSError:
            pass


if __name__ == "__main__":
    sys.exit(main())
