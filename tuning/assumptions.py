"""Where a sweep leaves the assumptions of Theorems 1 and 2, said in words.

Theorems 1-2 (eq. 38, 55-58) are continuous-time statements about the LESO and the closed
loop with the input gain known (b0 = b), the angle measured exactly (y = q), no torque limit
and a total disturbance of bounded rate (|df/dt| <= delta). Outside them a failed check of
a bound does not contradict the theorem; ``outside_assumptions`` names each departure of a
sweep so that a report can print it next to its numbers.
"""

from __future__ import annotations

import numpy as np

B0_RATIO_RANGE = (0.8, 1.25)  # b0/b counted as "b0 = b" (the default arm: 0.89-1.14)
WO_T_MAX = 0.6  # beyond it the one-sample lag of the sampled observer dominates |xi3|


def _values(result, names, attr: str) -> np.ndarray:
    """Every value a scenario quantity takes: its sweep axes and the base attribute (a
    null attribute, JSON's inf, is inf)."""
    base = [np.inf if v is None else v for v in np.atleast_1d(result.attrs.get(attr, 0.0))]
    vals = [np.ravel(np.asarray(result.coords[n], float)) for n in names if n in result.coords]
    return np.concatenate([np.asarray(base, float), *vals])


def outside_assumptions(result) -> list:
    """The ways a ``tuning.sweep`` result departs from the theorems' assumptions.

    Parameters
    ----------
    result : a ``SweepResult`` (uses ``data["b0_eff"]``, ``data["b_range"]``,
        ``data["wo_eff"]``, its axes and ``attrs``: eso, scenario, dt, dtype, noise_std,
        u_max).

    Returns
    -------
    list of str, one per departure, each saying what the theorem assumes; empty when the
    sweep lies inside them.
    """
    d, attrs = result.data, result.attrs
    out = []
    b0 = np.asarray(d["b0_eff"], float)
    b = np.asarray(d["b_range"], float)
    lo, hi = float(np.min(b0 / b[..., 1])), float(np.max(b0 / b[..., 0]))
    if lo < B0_RATIO_RANGE[0] or hi > B0_RATIO_RANGE[1]:
        out.append(f"b0/b from {lo:.2g} to {hi:.2g} (the theorems assume b0 = b)")
    noise = float(np.max(_values(result, ("noise", "noise1", "noise2"), "noise_std")))
    if noise > 0:
        out.append(f"sensor noise up to {noise * 1e3:.2g} mrad (the theorems assume y = q)")
    u_max = float(np.min(_values(result, ("u_max", "u_max1", "u_max2"), "u_max")))
    if np.isfinite(u_max):
        out.append(f"a torque limit of {u_max:g} N m (the theorems have none)")
    scenario = attrs.get("scenario", "nominal")
    if scenario in ("corner_steps", "edge_steps"):
        out.append(
            f"scenario {scenario}: torque pulses make f jump (the theorems assume |df/dt| <= delta)"
        )
    elif scenario in ("friction", "mismatch"):
        out.append(f"scenario {scenario} (the theorems' f has a bounded rate; check delta)")
    eso = attrs.get("eso", "zoh")
    if eso != "zoh":
        out.append(
            f"the {eso} observer (the theorems are continuous-time; the zoh observer"
            " is the LESO sampled exactly)"
        )
    dt = float(np.max(result.coords["dt"])) if "dt" in result.coords else float(attrs["dt"])
    wo_t = float(np.max(np.asarray(d["wo_eff"], float))) * dt
    if wo_t > WO_T_MAX:
        out.append(
            f"wo T up to {wo_t:.2g} (the theorems are continuous-time; beyond about"
            f" {WO_T_MAX:g} sampling dominates the observer error)"
        )
    if attrs.get("dtype") == "float32":
        out.append("float32 (round-off of q, ~1e-7 rad, acts as sensor noise; use --float64)")
    return out
