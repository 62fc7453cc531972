"""Outputs of an identification (``ladrc_jax.identify``): the JSON summary and its printed
table, the CSV of the windowed replay and the figure of measured against replayed joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ladrc_jax.identify import Filtered, Identification, replayed
from ladrc_jax.logs import Log
from ladrc_jax.params import ArmParams
from ladrc_jax.regressor import PARAM_NAMES, PARAM_UNITS


def summary(res: Identification, log: Log, arm: ArmParams) -> dict:
    """JSON-ready summary: per-parameter value, standard error (also relative, %), the
    least-squares value and error, the condition number and the residuals."""
    params = {}
    for i, (name, unit) in enumerate(zip(PARAM_NAMES, PARAM_UNITS, strict=True)):
        v, se = float(res.pi[i]), float(res.se[i])
        params[name] = {
            "value": v,
            "unit": unit,
            "se": se,
            "se_percent": 100 * se / abs(v) if v != 0 else None,
            "least_squares": float(res.ls.pi[i]),
            "least_squares_se": float(res.ls.se[i]),
        }
    return {
        "log": {"samples": int(log.t.size), "dt_s": float(log.dt), "duration_s": float(log.t[-1])},
        "parameters": params,
        "condition_number": res.ls.condition,
        "least_squares_rows": res.ls.rows,
        "torque_residual_rms_Nm": res.ls.residual_rms.tolist(),
        "replay_window_s": res.window,
        "replay_rms_rad": {"least_squares": res.replay_rms_ls, "final": res.replay_rms},
        "friction_vel_rad_s": res.friction_vel,
        "lengths_m": [float(arm.l1), float(arm.l2)],
    }


def summary_lines(s: dict) -> list:
    """Printed table of ``summary``."""
    lines = [f"{'parameter':12s} {'value':>12s} {'std err':>10s} {'rel %':>7s}  unit"]
    for name, p in s["parameters"].items():
        rel = "—" if p["se_percent"] is None else f"{p['se_percent']:.2f}"
        lines.append(f"{name:12s} {p['value']:12.6g} {p['se']:10.2e} {rel:>7s}  {p['unit']}")
    r = s["replay_rms_rad"]
    lines += [
        f"condition number (normalised regressor) {s['condition_number']:.3g};"
        f" torque residual RMS {', '.join(f'{v:.3g}' for v in s['torque_residual_rms_Nm'])}"
        " N m",
        f"replay RMS over {s['replay_window_s']:g} s windows: least squares"
        f" {1e3 * r['least_squares']:.4f} mrad, final {1e3 * r['final']:.4f} mrad",
    ]
    if "b_range" in s:
        lines.append(
            "b(theta2) range: "
            + ", ".join(
                f"joint {j + 1} {lo:.2f} .. {hi:.2f}" for j, (lo, hi) in enumerate(s["b_range"])
            )
            + " rad/s^2/(N m)"
        )
    return lines


def _replayed(res: Identification, log: Log, f: Filtered, cutoff: float):
    return replayed(res.pi, log, f, friction_vel=res.friction_vel, window=res.window, cutoff=cutoff)


def write_residuals(path, res: Identification, log: Log, f: Filtered, cutoff: float = 10.0):
    """CSV of the windowed replay: t (s), measured q1 q2, replayed q1 q2, error (rad)."""
    from ladrc_jax.io import atomic_write

    idx, q, y = _replayed(res, log, f, cutoff)
    data = np.concatenate([log.t[idx, None], y, q, y - q], axis=1)

    def write(fh):
        fh.write("t,q1,q2,q1_sim,q2_sim,e1,e2\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.10g")

    return atomic_write(path, write)


def save_replay_figure(
    path, res: Identification, log: Log, f: Filtered, cutoff: float = 10.0, span: float = 3.0
):
    """Measured against replayed joints over the first ``span`` s, and the error over the log."""
    import matplotlib.pyplot as plt

    from ladrc_jax.io import save_figure

    idx, q, y = _replayed(res, log, f, cutoff)
    t = log.t[idx]
    near = t <= t[0] + span
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), layout="constrained")
    for j in range(2):
        ax = axes[0, j]
        ax.plot(t[near], y[near, j], ".", ms=1.5, color="0.4", label="measured")
        ax.plot(
            t[near],
            q[near, j],
            lw=1.0,
            color="tab:red",
            label=f"model, {res.window:g} s replay windows",
        )
        ax.set_ylabel(f"q{j + 1} (rad)")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        ax.plot(t, 1e3 * (y[:, j] - q[:, j]), lw=0.4, color="tab:blue")
        ax.set_ylabel(f"q{j + 1} measured - model (mrad)")
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(
        f"identified model against the log (replay RMS {1e3 * res.replay_rms:.3f} mrad,"
        f" condition number {res.ls.condition:.3g})"
    )
    save_figure(fig, path)
    plt.close(fig)
    return Path(path)
