"""`ladrc-jax tune` subcommand (registered through the ladrc_jax.commands entry point).

Tunes LADRC (wc, wo, b0) or PID (kp, ki, kd) gains from the paper's Table 1 (or Table 3) on the
default objective of ``tuning.objective`` over a scenario set, compares with a search
baseline at the same rollout budget, evaluates the held-out scenarios and writes
``DIR/report.json`` and figures. The run is checkpointed in ``DIR/checkpoint.npz`` (every
``--checkpoint-every`` iterations and on Ctrl-C); ``--resume`` continues it.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

CHECKPOINT = "checkpoint.npz"


def register(subparsers) -> None:
    """Add the `tune` parser to the ladrc-jax command line."""
    from ladrc_jax.cli import (
        ESO_HELP,
        int_at_least,
        nonneg_float,
        out_options,
        positive_float,
        scenario_epilog,
    )
    from ladrc_jax.cli_files import add_file_options
    from ladrc_jax.loop import INTEGRATORS
    from ladrc_jax.observer import ESO_METHODS
    from tuning.objective import DEFAULT_SCENARIOS, TUNING_PLAN

    p = subparsers.add_parser(
        "tune", help="gradient-based tuning of LADRC / PID gains",
        description="Tune controller gains by gradient descent (optax) on a differentiable"
        " objective over a scenario set, compare with random or grid search at an equal"
        " rollout budget, and write DIR/report.json, DIR/checkpoint.npz and figures"
        " (docs/outputs.md). Every rollout of the set carries 0.1 mrad sensor noise.",
        epilog=scenario_epilog())
    p.add_argument("--controller", choices=("ladrc", "pid"), default="ladrc",
                   help="tune LADRC (wc, wo, b0) or PID (kp, ki, kd)")
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), metavar="SPEC",
                   help="scenario set: NAME or NAME@PAYLOAD_KG, NAME listed below (default:"
                   " %(default)s)")
    p.add_argument("--iterations", type=int_at_least(1), default=60,
                   help="optimiser iterations (default: %(default)s)")
    p.add_argument("--lr", type=positive_float, default=0.05,
                   help="Adam learning rate in log-gain units (default: %(default)s)")
    p.add_argument("--lr-patience", type=int_at_least(0), default=5, metavar="N",
                   help="the step size halves whenever N accepted iterations pass without"
                   " the objective falling by 0.1%% from its best, down to lr/50; 0 keeps"
                   " it at lr (default: %(default)s)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="noise keys (seed + i) and baseline draws; held-out uses seed + 1000")
    p.add_argument("--starts", type=int_at_least(1), default=1, metavar="N",
                   help="tune N starts at once (one batched program): the start and N - 1"
                   " drawn log-uniformly within x/÷ 2 of it (seed --seed), each kept"
                   " feasible; the best is reported, with the spread (default: %(default)s)")
    p.add_argument("--devices", type=int_at_least(1), default=None, metavar="D",
                   help="CPU devices (one core each) to split the --starts and --pareto"
                   " members over; D must divide them (default: the most, at most one per"
                   " core, that divide them; 1: one device)")
    p.add_argument("--baseline", choices=("random", "grid", "none"), default="random",
                   help="search baseline at the same rollout budget (default: %(default)s)")
    p.add_argument("--pareto", type=int_at_least(0), default=0, metavar="K",
                   help="also tune K members over effort weights x0.1..x10 (0: off)")
    p.add_argument("--pareto-iterations", type=int_at_least(1), default=None, metavar="N",
                   help="iterations of the Pareto run (default: --iterations)")
    p.add_argument("--front-designs", type=int_at_least(1), default=256, metavar="N",
                   help="with --pareto: random designs (x/÷ 3 around Table 1) on the tracking"
                   " vs envelope 1/Ms figure front.png (default: %(default)s)")
    add_file_options(p, gains=True)
    p.add_argument("--mode", choices=("auto", "forward", "reverse"), default="reverse",
                   help="gradient mode (default: %(default)s, every step checkpointed: 3x"
                   " faster per iteration than forward's 6 tangents for the default run; auto"
                   " times both once and keeps the faster, so two runs may differ)")
    c = p.add_argument_group(
        "loop constraints", "required over the operating envelope (theta2 along the tuning path"
        " x payload 0, 0.75, 1.5 kg and the set's) for every joint; enforced by a log barrier"
        " and by refusing infeasible steps (tuning.constraints)")
    c.add_argument("--min-phase-margin", type=nonneg_float, default=45.0, metavar="DEG",
                   help="minimum phase margin (deg) (default: %(default)s)")
    c.add_argument("--max-ms", type=positive_float, default=2.0, metavar="MS",
                   help="maximum peak sensitivity Ms = max|S| (default: %(default)s)")
    c.add_argument("--min-gain-margin-up", type=positive_float, default=None, metavar="DB",
                   help="minimum upper gain margin (dB) (default: none)")
    c.add_argument("--min-gain-margin-down", type=positive_float, default=None, metavar="DB",
                   help="minimum size of the lower gain margin (dB) (default: none)")
    c.add_argument("--max-noise-gain", type=positive_float, default=None, metavar="NM_PER_RAD",
                   help="maximum RMS torque per RMS sensor noise (N m/rad) (default: none)")
    c.add_argument("--no-constraints", action="store_true",
                   help="tune without loop constraints (stability limit only)")
    c.add_argument("--robust", type=positive_float, default=None, metavar="R",
                   help="robust mode: constraints also at b/R and b*R (b/b0 uncertainty), and"
                   " a smooth worst case over the scenario set instead of the mean")
    p.add_argument("--compare-pid", action="store_true",
                   help="also tune PID from Table 1 under the same constraints and report it")
    p.add_argument("--on-unstable", choices=("refuse", "project"), default="refuse",
                   help="a start outside the discrete stability region is refused or"
                   " projected back (default: %(default)s)")
    p.add_argument("--approach-time", type=positive_float, default=TUNING_PLAN.approach_time,
                   metavar="S", help="tuning path: approach leg duration (s) (default:"
                   " %(default)s)")
    p.add_argument("--segment-time", type=positive_float, default=TUNING_PLAN.segment_time,
                   metavar="S", help="tuning path: duration of each octagon edge (s) (default:"
                   " %(default)s; the paper's plan uses 1)")
    p.add_argument("--integrator", choices=INTEGRATORS, default="rk4", help="plant integrator")
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh",
                   help=ESO_HELP + "; it sets the stability limit too")
    p.add_argument("--armature", type=nonneg_float, nargs=2, metavar=("J1", "J2"),
                   default=None, help="reflected actuator inertia (kg m^2); 0 0 is the bare arm"
                   " (default: the armature that makes b = Table 1's b0 at theta2 = 90 deg)")
    p.add_argument("--checkpoint-every", type=int_at_least(1), default=10, metavar="N",
                   help="save the run state every N iterations (default: %(default)s)")
    out_options(p, "tune_out")
    p.add_argument("--resume", action="store_true",
                   help=f"continue from DIR/{CHECKPOINT} (in the existing --out)")
    p.add_argument("--json", action="store_true", help="print report.json to stdout")
    p.set_defaults(func=run, quick=quick)


def quick(args) -> None:
    """LADRC_JAX_QUICK: a 1.1 s path, 2 iterations, a 4-design front, Euler plant."""
    args.approach_time, args.segment_time = 0.3, 0.1
    args.iterations = min(args.iterations, 2)
    args.pareto_iterations = 1 if args.pareto else args.pareto_iterations
    args.front_designs = min(args.front_designs, 4)
    args.integrator = "euler"


def _gains_text(param, gains) -> str:
    parts = []
    for k, v in gains._asdict().items():
        if k in ("alpha", "tf"):
            continue
        v = np.asarray(v, float)
        parts.append(f"{k}=({v[0]:.4g},{v[1]:.4g})")
    return " ".join(parts)


def _host_devices(args) -> None:
    """One CPU device per core for batched members (``tuning.cache.row_shards``), set
    before JAX starts its backend; ``--devices`` that does not divide them is refused."""
    from ladrc_jax.cli import UsageError
    from ladrc_jax.xla_options import devices_for, host_devices

    rows = {"--starts": args.starts, "--pareto": args.pareto}
    rows = {k: n for k, n in rows.items() if n > 1}
    if args.devices is None:
        host_devices(devices_for(list(rows.values())))
        return
    for name, n in rows.items():
        if n % args.devices:
            raise UsageError(f"argument --devices: {args.devices} does not divide {name} {n}"
                             " (choose a divisor, or 1)")
    host_devices(args.devices)


def _preflight(args, out: Path, ckpt: Path) -> None:
    """Refusals that need no computation, before any: repeated scenarios, a checkpoint that
    cannot be resumed (schema, mode, iterations) or that a fresh run would replace, an
    output directory that cannot be written."""
    from ladrc_jax.cli import UsageError, prepare_out
    from ladrc_jax.errors import InputError
    from tuning.objective import check_unique
    from tuning.run_state import check_fresh, check_resume

    try:
        check_unique(args.scenarios)
    except InputError as exc:
        raise UsageError(f"argument --scenarios: {exc}") from None
    if args.resume:
        check_resume(ckpt, args.mode, args.iterations)
    else:
        check_fresh(ckpt, force=args.force)
    prepare_out(out, args.force, resume=args.resume)


def run(args) -> int:
    """``tune``, with SIGTERM handled like Ctrl-C (the state is saved on both); a signal whose
    exception was dropped (``checkpoint.interrupt_on``) ends the run at the next stage or
    iteration."""
    from tuning.checkpoint import interrupt_on
    from tuning.progress import Progress

    t0 = time.perf_counter()
    _host_devices(args)
    with (interrupt_on(signal.SIGTERM, signal.SIGINT),
          Progress(args.iterations, f"tune {args.controller}", t0=t0) as bar):
        try:
            return _run(args, bar, t0)
        except KeyboardInterrupt as exc:  # anywhere: building, tuning or reporting
            bar.close()
            ckpt = Path(args.out) / CHECKPOINT
            saved = (f"state saved in {ckpt}; continue with --resume" if ckpt.exists()
                     else "nothing saved (interrupted before the first checkpoint)")
            print(f"ladrc-jax tune: interrupted; {saved}", file=sys.stderr)
            return 128 + getattr(exc, "signum", 2)


def _run(args, bar, t0) -> int:
    import jax

    import ladrc_jax as lj
    from ladrc_jax.cli import UsageError
    from ladrc_jax.cli_files import arm_from_args, reference_from_args, start_gains
    from tuning import tune as tn
    from tuning import tune_report as tr
    from tuning.checkpoint import raise_if_interrupted
    from tuning.constraints import ConstraintError
    from tuning.objective import TUNING_PLAN, ObjectiveConfig

    out = Path(args.out)
    ckpt = out / CHECKPOINT
    _preflight(args, out, ckpt)

    def stage(text: str, quiet: bool = False) -> None:
        raise_if_interrupted()  # a Ctrl-C whose exception Python dropped ends the run here
        bar.stage(text, quiet=quiet)

    arm = arm_from_args(args)
    plan = TUNING_PLAN._replace(approach_time=args.approach_time,
                                segment_time=args.segment_time)
    stage("building the objective", quiet=True)
    problem = tn.make_problem(
        arm, args.scenarios, seed=args.seed, plan=plan, config=ObjectiveConfig(
            loop=lj.LoopOptions(integrator=args.integrator, eso=args.eso),
            reduce="max" if args.robust else "mean"),
        constraints=_constraints(args), source=args.plan,
        reference=lambda: reference_from_args(
            args, arm, 1e-3, lambda: lj.octagon_reference(arm, dt=1e-3, plan=plan)))
    lad, pid = start_gains(args.gains)
    init = lad if args.controller == "ladrc" else pid
    stage("checking the start against the loop constraints", quiet=True)
    try:
        start = tn.feasible_start(problem, args.controller, init, args.on_unstable, args.gains)
    except ConstraintError as e:
        raise UsageError(f"{args.controller}: {e}") from None
    meta = {"controller": args.controller, "scenarios": list(problem.objective.names),
            "lr": args.lr, "lr_patience": args.lr_patience, "seed": args.seed,
            "gains": str(args.gains), "on_unstable": args.on_unstable, "starts": args.starts,
            "armature": np.asarray(arm.armature, float).tolist(), "plan": plan._asdict(),
            "integrator": args.integrator, "eso": args.eso}

    to_gains = jax.jit(start.param.to_gains)  # one program for the display, not one per op

    def progress(i, info):
        raise_if_interrupted()  # within fit's loop: the state is saved
        b = int(np.argmin(np.asarray(info["objective"])))
        g = to_gains(np.asarray(info["theta"][b]))
        bar.update(i, f"J={float(info['objective'][b]):.4g} {_gains_text(start.param, g)}")

    hist, multi = tn.tune(problem, start, lr=args.lr, patience=_patience(args),
                          iterations=args.iterations, mode=args.mode, starts=args.starts,
                          seed=args.seed, checkpoint=ckpt,
                          checkpoint_every=args.checkpoint_every, resume=args.resume,
                          callback=progress, meta=meta, stage=stage)
    bar.update(hist.iterations)
    outcome = _outcome(args, arm, problem, start, init, pid, hist, multi, out, stage)
    stage("the report: held-out scenarios, constraints, figures of merit")
    report = tr.build_report(outcome)
    bar.close()
    report["gains_file"] = "gains.toml"  # the final gains; loads with --gains DIR/gains.toml
    report["wall_time_s"] = time.perf_counter() - t0
    from tuning.report import write_report

    lj.save_gains(out / "gains.toml", hist.final_gains, header=f"ladrc-jax tune: final"
                  f" {args.controller} gains (objective {report['final']['objective']:.6g})")
    write_report(out, report)
    if args.json:
        from ladrc_jax.io import json_safe

        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(tr.summary(report, out))
    return 0


def _patience(args):
    """``--lr-patience`` as ``tuning.fit.default_optimizer``'s ``patience`` (0: None)."""
    return args.lr_patience or None


def _constraints(args):
    from tuning.constraints import Constraints

    return None if args.no_constraints else Constraints(
        min_phase_margin_deg=args.min_phase_margin or None, max_ms=args.max_ms,
        min_gain_margin_up_db=args.min_gain_margin_up,
        min_gain_margin_down_db=args.min_gain_margin_down,
        max_noise_to_torque=args.max_noise_gain, b_uncertainty=args.robust or 1.0)


def _outcome(args, arm, problem, start, init, pid, hist, multi, out, stage):
    """Baseline, fronts, tuned PID, design summaries and figures of a finished fit;
    ``stage(text)`` names each as it begins (the progress display). Matplotlib is imported
    here, after the iterations, not before the first (0.5 s)."""
    import matplotlib

    matplotlib.use("Agg")
    from ladrc_jax.errors import InputError
    from tuning import report as rp
    from tuning import tune as tn
    from tuning.fit import default_optimizer
    from tuning.pareto import effort_scales, pareto_front
    from tuning.tune_report import Outcome

    objective, final = problem.objective, hist.final_gains
    if args.baseline != "none":
        stage(f"{args.baseline} search at the same cost, for comparison")
    try:
        base, sparam = tn.search_baseline(problem, start, args.baseline,
                                          float(hist.rollouts[-1]), args.seed)
        skipped = None
    except InputError as e:  # too few feasible designs in its box: the tuned result stands
        base, sparam, skipped = None, None, str(e)
    if args.pareto:
        stage(f"Pareto front of tracking and effort ({args.pareto} members)")
    front = None if not args.pareto else pareto_front(
        objective, start.gains, effort_scales(args.pareto),
        args.pareto_iterations or args.iterations,
        default_optimizer(args.lr, patience=_patience(args)),
        mode=hist.mode, limit=start.limit, rollouts_per_grad=hist.rollouts_per_grad)
    compare_pid = args.compare_pid and args.controller == "ladrc"
    if compare_pid:
        stage("tuning PID on the same objective, for comparison")
    pid_run = tn.tune_pid(problem, pid, lr=args.lr, patience=_patience(args),
                          iterations=args.iterations, mode=args.mode,
                          source=args.gains) if compare_pid else None
    stage("design summaries: envelope margins and the paper's scenarios")
    sim = dict(dt=objective.dt, options=objective.options)
    design = {"paper": rp.design_summary(arm, init, **sim),
              "final": rp.design_summary(arm, final, **sim)}
    rfront = _robustness_front(args, arm, objective, init, final, front, pid_run, stage)
    stage("figures")
    worst = int(np.argmax([objective.breakdown(start.gains)["scenarios"][n]["objective"]
                           for n in objective.names]))
    figures = {"objective.png": rp.objective_figure(hist, base, f"{args.controller}: objective"),
               "gains.png": rp.gains_figure(hist, f"{args.controller}: gains"),
               "tracking.png": rp.tracking_figure(
                   objective, start.gains, final, worst,
                   f"{objective.names[worst]}: initial vs tuned {args.controller}")}
    if front is not None:
        figures["pareto.png"] = rp.pareto_figure(front)
    if rfront is not None:
        from tuning.front import front_figure

        figures["front.png"] = front_figure(rfront)
    return Outcome(args.controller, str(args.gains), args.lr, args.seed, bool(args.resume),
                   arm, problem, start, hist, multi, base, sparam, front, rfront, pid_run,
                   design, rp.write_figures(out, figures), skipped, _patience(args))


def _robustness_front(args, arm, objective, init, final, front, pid_run, stage):
    """With --pareto and LADRC: random designs vs the named ones on the 1/Ms front."""
    if not (args.pareto and args.controller == "ladrc"):
        return None
    stage(f"robustness front ({args.front_designs} random designs)")
    import ladrc_jax as lj
    from tuning.front import robustness_front

    named = {"Table 1 LADRC": init, "tuned LADRC": final}
    for k in range(len(front.scale)):
        named[f"front x{front.scale[k]:.2g}"] = type(final)(*(np.asarray(f)[k]
                                                              for f in front.gains))
    if pid_run and "final" in pid_run:
        named["tuned PID"] = lj.PIDGains(**{k: np.asarray(v) for k, v in
                                            pid_run["final"]["gains"].items()})
    return robustness_front(arm, args.front_designs, seed=args.seed, named=named,
                            dt=objective.dt, options=objective.options)
