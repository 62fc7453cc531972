"""Figures and ``report.json`` of a tuning run.

Figures (PNG, written atomically by ``ladrc_jax.io.save_figure``):

- ``objective.png``: objective against cumulative rollouts (bottom axis) and iterations
  (top axis), with the search baseline's best-so-far on the same rollout axis;
- ``gains.png``: every gain against iteration, one panel per field, both joints;
- ``tracking.png``: tracking errors, torques and the observer's error (``ladrc_jax.plots``)
  with the initial and the tuned gains in the scenario whose initial objective is the
  largest, its payload and sensor noise named in the title;
- ``pareto.png``: the tracking-vs-effort front, when one was computed.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ladrc_jax.io import save_figure, write_json

FIELD_LABELS = {"wc": "wc (rad/s)", "wo": "wo (rad/s)", "b0": "b0 (rad/s^2/(N m))",
                "kp": "kp (N m/rad)", "ki": "ki (N m/(rad s))", "kd": "kd (N m s/rad)"}


def objective_figure(history, baseline=None, title: str = ""):
    """Objective vs rollouts (and iterations) with the baseline's best-so-far.

    Parameters
    ----------
    history : ``tuning.fit.History`` (single run).
    baseline : ``tuning.baselines.SearchResult`` or None.
    """
    fig, ax = plt.subplots(figsize=(8, 4.2), layout="constrained")
    r = np.asarray(history.rollouts, float)
    obj = np.asarray(history.objective, float)
    ax.plot(r, obj, color="tab:red", lw=1.2, label=f"gradient ({history.mode} mode)")
    ax.plot(r, np.minimum.accumulate(obj), color="tab:red", lw=0.8, ls="--",
            label="gradient, best so far")
    if baseline is not None and len(baseline.objective):
        ax.step(baseline.rollouts, baseline.best_so_far, where="post", color="tab:blue",
                lw=1.2, label=f"{baseline.method} search, best so far")
    ax.set_yscale("log")
    ax.set_xlabel("cumulative cost (forward rollouts)")
    ax.set_ylabel("objective")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    rpg = float(history.rollouts_per_grad)
    if rpg > 0 and len(r):
        r0 = float(r[0])
        top = ax.secondary_xaxis("top", functions=(lambda x: (x - r0) / rpg,
                                                   lambda i: i * rpg + r0))
        top.set_xlabel("iteration")
    ax.set_title(title)
    return fig


def gains_figure(history, title: str = ""):
    """Each gain field against iteration (log scale), joints 1 and 2."""
    fields = [f for f in history.gains._fields if f not in ("alpha", "tf")]
    fig, axes = plt.subplots(1, len(fields), figsize=(4 * len(fields), 3.4),
                             layout="constrained")
    it = np.arange(history.objective.shape[0])
    for ax, f in zip(np.atleast_1d(axes), fields, strict=True):
        v = np.asarray(getattr(history.gains, f), float)
        for j in range(v.shape[-1]):
            ax.plot(it, v[:, j], lw=1.2, label=f"joint {j + 1}")
        ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel(FIELD_LABELS.get(f, f))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def tracking_figure(objective, initial, final, scenario_index: int, title: str = ""):
    """Tracking before/after on one scenario of ``objective`` (``ladrc_jax.plots``)."""
    from ladrc_jax.plots import tracking_figure as tf
    from ladrc_jax.scenarios import describe

    s = objective.scenario(scenario_index)
    runs = {"initial": objective.simulate(initial, scenario_index),
            "tuned": objective.simulate(final, scenario_index)}
    plan = objective.plan
    where = (f"{describe(s)}; tuning path {plan.duration():g} s"
             f" ({plan.segment_time:g} s edges)")
    return tf(runs, f"{title}\n{where}" if title else where)


def pareto_figure(front, title: str = ""):
    """RMS torque increment against RMS tracking error of each member of a Pareto front."""
    fig, ax = plt.subplots(figsize=(6, 4.2), layout="constrained")
    x = np.asarray(front.track_rms_m) * 1e3
    y = np.asarray(front.increment_rms_Nm)
    ok = np.isfinite(x) & np.isfinite(y)
    order = np.argsort(x[ok])
    ax.plot(x[ok][order], y[ok][order], "o-", color="tab:purple")
    for xi, yi, s in zip(x[ok], y[ok], np.asarray(front.scale)[ok], strict=True):
        ax.annotate(f"x{s:.2g}", (xi, yi), textcoords="offset points", xytext=(4, 4),
                    fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("RMS Cartesian error, mean over scenarios (mm)")
    ax.set_ylabel("RMS torque increment (N m / sample)")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title or "tracking vs effort (labels: effort-weight multiplier)")
    return fig


def write_figures(out: Path, figures: dict) -> list:
    """Save {filename: Figure} into ``out``; returns the file names."""
    names = []
    for name, fig in figures.items():
        save_figure(fig, Path(out) / name)
        plt.close(fig)
        names.append(name)
    return names


def write_report(out: Path, report: dict) -> Path:
    """Write ``report`` as ``out/report.json`` (strict JSON, atomically)."""
    return write_json(Path(out) / "report.json", report)


# ------------------------------------------------------------------------------------------
# what an engineer reads: margins over the envelope and tracking in the paper's scenarios

PAPER_SCENARIOS = ("nominal", "payload", "corner_steps", "edge_steps")
_MARGIN_KEYS = ("phase_margin_deg", "ms", "gain_margin_up_db", "gain_margin_down_db",
                "delay_margin_s", "noise_to_torque")


def _envelope_fn(arm, dt, eso, plant):
    """(envelope, gains -> envelope_margins) on the analysis envelope of ``arm``: the
    envelope kept per arm, the program per setting, its traced program on disk
    (``tuning.cache.memoised_program``). The envelope's input gains are the program's
    argument (``ladrc_jax.program_args``), so another arm with the same envelope shape
    reuses the compiled program."""
    import jax

    from ladrc_jax import margins as mg
    from ladrc_jax.program_args import Argument
    from tuning.cache import memoised, memoised_program

    tree = jax.tree_util.tree_structure(mg.Margins(*(0,) * len(mg.Margins._fields)))
    arm = type(arm)(*(None if x is None else np.asarray(x, float) for x in arm))
    env = memoised("design envelope points", arm, lambda: mg.envelope(arm))
    b = Argument(np.asarray(env.b, float))

    def make():
        return lambda g: mg.envelope_margins(g, env._replace(b=b.get()), dt, eso, plant)

    return env, memoised_program("design envelope", (b, float(dt), eso, plant), make, tree)


def design_summary(arm, gains, *, dt: float = 1e-3, options=None) -> dict:
    """Worst loop margins per joint over the analysis envelope (theta2 along the default
    octagon x payload 0 / 0.75 / 1.5 kg, ``ladrc_jax.margins``), tracking in the paper's four
    scenarios (default plan, no noise: as ``ladrc-jax demo``) in mm, and wo/wc, at control
    period ``dt`` (s) under ``options`` (``ladrc_jax.LoopOptions``, default RK4 and ZOH).

    Returns
    -------
    {"margins": {"joint1": {...}, "joint2": {...}}, "paper_scenarios": {name: {"rms_mm",
    "max_mm", "torque_rms_Nm", "diverged"}}, "wo_over_wc": [..] or None}
    """
    import ladrc_jax as lj
    from ladrc_jax import margins as mg
    from ladrc_jax.theory import input_gain_range

    options = lj.LoopOptions() if options is None else options
    g = lj.as_arrays(type(gains)(*(np.asarray(f, float) for f in gains)))
    env, fn = _envelope_fn(arm, dt, options.eso, options.plant)
    worst = mg.worst_case(fn(g))
    margins = {}
    for j in range(2):
        stable = bool(worst["stable"][j])
        row = {"stable": stable}
        for k in _MARGIN_KEYS:
            v = float(worst[k][j])
            row[k] = v if stable and np.isfinite(v) else None
        pi, ti = worst["argworst"]["phase_margin_deg"][j]
        row["worst_phase_margin_at"] = {"payload_kg": float(env.payload[pi]),
                                        "theta2_rad": float(env.theta2[ti])}
        margins[f"joint{j + 1}"] = row
    ref = lj.octagon_reference(arm, dt=dt)
    paper = {}
    for name in PAPER_SCENARIOS:
        m = lj.tracking_metrics(lj.simulate(arm, g, ref, lj.scenario(name), options=options))
        div = bool(m["diverged"])
        paper[name] = {"rms_mm": None if div else 1e3 * m["rms_error_m"],
                       "max_mm": None if div else 1e3 * m["max_error_m"],
                       "torque_rms_Nm": None if div else m["rms_torque_Nm"], "diverged": div}
    ratio = (np.asarray(g.wo) / np.asarray(g.wc)).tolist() if isinstance(
        g, lj.LADRCGains) else None
    return {"margins": margins, "paper_scenarios": paper, "wo_over_wc": ratio,
            "b_range": input_gain_range(arm)}


def design_lines(label: str, d: dict) -> list:
    """Printed summary of ``design_summary``: tracking per paper scenario, worst margins."""
    def f(x, spec):
        return "—" if x is None else format(x, spec)

    track = ", ".join(f"{n} {f(v['rms_mm'], '.3f')}/{f(v['max_mm'], '.2f')}"
                      for n, v in d["paper_scenarios"].items())
    lines = [f"{label}: tracking RMS/max (mm) {track}"]
    for j, m in d["margins"].items():
        dm = None if m["delay_margin_s"] is None else 1e3 * m["delay_margin_s"]
        lines.append(f"  {j}: PM {f(m['phase_margin_deg'], '.1f')} deg, Ms"
                     f" {f(m['ms'], '.2f')}, GM {f(m['gain_margin_up_db'], '.1f')} /"
                     f" {f(m['gain_margin_down_db'], '.1f')} dB, delay margin"
                     f" {f(dm, '.2f')}"
                     f" ms, noise->torque {f(m['noise_to_torque'], '.0f')} N m/rad")
    if d.get("b_range") is not None:
        lines.append("  arm b(theta2) over theta2 in [-pi, pi]: " + ", ".join(
            f"joint {j + 1} {lo:.2f} .. {hi:.2f}" for j, (lo, hi) in enumerate(d["b_range"]))
            + " rad/s^2/(N m)")
    if d["wo_over_wc"] is not None:
        lines.append("  wo/wc " + ", ".join(f"{r:.1f}" for r in d["wo_over_wc"]))
    return lines
