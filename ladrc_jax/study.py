"""The paper's simulation study in one call: Table 1 LADRC and PID in its four scenarios.

``paper_study()`` returns the metrics table as data and the figures as matplotlib Figures;
``ladrc-jax demo`` is this function plus writing ``metrics.json`` and the PNGs. The paper's
figures it corresponds to: Figure 5 (the 1.5 kg payload), Figure 6 (tracking with the
disturbance pulses at the corners (a, c) and at the edges (b, d)) and Figure 7 (the tracking
errors of the same runs).
"""

from __future__ import annotations

import sys
import time
from typing import NamedTuple

import numpy as np

from ladrc_jax import scenarios as sc
from ladrc_jax.io import text_value
from ladrc_jax.metrics import tracking_metrics
from ladrc_jax.params import ArmParams, paper_gains
from ladrc_jax.planner import OctagonPlan, octagon_reference
from ladrc_jax.reference import Reference
from ladrc_jax.rollout import simulate

DEMO_SCENARIOS = ("nominal", "payload", "corner_steps", "edge_steps")
START_WINDOW_S = 0.2  # the singular-start escape is over by then (docs/model.md)
# the paper's figure each scenario's tracking / error figure corresponds to
PAPER_FIGURES = {
    "payload": ("Fig. 5", None),
    "corner_steps": ("Fig. 6 (a, c)", "Fig. 7 (a, c)"),
    "edge_steps": ("Fig. 6 (b, d)", "Fig. 7 (b, d)"),
}
TABLE_COLUMNS = (
    ("rms (mm)", "rms_error_m", 1e3),
    ("max (mm)", "max_error_m", 1e3),
    ("max>0.2s", "max_error_after_start_m", 1e3),
    ("rms x", "rms_x_m", 1e3),
    ("rms y", "rms_y_m", 1e3),
    ("rms u (Nm)", "rms_torque_Nm", 1.0),
)


class Study(NamedTuple):
    """Result of ``paper_study``.

    Attributes
    ----------
    results : {scenario: {controller: metrics}}, the metrics of ``tracking_metrics``
        (SI units; a diverged run has ``inf`` error metrics and ``diverged`` True) and
        ``max_error_start_m`` / ``max_error_after_start_m``, the max Cartesian error (m)
        before and after ``START_WINDOW_S`` (None if diverged).
    figures : {file name: matplotlib Figure}: ``tracking_<scenario>.png`` and
        ``error_<scenario>.png`` per scenario ({} with ``figures=False``).
    config : the settings of the study (gains, dt, integrator, eso, arm, plan,
        scenario descriptions, wall time in s).
    """

    results: dict
    figures: dict
    config: dict


def paper_study(
    arm: ArmParams | None = None,
    controllers: dict | None = None,
    *,
    plan: OctagonPlan = OctagonPlan(),
    reference: Reference | None = None,
    dt: float = 1e-3,
    integrator: str = "rk4",
    eso: str = "zoh",
    scenarios=DEMO_SCENARIOS,
    figures: bool = True,
    label: str = "Table 1",
    progress: bool = False,
) -> Study:
    """Simulate each controller in each scenario; the metrics table and its figures.

    Parameters
    ----------
    arm : the arm (default ``ArmParams()``).
    controllers : {label: gains} (default Table 1: {"LADRC": ..., "PID": ...}).
    plan : the octagon's geometry and timing (the pulse times follow it).
    reference : the reference to track (default: ``octagon_reference(arm, dt, plan=plan)``);
        e.g. a plan file's (``load_plan``); the pulses stay at ``plan``'s times.
    dt : control period (s).  integrator, eso : as in ``simulate``.
    scenarios : names from ``SCENARIOS``.
    figures : also draw the figures (matplotlib).
    label : what the gains are, for the figure titles (e.g. "Table 3").
    progress : a progress bar on stderr (tqdm).

    Returns
    -------
    Study(results, figures, config).
    """
    t0 = time.perf_counter()
    arm = ArmParams() if arm is None else arm
    if controllers is None:
        lad, pid = paper_gains("simulation")
        controllers = {"LADRC": lad, "PID": pid}
    ref = octagon_reference(arm, dt=dt, plan=plan) if reference is None else reference
    names = tuple(scenarios)
    if progress:
        from tqdm import tqdm

        names = tqdm(names, desc="study", unit="scenario", file=sys.stderr, disable=None)
    results, figs, described = {}, {}, {}
    for name in names:
        scen = sc.scenario(name, plan=plan)
        described[name] = sc.describe(scen)
        runs = {
            k: simulate(arm, g, ref, scen, dt=dt, integrator=integrator, eso=eso)
            for k, g in controllers.items()
        }
        results[name] = {
            k: {**tracking_metrics(out), **start_split(out)} for k, out in runs.items()
        }
        if figures:
            figs.update(
                _figures(
                    name,
                    described[name],
                    runs,
                    f"{label} " + " vs ".join(runs),
                    f"{integrator.upper()} plant, {eso} observer, T = {dt * 1e3:g} ms",
                )
            )
    config = {
        "gains": {k: g._asdict() for k, g in controllers.items()},
        "dt": dt,
        "integrator": integrator,
        "eso": eso,
        "arm": arm._asdict(),
        "plan": plan._asdict(),
        "scenarios": described,
        "wall_time_s": time.perf_counter() - t0,
    }
    return Study(results, figs, config)


def start_split(out) -> dict:
    """Max Cartesian error (m) in the first ``START_WINDOW_S`` and after it (None if the run
    diverged), so that a table shows whether the start sets the maximum."""
    if bool(out.diverged):
        return {"max_error_start_m": None, "max_error_after_start_m": None}
    e = np.linalg.norm(np.asarray(out.x) - np.asarray(out.x_ref), axis=-1)
    first = np.asarray(out.t) < START_WINDOW_S
    return {
        "max_error_start_m": float(e[first].max()),
        "max_error_after_start_m": float(e[~first].max()),
    }


def _figures(name, described, runs, who, setting) -> dict:
    from ladrc_jax.plots import error_figure, tracking_figure

    cf_track, cf_err = (
        f" (cf. the paper's {c})" if c else "" for c in PAPER_FIGURES.get(name, (None, None))
    )
    head = f"scenario {name}: {described}"
    return {
        f"tracking_{name}.png": tracking_figure(runs, f"{head}\n{who}, {setting}{cf_track}"),
        f"error_{name}.png": error_figure(runs, f"{head}\nCartesian error, {who}{cf_err}"),
    }


def study_table(results: dict) -> str:
    """The metrics of ``Study.results`` as a text table (mm, N m; ``—`` for the metrics of
    a diverged run, ``true`` / ``false`` in the diverged column)."""
    head = (
        f"{'scenario':<14}{'controller':<11}"
        + "".join(f"{c:>11}" for c, _, _ in TABLE_COLUMNS)
        + "  diverged"
    )
    lines = [head, "-" * len(head)]
    for scen, by_ctrl in results.items():
        for ctrl, m in by_ctrl.items():
            cells = "".join(
                f"{text_value(_scaled(m.get(key), k), '.4f'):>11}" for _, key, k in TABLE_COLUMNS
            )
            lines.append(f"{scen:<14}{ctrl:<11}{cells}  {text_value(m['diverged'])}")
    return "\n".join(lines)


def _scaled(v, k):
    return None if v is None or not np.isfinite(v) else v * k
