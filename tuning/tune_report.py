"""``report.json`` and the printed summary of a tuning run (``tuning.tune``'s results).

``build_report(outcome)`` assembles the report (docs/outputs.md lists every key) from an
``Outcome``; ``summary(report, out)`` is the text ``ladrc-jax tune`` prints.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tuning.fit import rollouts_to_reach
from tuning.tune import SEARCH_FACTOR

__all__ = ["Outcome", "build_report", "summary", "side", "constraint_side"]


class Outcome(NamedTuple):
    """What a tuning run produced (``build_report``'s input).

    Attributes
    ----------
    controller : "ladrc" or "pid".  source : the start gains' source (table or file).
    lr, seed, resumed : run settings.  arm : nominal ``ArmParams``.
    problem : ``tuning.tune.Problem``.  start : ``tuning.tune.Start`` (feasible start).
    hist : ``History`` of the (best) start.  multistart : ``MultiStart`` or None.
    base, sparam : search baseline and its box (None).  front, rfront : Pareto and
    robustness fronts (None).  pid : tuned-PID dict (None).  design : {"paper", "final"}.
    figures : names of the figures written.  baseline_skipped : why the requested search
    baseline could not run (None: it ran, or none was requested).  lr_patience : accepted
    iterations without progress before the step size halves (None: constant;
    ``tuning.fit.default_optimizer``).
    """

    controller: str
    source: str
    lr: float
    seed: int
    resumed: bool
    arm: Any
    problem: Any
    start: Any
    hist: Any
    multistart: Any
    base: Any
    sparam: Any
    front: Any
    rfront: Any
    pid: Any
    design: dict
    figures: list
    baseline_skipped: str | None = None
    lr_patience: int | None = None


def side(objective, param, gains) -> dict:
    """Gains, objective and per-scenario figures (objective terms + tracking metrics)."""
    br = objective.breakdown(gains)
    metrics = objective.metrics(gains)
    scen = {name: {**br["scenarios"][name], **metrics[name]} for name in objective.names}
    return {"gains": param.gains_dict(gains), "objective": br["objective"], "scenarios": scen}


def first_below(values, target):
    hit = np.nonzero(np.asarray(values) <= target)[0]
    return None if hit.size == 0 else int(hit[0])


def drop(a: float, b: float):
    return None if not (np.isfinite(a) and np.isfinite(b) and a > 0) else 1.0 - b / a


def constraint_side(limit, gains) -> dict:
    rep = limit.report(gains)
    return {
        "feasible": rep.feasible,
        "barrier": limit.barrier_value(gains),
        "worst": {k: v.tolist() for k, v in rep.values.items()},
        "slack": {k: v.tolist() for k, v in rep.slack.items()},
    }


def headline(design: dict) -> str:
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


def build_report(o: Outcome) -> dict:
    """The report dict of a run (without ``gains_file`` and ``wall_time_s``)."""
    objective, heldout, hist = o.problem.objective, o.problem.heldout, o.hist
    param, limit, start = o.start.param, o.start.limit, o.start.gains
    base, sparam, front, rfront, design, arm = (
        o.base,
        o.sparam,
        o.front,
        o.rfront,
        o.design,
        o.arm,
    )
    final = hist.final_gains
    initial_side, final_side = side(objective, param, start), side(objective, param, final)
    h0, h1 = heldout.breakdown(start)["objective"], heldout.breakdown(final)["objective"]
    t_fit = float(hist.wall_time_s[-1])
    pid_run, fig_names = o.pid, o.figures
    report = {
        "controller": o.controller,
        "start": o.source,
        "initial": initial_side,
        "final": final_side,
        "best": {
            "iteration": hist.best_index(),
            "objective": hist.best_objective,
            "gains": param.gains_dict(hist.best_gains),
        },
        "objective_drop": drop(initial_side["objective"], final_side["objective"]),
        "heldout": {
            "scenarios": list(o.problem.heldout.names),
            "seed": o.seed + 1000,
            "initial": h0,
            "final": h1,
            "drop": drop(h0, h1),
        },
        "baseline": None
        if base is None
        else {
            "method": base.method,
            "best_objective": base.best_objective,
            "box": None
            if sparam is param
            else {
                "around_start_factor": SEARCH_FACTOR,
                "lower": sparam.lower.tolist(),
                "upper": sparam.upper.tolist(),
            },
            "best_gains": param.gains_dict(base.best_gains),
            "rollouts": float(base.rollouts[-1]) if len(base.rollouts) else 0.0,
            "budget": base.budget,
            "candidates": int(len(base.objective)),
            "discarded_unstable": base.discarded,
            "gradient_better": bool(final_side["objective"] < base.best_objective),
        },
        "baseline_skipped": o.baseline_skipped,
        "rollouts_to_match_baseline": None
        if base is None
        else rollouts_to_reach(hist, base.best_objective),
        "rollouts": float(hist.rollouts[-1]),
        "rollouts_per_gradient": hist.rollouts_per_grad,
        "iterations": hist.iterations,
        "accepted_steps": int(np.sum(hist.accepted[1:])),
        "rejected_steps": int(np.sum(~hist.accepted[1:])),
        "stop_reason": hist.stop_reason,
        "gradient_mode": hist.mode,
        "history": {
            "objective": hist.objective.tolist(),
            "rollouts": hist.rollouts.tolist(),
            "grad_norm": hist.grad_norm.tolist(),
            "accepted": hist.accepted.tolist(),
        },
        "iterations_to_half": first_below(hist.objective, 0.5 * float(hist.objective[0])),
        "fit_time_s": t_fit,
        "iterations_per_s": hist.iterations / t_fit if t_fit > 0 else None,
        "pareto": None
        if front is None
        else {
            "effort_scale": front.scale.tolist(),
            "track_rms_m": front.track_rms_m.tolist(),
            "increment_rms_Nm": front.increment_rms_Nm.tolist(),
            "effort_rms_Nm": front.effort_rms_Nm.tolist(),
            "objective": front.objective.tolist(),
            "gains": {k: np.asarray(v).tolist() for k, v in front.gains._asdict().items()},
        },
        "stability": None
        if limit is None or hasattr(limit, "constraints")
        else {
            "rho_max": limit.rho_max,
            "eso": limit.eso,
            "initial_radius": limit.report(start).radius.tolist(),
            "final_radius": limit.report(final).radius.tolist(),
        },
        "constraints": None
        if not hasattr(limit, "constraints")
        else {
            **limit.constraints.as_dict(),
            "rho_max": limit.rho_max,
            "tuning_envelope_points": int(len(limit.b)),
            "initial": constraint_side(limit, start),
            "final": constraint_side(limit, final),
        },
        "design": design,
        "robustness_front": None if rfront is None else front_dict(rfront),
        "headline": headline(design),
        "pid": pid_run,
        "config": {
            "scenarios": list(objective.names),
            "weights": objective.weights._asdict(),
            "objective": dict(dataclasses.asdict(objective.config), dt=objective.dt),
            "plan": objective.plan._asdict(),
            "n_steps": objective.n_steps,
            "arm": {
                k: None if v is None else np.asarray(v, float).tolist()
                for k, v in arm._asdict().items()
            },
            "lr": o.lr,
            "lr_patience": o.lr_patience,
            "seed": o.seed,
            "resumed": bool(o.resumed),
            "dtype": str(np.asarray(hist.theta).dtype),
        },
        "figures": fig_names,
    }
    report["starts"] = (
        None
        if o.multistart is None
        else {
            **o.multistart.as_dict(),
            "rollouts_per_start": float(hist.rollouts[-1]),
            "rollouts_total": float(hist.rollouts[-1]) * len(o.multistart.final),
        }
    )
    return report


def front_dict(f) -> dict:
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
        "named": {
            n: {
                "rms_mm": f.rms_mm[i].tolist(),
                "inv_ms": float(f.inv_ms[i]),
                "min_phase_margin_deg": float(f.pm_deg[i]),
            }
            for i, n in enumerate(f.names)
            if n
        },
        "nondominated": [
            {"rms_mm": f.rms_mm[i].tolist(), "inv_ms": float(f.inv_ms[i])}
            for i in np.nonzero(f.pareto & random)[0]
        ],
    }


def fmt(x, spec=".4g"):
    from ladrc_jax.io import text_value

    return text_value(x, spec)


def summary(r: dict, out: Path) -> str:
    from tuning import report as rp

    lines = [
        f"controller {r['controller']}: objective {fmt(r['initial']['objective'])} ->"
        f" {fmt(r['final']['objective'])} (drop {fmt(r['objective_drop'], '.1%')})"
        f" in {r['iterations']} iterations, {fmt(r['rollouts'], '.0f')} rollouts",
        f"held-out: {fmt(r['heldout']['initial'])} -> {fmt(r['heldout']['final'])}"
        f" (drop {fmt(r['heldout']['drop'], '.1%')})",
    ]
    b = r["baseline"]
    if b is not None:
        when = (
            f"gradient matched it after {fmt(r['rollouts_to_match_baseline'], '.0f')} rollouts"
            if r["rollouts_to_match_baseline"] is not None
            else "gradient final " + ("below" if b["gradient_better"] else "above") + " it"
        )
        lines.append(
            f"{b['method']} search, same budget: best {fmt(b['best_objective'])}"
            f" ({b['candidates']} candidates); {when}"
        )
    if r.get("baseline_skipped"):
        lines.append(f"search baseline skipped: {r['baseline_skipped']}")
    ms = r.get("starts")
    if ms:
        lines.append(
            f"{ms['n']} starts (x/÷ {ms['spread_factor']:g} around the start): best"
            f" {fmt(ms['best_objective'])} (start {ms['best_start']}), median"
            f" {fmt(ms['median_objective'])}, worst {fmt(ms['worst_objective'])};"
            f" {ms['in_best_basin']}/{ms['n']} end in the best basin, the default"
            f" start {'does' if ms['default_in_best_basin'] else 'does not'}"
        )
    lines.append(r["headline"])
    lines += rp.design_lines("paper gains", r["design"]["paper"])
    lines += rp.design_lines(f"tuned {r['controller']}", r["design"]["final"])
    if r.get("pid"):
        p = r["pid"]
        lines += (
            [f"tuned PID: {p['error']}"]
            if "error" in p
            else [f"tuned PID objective {fmt(p['final']['objective'])}"]
            + rp.design_lines("tuned PID", p["design"])
        )
    g = r["final"]["gains"]
    lines.append(
        "final gains: "
        + ", ".join(
            f"{k}={np.round(v, 3).tolist()}" for k, v in g.items() if k not in ("alpha", "tf")
        )
    )
    lines.append(
        f"wrote {out / 'report.json'} and {len(r['figures'])} figures in {out}/"
        f" ({r['wall_time_s']:.1f} s)"
    )
    return "\n".join(lines)
