"""`ladrc-jax tune` subcommand (registered through the ladrc_jax.commands entry point).

Tunes LADRC (wc, wo, b0) or PID (kp, ki, kd) gains from the paper's Table 1 (or Table 3) on the
default objective of ``tuning.objective`` over a scenario set, compares with a search
baseline at the same rollout budget, evaluates the held-out scenarios and writes
``DIR/report.json`` and figures. The run is checkpointed in ``DIR/checkpoint.npz`` (every
``--checkpoint-every`` iterations and on Ctrl-C); ``--resume`` continues it.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

CHECKPOINT = "checkpoint.npz"
SEARCH_FACTOR = 1.5  # constrained search baseline: box x/÷ 1.5 around the feasible start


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
    p.add_argument("--iterations", type=int_at_least(1), default=200,
                   help="optimiser iterations (default: %(default)s)")
    p.add_argument("--lr", type=positive_float, default=0.05,
                   help="Adam learning rate in log-gain units (default: %(default)s)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="noise keys (seed + i) and baseline draws; held-out uses seed + 1000")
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
    p.add_argument("--mode", choices=("auto", "forward", "reverse"), default="forward",
                   help="gradient mode (default: %(default)s; auto times both once and keeps"
                   " the faster, so two runs may differ)")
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


def _side(objective, param, gains) -> dict:
    """Gains, objective and per-scenario figures (objective terms + tracking metrics)."""
    br = objective.breakdown(gains)
    metrics = objective.metrics(gains)
    scen = {name: {**br["scenarios"][name], **metrics[name]} for name in objective.names}
    return {"gains": param.gains_dict(gains), "objective": br["objective"], "scenarios": scen}


def _first_below(values, target):
    hit = np.nonzero(np.asarray(values) <= target)[0]
    return None if hit.size == 0 else int(hit[0])


def _drop(a: float, b: float):
    return None if not (np.isfinite(a) and np.isfinite(b) and a > 0) else 1.0 - b / a


def _preflight(args, out: Path, ckpt: Path) -> None:
    """Refusals that need no computation, before any: repeated scenarios, a checkpoint that
    cannot be resumed (schema, mode, iterations) or that a fresh run would replace, an
    output directory that cannot be written."""
    from ladrc_jax.cli import UsageError, prepare_out
    from ladrc_jax.errors import InputError
    from tuning.fit import check_fresh, check_resume
    from tuning.objective import check_unique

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
    """``tune``, with SIGTERM handled like Ctrl-C (the state is saved on both)."""
    from tuning.checkpoint import interrupt_on
    from tuning.progress import Progress

    t0 = time.perf_counter()
    with interrupt_on(), Progress(args.iterations, f"tune {args.controller}", t0=t0) as bar:
        return _run(args, bar, t0)


def _run(args, bar, t0) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import jax.numpy as jnp

    import ladrc_jax as lj
    from ladrc_jax.cli import UsageError
    from ladrc_jax.cli_files import arm_from_args, reference_from_args, start_gains
    from tuning import report as rp
    from tuning.baselines import grid_search, random_search
    from tuning.cache import memoised
    from tuning.constraints import ConstraintError, Constraints
    from tuning.fit import default_optimizer, fit, rollouts_to_reach
    from tuning.objective import TUNING_PLAN, ObjectiveConfig, make_heldout, make_objective
    from tuning.parameterization import check_start, default_limit, parameterization
    from tuning.pareto import effort_scales, pareto_front

    out = Path(args.out)
    ckpt = out / CHECKPOINT
    _preflight(args, out, ckpt)
    arm = arm_from_args(args)
    plan = TUNING_PLAN._replace(approach_time=args.approach_time,
                                segment_time=args.segment_time)
    config = ObjectiveConfig(loop=lj.LoopOptions(integrator=args.integrator, eso=args.eso),
                             reduce="max" if args.robust else "mean")
    constraints = None if args.no_constraints else Constraints(
        min_phase_margin_deg=args.min_phase_margin or None, max_ms=args.max_ms,
        min_gain_margin_up_db=args.min_gain_margin_up,
        min_gain_margin_down_db=args.min_gain_margin_down,
        max_noise_to_torque=args.max_noise_gain, b_uncertainty=args.robust or 1.0)

    def objectives():
        dt = 1e-3
        ref = reference_from_args(args, arm, dt,
                                  lambda: lj.octagon_reference(arm, dt=dt, plan=plan))
        obj = make_objective(arm, scenarios=args.scenarios, seed=args.seed, plan=plan,
                             config=config, dt=dt, constraints=constraints, reference=ref)
        return {"objective": obj, "heldout": make_heldout(obj, args.seed + 1000)}

    # repeated runs in one process reuse the objectives (and so their compiled programs)
    key = (type(arm)(*(None if x is None else np.asarray(x, float) for x in arm)),
           tuple(args.scenarios), args.seed, plan, config, constraints, str(args.plan))
    bar.stage("building the objective", quiet=True)
    cached = memoised("tune objectives", key, objectives)
    objective, heldout = cached["objective"], cached["heldout"]
    lad, pid = start_gains(args.gains)
    init = lad if args.controller == "ladrc" else pid
    def setup(kind, gains):
        if (kind, args.gains) not in cached:
            cached[(kind, args.gains)] = (parameterization(gains),
                                          default_limit(objective, kind))
        return cached[(kind, args.gains)]

    def feasible_start(kind, gains, param, limit):
        try:
            return check_start(param, limit, gains, args.on_unstable)
        except ConstraintError as e:
            raise UsageError(f"{kind}: {e}") from None

    bar.stage("checking the start against the loop constraints", quiet=True)
    param, limit = setup(args.controller, init)
    start = feasible_start(args.controller, init, param, limit)
    start = type(start)(*(jnp.asarray(f) for f in start))
    meta = {"controller": args.controller, "scenarios": list(objective.names), "lr": args.lr,
            "seed": args.seed, "gains": str(args.gains), "on_unstable": args.on_unstable,
            "armature": np.asarray(arm.armature, float).tolist(), "plan": plan._asdict(),
            "integrator": args.integrator, "eso": args.eso}

    def progress(i, info):
        g = param.to_gains(jnp.asarray(info["theta"][0]))
        bar.update(i, f"J={float(info['objective'][0]):.4g} {_gains_text(param, g)}")

    try:
        hist = fit(objective, start, default_optimizer(args.lr), args.iterations, param=param,
                   mode=args.mode, limit=limit, on_unstable="refuse", checkpoint=ckpt,
                   checkpoint_every=args.checkpoint_every, resume=args.resume,
                   callback=progress, meta=meta, stage=bar.stage)
    except KeyboardInterrupt as exc:
        bar.close()
        saved = (f"state saved in {ckpt}; continue with --resume" if ckpt.exists()
                 else "nothing saved (interrupted before the first checkpoint)")
        print(f"ladrc-jax tune: interrupted; {saved}", file=sys.stderr)
        return 128 + getattr(exc, "signum", 2)
    bar.update(hist.iterations)
    bar.close()
    t_fit = float(hist.wall_time_s[-1])
    final = hist.final_gains

    base = None
    if args.baseline != "none":
        search = random_search if args.baseline == "random" else grid_search
        kw = {"seed": args.seed} if args.baseline == "random" else {}
        # with loop constraints feasible designs are rare in the full box (about 1 in 4000
        # log-uniform draws; 1 in 10 within x/÷ 1.5 of the start): search that box instead
        sparam = param.around(start, SEARCH_FACTOR) if hasattr(limit, "constraints") else param
        base = search(objective, sparam, float(hist.rollouts[-1]), start=start, limit=limit,
                      **kw)

    front = None
    if args.pareto:
        steps = args.pareto_iterations or args.iterations
        front = pareto_front(objective, start, effort_scales(args.pareto), steps,
                             default_optimizer(args.lr), mode=hist.mode, limit=limit,
                             rollouts_per_grad=hist.rollouts_per_grad)

    pid_run = _compare_pid(args, objective, setup, feasible_start, pid) if (
        args.compare_pid and args.controller == "ladrc") else None

    initial_side = _side(objective, param, start)
    final_side = _side(objective, param, final)
    sim = dict(dt=objective.dt, options=objective.options)
    design = {"paper": rp.design_summary(arm, init, **sim),
              "final": rp.design_summary(arm, final, **sim)}
    h0, h1 = heldout.breakdown(start)["objective"], heldout.breakdown(final)["objective"]
    worst = int(np.argmax([initial_side["scenarios"][n]["objective"] for n in objective.names]))

    rfront = None
    if args.pareto and args.controller == "ladrc":
        from tuning.front import robustness_front

        named = {"Table 1 LADRC": init, "tuned LADRC": final}
        for k in range(len(front.scale)):
            named[f"front x{front.scale[k]:.2g}"] = type(final)(*(np.asarray(f)[k]
                                                                  for f in front.gains))
        if pid_run and "final" in pid_run:
            named["tuned PID"] = lj.PIDGains(**{k: np.asarray(v) for k, v in
                                                pid_run["final"]["gains"].items()})
        rfront = robustness_front(arm, args.front_designs, seed=args.seed, named=named,
                                  dt=objective.dt, options=objective.options)

    figures = {"objective.png": rp.objective_figure(hist, base, f"{args.controller}: objective"),
               "gains.png": rp.gains_figure(hist, f"{args.controller}: gains"),
               "tracking.png": rp.tracking_figure(
                   objective, start, final, worst,
                   f"{objective.names[worst]}: initial vs tuned {args.controller}")}
    if front is not None:
        figures["pareto.png"] = rp.pareto_figure(front)
    if rfront is not None:
        from tuning.front import front_figure

        figures["front.png"] = front_figure(rfront)
    fig_names = rp.write_figures(out, figures)

    report = {
        "controller": args.controller,
        "start": str(args.gains),
        "initial": initial_side,
        "final": final_side,
        "best": {"iteration": hist.best_index(), "objective": hist.best_objective,
                 "gains": param.gains_dict(hist.best_gains)},
        "objective_drop": _drop(initial_side["objective"], final_side["objective"]),
        "heldout": {"scenarios": list(heldout.names), "seed": args.seed + 1000,
                    "initial": h0, "final": h1, "drop": _drop(h0, h1)},
        "baseline": None if base is None else {
            "method": base.method, "best_objective": base.best_objective,
            "box": None if sparam is param else {"around_start_factor": SEARCH_FACTOR,
                                                 "lower": sparam.lower.tolist(),
                                                 "upper": sparam.upper.tolist()},
            "best_gains": param.gains_dict(base.best_gains),
            "rollouts": float(base.rollouts[-1]) if len(base.rollouts) else 0.0,
            "budget": base.budget, "candidates": int(len(base.objective)),
            "discarded_unstable": base.discarded,
            "gradient_better": bool(final_side["objective"] < base.best_objective)},
        "rollouts_to_match_baseline": None if base is None
        else rollouts_to_reach(hist, base.best_objective),
        "rollouts": float(hist.rollouts[-1]),
        "rollouts_per_gradient": hist.rollouts_per_grad,
        "iterations": hist.iterations,
        "accepted_steps": int(np.sum(hist.accepted[1:])),
        "rejected_steps": int(np.sum(~hist.accepted[1:])),
        "stop_reason": hist.stop_reason,
        "gradient_mode": hist.mode,
        "history": {"objective": hist.objective.tolist(), "rollouts": hist.rollouts.tolist(),
                    "grad_norm": hist.grad_norm.tolist(), "accepted": hist.accepted.tolist()},
        "iterations_to_half": _first_below(hist.objective, 0.5 * float(hist.objective[0])),
        "fit_time_s": t_fit,
        "iterations_per_s": hist.iterations / t_fit if t_fit > 0 else None,
        "pareto": None if front is None else {
            "effort_scale": front.scale.tolist(),
            "track_rms_m": front.track_rms_m.tolist(),
            "increment_rms_Nm": front.increment_rms_Nm.tolist(),
            "effort_rms_Nm": front.effort_rms_Nm.tolist(),
            "objective": front.objective.tolist(),
            "gains": {k: np.asarray(v).tolist() for k, v in front.gains._asdict().items()}},
        "stability": None if limit is None or hasattr(limit, "constraints") else {
            "rho_max": limit.rho_max, "eso": limit.eso,
            "initial_radius": limit.report(start).radius.tolist(),
            "final_radius": limit.report(final).radius.tolist()},
        "constraints": None if not hasattr(limit, "constraints") else {
            **limit.constraints.as_dict(), "rho_max": limit.rho_max,
            "tuning_envelope_points": int(len(limit.b)),
            "initial": _constraint_side(limit, start), "final": _constraint_side(limit, final)},
        "design": design,
        "robustness_front": None if rfront is None else _front_dict(rfront),
        "headline": _headline(design),
        "pid": pid_run,
        "config": {"scenarios": list(objective.names), "weights": objective.weights._asdict(),
                   "objective": dict(dataclasses.asdict(objective.config), dt=objective.dt),
                   "plan": objective.plan._asdict(), "n_steps": objective.n_steps,
                   "arm": {k: None if v is None else np.asarray(v, float).tolist()
                           for k, v in arm._asdict().items()},
                   "lr": args.lr, "seed": args.seed, "resumed": bool(args.resume),
                   "dtype": str(np.asarray(hist.theta).dtype)},
        "figures": fig_names,
    }
    report["gains_file"] = "gains.toml"  # the final gains; loads with --gains DIR/gains.toml
    report["wall_time_s"] = time.perf_counter() - t0
    lj.save_gains(out / "gains.toml", final, header=f"ladrc-jax tune: final {args.controller}"
                  f" gains (objective {final_side['objective']:.6g})")
    rp.write_report(out, report)
    if args.json:
        from ladrc_jax.io import json_safe

        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(_summary(report, out))
    return 0


def _constraint_side(limit, gains) -> dict:
    rep = limit.report(gains)
    import ladrc_jax as lj

    return {"feasible": rep.feasible, "barrier": float(limit.barrier(lj.as_arrays(gains))),
            "worst": {k: v.tolist() for k, v in rep.values.items()},
            "slack": {k: v.tolist() for k, v in rep.slack.items()}}


def _headline(design: dict) -> str:
    """Payload-case tracking (mm) and worst phase margin / Ms, paper gains -> tuned."""
    def part(d):
        m = d["margins"].values()
        pm = [x["phase_margin_deg"] for x in m]
        ms = [x["ms"] for x in m]
        rms = d["paper_scenarios"]["payload"]["rms_mm"]
        pm_s = "unstable" if None in pm else f"{min(pm):.1f} deg"
        ms_s = "—" if None in ms else f"{max(ms):.2f}"
        rms_s = "diverged" if rms is None else f"{rms:.3f} mm"
        return f"payload RMS {rms_s}, worst PM {pm_s}, worst Ms {ms_s}"

    return f"paper gains: {part(design['paper'])}; tuned: {part(design['final'])}"


def _compare_pid(args, objective, setup, feasible_start, pid_gains) -> dict:
    """Tune PID from the paper's gains on the same objective, constraints and budget."""
    from tuning.fit import default_optimizer, fit
    from tuning.report import design_summary

    param, limit = setup("pid", pid_gains)
    try:
        start = feasible_start("pid", pid_gains, param, limit)
    except Exception as e:  # noqa: BLE001 - reported, the LADRC run stands
        return {"error": str(e)}
    hist = fit(objective, start, default_optimizer(args.lr), args.iterations, param=param,
               mode=args.mode, limit=limit, on_unstable="refuse")
    final = hist.final_gains
    return {"final": _side(objective, param, final),
            "design": design_summary(objective.arm, final, dt=objective.dt,
                                     options=objective.options),
            "constraints": None if not hasattr(limit, "constraints")
            else _constraint_side(limit, final),
            "iterations": hist.iterations, "rollouts": float(hist.rollouts[-1])}


def _front_dict(f) -> dict:
    random = np.array([not n for n in f.names])
    t1 = f.names.index("Table 1 LADRC")
    track_all = random & np.all(f.rms_mm < f.rms_mm[t1][None], axis=1)
    return {
        "scenarios": ["nominal", "payload", "corner_steps", "edge_steps"],
        "random_designs": int(random.sum()),
        "stable_designs": int(np.sum(random & (f.inv_ms > 0))),
        "beat_table1_tracking_all_4": int(track_all.sum()),
        "max_inv_ms_of_those": float(np.max(f.inv_ms[track_all])) if track_all.any() else None,
        "beat_table1_tracking_all_4_and_inv_ms": int(np.sum(random & f.beats_reference)),
        "named": {n: {"rms_mm": f.rms_mm[i].tolist(), "inv_ms": float(f.inv_ms[i]),
                      "min_phase_margin_deg": float(f.pm_deg[i])}
                  for i, n in enumerate(f.names) if n},
        "nondominated": [{"rms_mm": f.rms_mm[i].tolist(), "inv_ms": float(f.inv_ms[i])}
                         for i in np.nonzero(f.pareto & random)[0]]}


def _fmt(x, spec=".4g"):
    from ladrc_jax.io import text_value

    return text_value(x, spec)


def _summary(r: dict, out: Path) -> str:
    from tuning import report as rp

    lines = [f"controller {r['controller']}: objective {_fmt(r['initial']['objective'])} ->"
             f" {_fmt(r['final']['objective'])} (drop {_fmt(r['objective_drop'], '.1%')})"
             f" in {r['iterations']} iterations, {_fmt(r['rollouts'], '.0f')} rollouts",
             f"held-out: {_fmt(r['heldout']['initial'])} -> {_fmt(r['heldout']['final'])}"
             f" (drop {_fmt(r['heldout']['drop'], '.1%')})"]
    b = r["baseline"]
    if b is not None:
        when = (f"gradient matched it after {_fmt(r['rollouts_to_match_baseline'], '.0f')}"
                " rollouts" if r["rollouts_to_match_baseline"] is not None else
                "gradient final " + ("below" if b["gradient_better"] else "above") + " it")
        lines.append(f"{b['method']} search, same budget: best {_fmt(b['best_objective'])}"
                     f" ({b['candidates']} candidates); {when}")
    lines.append(r["headline"])
    lines += rp.design_lines("paper gains", r["design"]["paper"])
    lines += rp.design_lines(f"tuned {r['controller']}", r["design"]["final"])
    if r.get("pid"):
        p = r["pid"]
        lines += ([f"tuned PID: {p['error']}"] if "error" in p else
                  [f"tuned PID objective {_fmt(p['final']['objective'])}"]
                  + rp.design_lines("tuned PID", p["design"]))
    g = r["final"]["gains"]
    lines.append("final gains: " + ", ".join(f"{k}={np.round(v, 3).tolist()}"
                                              for k, v in g.items() if k not in ("alpha", "tf")))
    lines.append(f"wrote {out / 'report.json'} and {len(r['figures'])} figures in {out}/"
                 f" ({r['wall_time_s']:.1f} s)")
    return "\n".join(lines)
