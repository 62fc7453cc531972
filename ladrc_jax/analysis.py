"""The report of ``ladrc-jax analyze``: loop margins over the operating envelope, the worst
point per joint, and the coupled check there, as strict JSON (docs/margins.md).

``analyze`` returns the dict that ``margins.json`` holds. Conventions (no NaN or Infinity):

- an unstable point (closed-loop spectral radius >= 1) has ``"stable": false`` and every
  margin ``null``;
- at a stable point ``null`` means "no such crossover": ``gain_margin_up_db`` null = no phase
  crossover with |L| < 1 (the loop gain may rise without limit), ``gain_margin_down_db``
  null = none with |L| > 1 (it may fall without limit), ``phase_margin_deg``,
  ``delay_margin_s``, ``delay_margin_samples``, ``crossover_rad_s`` null = no gain crossover;
- ``noise_to_torque`` is reported for the single-joint points only.
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np

POINT_KEYS = ("joint", "theta2", "payload", "b", "stable", "gain_margin_up_db",
              "gain_margin_down_db", "phase_margin_deg", "delay_margin_s",
              "delay_margin_samples", "ms", "crossover_rad_s", "noise_to_torque")
MARGIN_KEYS = POINT_KEYS[5:]
# worst value per joint: the smallest margin, the largest Ms / noise gain
WORST_FIELDS = {"gain_margin_up_db": "min", "gain_margin_down_db": "max",
                "phase_margin_deg": "min", "delay_margin_s": "min",
                "delay_margin_samples": "min", "ms": "max", "noise_to_torque": "max"}
# the quantities whose worst points get the coupled check
COUPLED_FOR = ("gain_margin_up_db", "gain_margin_down_db", "phase_margin_deg", "ms")
UNITS = {
    "joint": "1 (shoulder) or 2 (elbow)",
    "theta1": "rad", "theta2": "rad", "payload": "kg",
    "b": "rad/s^2 per N m (true input gain (M^-1)_jj)",
    "gain_margin_up_db": "dB (>= 0)", "gain_margin_down_db": "dB (<= 0)",
    "phase_margin_deg": "deg", "delay_margin_s": "s", "delay_margin_samples": "samples of dt",
    "ms": "1 (max |S|)", "crossover_rad_s": "rad/s",
    "noise_to_torque": "N m per rad (RMS torque per RMS white sensor noise)",
    "radius": "1 (closed-loop spectral radius; < 1 is stable)",
}
NULLS = ("unstable point: every margin null; stable point: null = no such crossover (upper or"
         " lower gain margin unbounded, or no gain crossover for the phase and delay margins)")


def _x64():
    """Context in which JAX computes in float64 (the analysis needs it at T = 1 ms)."""
    import jax

    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64  # JAX < 0.8

    return enable_x64()


@lru_cache(maxsize=None)
def envelope_margins_fn(eso: str, plant: str = "exact"):
    """``margins.envelope_margins`` jitted for one observer and plant model:
    ``fn(gains, env, dt) -> Margins`` with (payload, theta2, joint) fields."""
    import jax

    from ladrc_jax import margins as mg

    return jax.jit(lambda gains, env, dt: mg.envelope_margins(gains, env, dt, eso, plant))


@lru_cache(maxsize=None)
def coupled_margins_fn(eso: str):
    """``margins.coupled_margins`` jitted: ``fn(gains, arm, q, dt) -> Margins`` (2,)."""
    import jax

    from ladrc_jax import margins as mg

    return jax.jit(lambda gains, arm, q, dt: mg.coupled_margins(gains, arm, q, dt, eso))


def _value(x):
    x = float(x)
    return x if np.isfinite(x) else None


def _margins_entry(m: dict, idx, stable: bool) -> dict:
    return {k: (_value(m[k][idx]) if stable else None) for k in MARGIN_KEYS if k in m}


def masked_worst(m: dict) -> dict:
    """Worst value per joint over the stable points of envelope margins ``m`` (numpy
    fields (payload, theta2, joint)): {field: (value (2,), (payload index, theta2 index)
    (2, 2))}, value nan where a joint has no stable point or every point is unbounded."""
    stable = np.asarray(m["stable"], bool)
    out = {}
    for f, how in WORST_FIELDS.items():
        v = np.where(stable, np.asarray(m[f], float), np.nan).reshape(-1, 2)
        fill = np.inf if how == "min" else -np.inf
        w = np.where(np.isnan(v), fill, v)
        k = np.argmin(w, axis=0) if how == "min" else np.argmax(w, axis=0)
        val = v[k, [0, 1]]
        out[f] = (val, np.stack(np.unravel_index(k, stable.shape[:-1]), axis=-1))
    r = np.asarray(m["radius"], float).reshape(-1, 2)
    k = np.argmax(r, axis=0)
    out["radius"] = (r[k, [0, 1]], np.stack(np.unravel_index(k, stable.shape[:-1]), axis=-1))
    return out


def figure_point(m: dict, worst: dict, j: int):
    """(payload index, theta2 index) shown in the figures for joint j: the largest Ms among
    the stable points (the point of L closest to -1), or the largest radius if none is
    stable."""
    if np.any(np.asarray(m["stable"])[..., j]) and np.isfinite(worst["ms"][0][j]):
        return tuple(int(i) for i in worst["ms"][1][j])
    return tuple(int(i) for i in worst["radius"][1][j])


def analyze(arm, gains, dt: float, eso: str = "zoh", payloads=None, theta2=None,
            reference=None, coupled: bool = True) -> dict:
    """The report of ``analyze_with_figures`` alone (a strict-JSON-ready dict)."""
    return analyze_with_figures(arm, gains, dt, eso, payloads, theta2, reference, coupled)[0]


def analyze_with_figures(arm, gains, dt: float, eso: str = "zoh", payloads=None, theta2=None,
                         reference=None, coupled: bool = True):
    """Margins of both joints over the envelope (``margins.envelope``), the worst per joint
    and the loop-at-a-time coupled margins at the worst points.

    Parameters
    ----------
    arm : ArmParams.  gains : LADRCGains or PIDGains.  dt : control period (s).
    eso : observer discretisation (LADRC).  payloads : tip masses (kg), default 0, 0.75, 1.5.
    theta2 : elbow angles (rad); default ``margins.envelope`` along ``reference``.
    reference : the planned path (default ``octagon_reference(arm)``); also gives theta1 at
        the coupled checks (where the path passes closest to each theta2).

    Returns
    -------
    (report, curves): report = {"points", "worst", "coupled", "gains", "config"} (module
    docstring, docs/margins.md); curves = per joint, the loop at the point the figures show
    (``figure_point``), for ``ladrc_jax.plots.margin_figures``.
    """
    import jax.numpy as jnp

    from ladrc_jax import margins as mg
    from ladrc_jax.params import LADRCGains, PIDGains

    if not isinstance(gains, (LADRCGains, PIDGains)):
        raise TypeError(f"gains must be LADRCGains or PIDGains, got {type(gains).__name__}")
    t0 = time.perf_counter()
    with _x64():
        if reference is None:
            from ladrc_jax.planner import octagon_reference

            reference = octagon_reference(arm)
        payloads = mg.DEFAULT_PAYLOADS if payloads is None else payloads
        env = mg.envelope(arm, reference, payloads=payloads, theta2=theta2)
        gains = type(gains)(*(jnp.asarray(x, jnp.float64) for x in gains))
        eso_used = eso if isinstance(gains, LADRCGains) else "zoh"  # PID: unused
        mm = envelope_margins_fn(eso_used)(gains, env, float(dt))
        m = {k: np.asarray(v) for k, v in mm._asdict().items()}
        worst = masked_worst(m)

        points = []
        for p, pay in enumerate(env.payload):
            for t, th in enumerate(env.theta2):
                for j in range(2):
                    ok = bool(m["stable"][p, t, j])
                    points.append({"joint": j + 1, "theta2": float(th), "payload": float(pay),
                                   "b": float(env.b[p, t, j]), "stable": ok,
                                   **_margins_entry(m, (p, t, j), ok)})

        worst_out = {}
        for j in range(2):
            st = np.asarray(m["stable"])[..., j]
            w = {"stable": bool(st.all()), "points": int(st.size),
                 "unstable_points": int(st.size - st.sum()),
                 "b_min": float(env.b[..., j].min()), "b_max": float(env.b[..., j].max())}
            for f in (*WORST_FIELDS, "radius"):
                val = _value(worst[f][0][j])
                p, t = (int(i) for i in worst[f][1][j])
                w[f] = {"value": val, "theta2": float(env.theta2[t]) if val is not None else None,
                        "payload": float(env.payload[p]) if val is not None else None}
            worst_out[str(j + 1)] = w

        coupled_out = []
        if coupled:
            th_ref = np.asarray(reference.q)
            sites = {}
            for j in range(2):
                for f in COUPLED_FOR:
                    if np.isfinite(worst[f][0][j]):
                        sites.setdefault(tuple(int(i) for i in worst[f][1][j]), []).append(
                            f"{j + 1}:{f}")
                if not np.asarray(m["stable"])[..., j].all():
                    sites.setdefault(tuple(int(i) for i in worst["radius"][1][j]), []).append(
                        f"{j + 1}:radius")
            fn = coupled_margins_fn(eso_used)
            for (p, t), why in sorted(sites.items()):
                th2 = float(env.theta2[t])
                th1 = float(th_ref[np.argmin(np.abs(th_ref[:, 1] - th2)), 0])
                cm = fn(gains, arm._replace(payload=float(env.payload[p])),
                        jnp.array([th1, th2]), float(dt))
                cm = {k: np.asarray(v) for k, v in cm._asdict().items()}
                for j in range(2):
                    ok = bool(cm["stable"][j])
                    entry = {"joint": j + 1, "theta1": th1, "theta2": th2,
                             "payload": float(env.payload[p]), "b": float(env.b[p, t, j]),
                             "stable": ok, **_margins_entry(cm, j, ok), "worst_for": why}
                    entry.pop("noise_to_torque", None)
                    coupled_out.append(entry)

        kind = "ladrc" if isinstance(gains, LADRCGains) else "pid"
        curves = []
        for j in range(2):
            p, t = figure_point(m, worst, j)
            loop = mg.joint_loop(gains, j, float(env.b[p, t, j]), float(dt), eso_used)
            omega = np.asarray(mg.frequency_grid(float(dt), 4000))
            resp = {k: np.asarray(v) for k, v in mg.frequency_response(loop, omega).items()}
            curves.append({"joint": j + 1, "theta2": float(env.theta2[t]),
                           "payload": float(env.payload[p]), "b": float(env.b[p, t, j]),
                           "omega": omega, **resp, "dt": float(dt),
                           "stable": bool(m["stable"][p, t, j]),
                           "margins": {k: float(v[p, t, j]) for k, v in m.items()}})
    report = {
        "points": points,
        "worst": worst_out,
        "coupled": coupled_out,
        "gains": {k: np.asarray(v, float).tolist() for k, v in gains._asdict().items()},
        "config": {"controller": kind, "eso": eso if kind == "ladrc" else None,
                   "dt": float(dt), "plant": "exact (zero-order hold of y'' = b u)",
                   "payloads": env.payload.tolist(), "theta2": env.theta2.tolist(),
                   "arm": {k: None if v is None else np.asarray(v, float).tolist()
                           for k, v in arm._asdict().items()},
                   "n_grid": mg.N_GRID, "units": UNITS, "nulls": NULLS,
                   "wall_time_s": time.perf_counter() - t0},
    }
    return report, curves
