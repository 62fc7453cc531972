"""Analysis of a sweep result: slopes, monotonicity and the attribution of its failures,
agreement of predicted and observed stability, the Theorem 1 check, and the summary that
``ladrc-jax sweep`` writes (``summarise``)."""

from __future__ import annotations

import numpy as np

from tuning.assumptions import outside_assumptions
from tuning.sweep_io import SweepResult

__all__ = ["REGIME", "CAUSES", "SLOPE_MIN_POINTS", "LOST_ERROR_M", "loglog_slope", "increases",
           "attribute", "boundary_agreement", "theorem1_check", "theorem2_check", "in_regime",
           "grid_axes", "squeeze",
           "wo_axis_name", "wc_axis_name", "slice_at_middle", "observer_slopes", "summarise"]

SLOPE_MIN_POINTS = 3


# a rollout "lost the reference" when it diverged (joint error > pi) or its Cartesian error
# exceeded half the octagon's circumradius; stable rollouts stay below ~10 mm
LOST_ERROR_M = 0.05


REGIME = ("ZOH observer (eso='zoh'), nominal scenario (no noise, pulses or saturation), "
          "b0/b in [0.8, 1.25] at every theta2 the path visits, float64, t >= steady_start, "
          "T1 <= steady_start, not diverged, "
          "wo T <= 0.6 (the ZOH observer sees f one sample late, adding about delta T to "
          "|xi3|, which reaches the 3 delta / wo of eq. 38 as wo T -> 1)")


CAUSES = ("diverged", "saturation", "noise", "Euler discretisation", "b0 mismatch",
          "observer too slow", "sampling (wo T > 1)", "near stability boundary",
          "float32 round-off", "unexplained")


def loglog_slope(x, y) -> float:
    """Least-squares slope of log y against log x over the finite, positive entries."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def increases(values: np.ndarray, axis: int, rtol: float = 1e-9) -> np.ndarray:
    """Bool array, one shorter along ``axis``: True where ``values`` grows from one grid cell
    to the next (by more than ``rtol`` relative; inf to inf does not count)."""
    v = np.asarray(values, float)
    a = np.take(v, np.arange(v.shape[axis] - 1), axis=axis)
    b = np.take(v, np.arange(1, v.shape[axis]), axis=axis)
    with np.errstate(invalid="ignore"):
        return (b > a * (1 + rtol)) & np.isfinite(b)


def _pair(mask_field: np.ndarray, axis: int) -> np.ndarray:
    """Combine a per-cell mask with the next cell's along ``axis`` (either is True)."""
    n = mask_field.shape[axis]
    return (np.take(mask_field, np.arange(n - 1), axis=axis)
            | np.take(mask_field, np.arange(1, n), axis=axis))


def attribute(result: SweepResult, axis: int, field_values=None) -> dict:
    """Locate where an error grows along ``axis`` and attribute each such cell pair.

    ``field_values`` defaults to ``rms_error_m``. Each failing pair gets the first cause of
    ``CAUSES`` whose condition holds in either cell: a diverged run; any step at the torque
    limit; measurement noise; an Euler observer; b0/b outside [0.8, 1.25]; wo < 5 wc;
    wo T > 1; a linear loop whose slowest decay rate -log(rho) is less than half the designed
    min(wc, wo) T; float32 arithmetic; otherwise "unexplained".

    Returns
    -------
    {"fails": bool array (one shorter along axis), "cause": str array (same shape, "" where
    monotone), "counts": {cause: n}, "monotone_fraction": float over finite pairs}.
    """
    d = result.data
    v = d["rms_error_m"] if field_values is None else np.asarray(field_values)
    fails = increases(v, axis)
    noise = float(np.max(np.asarray(result.attrs.get("noise_std", 0.0))))
    b0 = d["b0_eff"]
    lo, hi = d["b_range"][..., 0], d["b_range"][..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mismatch = np.any((b0 / hi < 0.8) | (b0 / lo > 1.25), axis=-1)
    noise_cell = np.full(v.shape, noise > 0)
    for name in ("noise", "noise1", "noise2"):
        if name in result.coords:
            noise_cell = noise_cell | (_grid_coord(result, name) > 0)
    euler = result.attrs.get("eso", "zoh") != "zoh"
    dt = _grid_coord(result, "dt") if "dt" in result.coords else np.full(v.shape,
                                                                            result.attrs["dt"])
    design = np.min(np.minimum(d["wc_eff"], d["wo_eff"]), axis=-1) * dt
    with np.errstate(divide="ignore"):
        decay = -np.log(np.max(d["rho_linear"], axis=-1))
    conds = [
        ("diverged", d["diverged"] > 0.5),
        ("saturation", np.any(d["sat_fraction"] > 0, axis=-1)),
        ("noise", noise_cell),
        ("Euler discretisation", np.full(v.shape, euler)),
        ("b0 mismatch", mismatch),
        ("observer too slow", np.any(d["wo_eff"] < 5 * d["wc_eff"], axis=-1)),
        ("sampling (wo T > 1)", np.any(d["wo_eff"] * dt[..., None] > 1, axis=-1)),
        ("near stability boundary", decay < 0.5 * design),
        ("float32 round-off", np.full(v.shape, result.attrs.get("dtype") == "float32")),
    ]
    cause = np.full(fails.shape, "", dtype=object)
    todo = fails.copy()
    for name, c in conds:
        hit = todo & _pair(np.asarray(c, bool), axis)
        cause[hit] = name
        todo &= ~hit
    cause[todo] = "unexplained"
    finite = _pair(~np.isfinite(np.asarray(v, float)), axis)
    counts = {c: int(np.sum(cause == c)) for c in CAUSES if np.any(cause == c)}
    valid = ~finite
    frac = float(1 - fails[valid].mean()) if valid.any() else float("nan")
    return {"fails": fails, "cause": cause.astype(str), "counts": counts,
            "monotone_fraction": frac}


def _grid_coord(result: SweepResult, name: str) -> np.ndarray:
    """The coordinate ``name`` broadcast to the point shape."""
    if result.dims == ("point",):
        return np.asarray(result.coords[name])
    k = result.dims.index(name)
    shape = [1] * len(result.dims)
    shape[k] = -1
    return np.broadcast_to(np.asarray(result.coords[name]).reshape(shape), result.shape)


def boundary_agreement(predicted_unstable: np.ndarray, diverged: np.ndarray) -> dict:
    """Agreement of a predicted stability map with observed divergence on a 2-D grid.

    Cells adjacent (4-neighbourhood) to a change of the prediction are excluded.

    Returns
    -------
    {"agreement": fraction of agreeing non-adjacent cells, "n_cells": their number,
    "agreement_all": over all cells, "adjacent": bool mask}.
    """
    p = np.asarray(predicted_unstable, bool)
    dv = np.asarray(diverged, bool)
    adj = np.zeros_like(p)
    for ax in range(p.ndim):
        ch = np.diff(p.astype(int), axis=ax) != 0
        lo = [slice(None)] * p.ndim
        hi = [slice(None)] * p.ndim
        lo[ax], hi[ax] = slice(0, -1), slice(1, None)
        adj[tuple(lo)] |= ch
        adj[tuple(hi)] |= ch
    keep = ~adj
    return {"agreement": float(np.mean((p == dv)[keep])) if keep.any() else float("nan"),
            "n_cells": int(keep.sum()), "agreement_all": float(np.mean(p == dv)),
            "adjacent": adj}


def in_regime(result: SweepResult) -> np.ndarray:
    """Bool (point shape): the points of ``REGIME`` that did not diverge.

    ZOH observer, no noise, no torque limit, float64 (from ``attrs``); per point b0/b in
    [0.8, 1.25] over the theta2 samples (``b_range``), wo T <= 0.6 and T1 <= steady_start."""
    d, a = result.data, result.attrs
    dt = _grid_coord(result, "dt")[..., None] if "dt" in result.coords else a["dt"]
    with np.errstate(divide="ignore", invalid="ignore"):
        matched = np.all((d["b0_eff"] / d["b_range"][..., 1] >= 0.8)
                         & (d["b0_eff"] / d["b_range"][..., 0] <= 1.25), axis=-1)
    # a file's JSON attrs hold an infinite torque limit as null
    u_max = np.array([np.inf if u is None else u for u in a.get("u_max", [np.inf])], float)
    fixed = (a.get("eso") == "zoh" and not np.any(np.asarray(a.get("noise_std", 0.0)) > 0)
             and not np.any(np.isfinite(u_max)) and a.get("dtype") ==
             "float64" and a.get("scenario") == "nominal")
    per_point = (matched & np.all(d["wo_eff"] * dt <= 0.6, axis=-1)
                 & np.all(d["T1_s"] <= a["steady_start"], axis=-1) & (d["diverged"] < 0.5))
    return per_point & fixed


def _bound_check(result: SweepResult, measured: str, bound: str) -> dict:
    """Fractions of the regime's points with ``measured`` <= ``bound`` (``theorem1_check``)."""
    d = result.data
    ok = in_regime(result)
    trailing = d[measured].shape[len(result.shape):]
    below = d[measured] <= d[bound]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = (d[measured] / d[bound])[ok]
    return {"below_fraction": below[ok].mean(axis=0) if ok.any() else np.full(trailing, np.nan),
            "all_below_fraction": float(below[ok].reshape(ok.sum(), -1).all(-1).mean())
            if ok.any() else float("nan"),
            "max_ratio": ratio.max(axis=0) if ok.any() else np.full(trailing, np.nan),
            "n_points": int(ok.sum()), "regime": REGIME}


def theorem1_check(result: SweepResult) -> dict:
    """Theorem 1 on the regime's points (``in_regime``): the fraction whose measured steady
    observer errors lie below sigma, per joint and component (2, 3), and overall (all six at
    once), the largest ratio err / sigma, the number of points and the regime; under
    ``"apriori"`` the same with the a-priori delta."""
    out = _bound_check(result, "obs_err_max", "sigma")
    out["apriori"] = {k: v for k, v in _bound_check(result, "obs_err_max", "sigma_apriori").items()
                      if k != "regime"}
    return out


def theorem2_check(result: SweepResult) -> dict:
    """Theorem 2 on the regime's points: measured |e1|, |e2| (t >= steady_start) against the
    bound restarted at steady_start (``lambda_steady``), shaped like ``theorem1_check``
    (joint x component (2, 2)); under ``"printed"`` eq. (55) as printed (``lambda_paper``)
    against the errors for t >= steady_start + T4 (``track_err_T5``)."""
    out = _bound_check(result, "track_err_max", "lambda_steady")
    out["printed"] = {k: v for k, v in _bound_check(result, "track_err_T5", "lambda_paper").items()
                      if k != "regime"}
    return out


def grid_axes(result) -> list[str]:
    return [d for d in result.dims if len(result.coords[d]) > 1]


def squeeze(result):
    """A copy of the result with its length-1 grid axes dropped (grid mode only)."""
    if result.dims == ("point",):
        return result
    keep = [i for i, d in enumerate(result.dims) if len(result.coords[d]) > 1]
    drop = tuple(i for i in range(len(result.dims)) if i not in keep)
    data = {k: np.squeeze(v, axis=drop) if drop else v for k, v in result.data.items()}
    dims = tuple(result.dims[i] for i in keep)
    return SweepResult(dims, {d: result.coords[d] for d in dims}, data, result.extra_dims,
                       result.attrs)


def wo_axis_name(dims) -> str | None:
    return next((d for d in ("wo", "wo1", "wo2", "wo_wc") if d in dims), None)


def wc_axis_name(dims) -> str | None:
    return next((d for d in ("wc", "wc1", "wc2") if d in dims), None)


def slice_at_middle(result, along: str):
    """(index tuple selecting a 1-D line along ``along``, label) at the middle of the others."""
    idx, label = [], []
    for d in result.dims:
        if d == along:
            idx.append(slice(None))
        else:
            m = len(result.coords[d]) // 2
            idx.append(m)
            label.append(f"{d}={result.coords[d][m]:.4g}")
    return tuple(idx), ", ".join(label)


def observer_slopes(result, wo_axis: str, idx: tuple) -> dict:
    """Fitted log-log slopes of the steady observer errors vs wo along one grid line.

    Fit range: the non-diverged points of the line. Returns {"slopes": (2, 3) list,
    "fit_range": [wo_min, wo_max]}.
    """
    x = np.asarray(result.data["wo_eff"][idx])  # (n, 2)
    err = result.data["obs_err_max"][idx]  # (n, 2, 3)
    ok = result.data["diverged"][idx] < 0.5
    slopes = [[loglog_slope(x[ok, j], err[ok, j, i]) if ok.sum() >= SLOPE_MIN_POINTS
               else float("nan") for i in range(3)] for j in range(2)]
    rng = [float(x[ok].min()), float(x[ok].max())] if ok.any() else [None, None]
    return {"slopes": slopes, "fit_range": rng}


def summarise(result) -> dict:
    """Checks of a sweep: Theorems 1-2, where it leaves their assumptions, monotonicity and
    its attribution, slopes, stability."""
    r = squeeze(result)
    d = r.data
    out: dict = {"dims": list(r.dims), "shape": list(r.shape), "attrs": r.attrs}
    out["diverged_fraction"] = float(np.mean(d["diverged"] > 0.5))
    for name, check in (("theorem1", theorem1_check), ("theorem2", theorem2_check)):
        out[name] = {k: v if isinstance(v, (str, dict)) else np.asarray(v).tolist()
                     for k, v in check(r).items()}
    out["outside_assumptions"] = outside_assumptions(r)
    wo, wc = wo_axis_name(r.dims), wc_axis_name(r.dims)
    mono = {}
    for name in (wo, wc):
        if name is None or r.dims == ("point",):
            continue
        ax = r.dims.index(name)
        a = attribute(r, ax)
        z3 = np.max(d["obs_err_max"][..., 2], axis=-1)
        a_obs = attribute(r, ax, z3)
        mono[name] = {"rms_error_monotone_fraction": a["monotone_fraction"],
                      "rms_error_failures": a["counts"],
                      "observer_z3_monotone_fraction": a_obs["monotone_fraction"],
                      "observer_z3_failures": a_obs["counts"]}
    out["monotonicity"] = mono
    if wo is not None and wo != "wo_wc" and r.dims != ("point",):
        idx, label = slice_at_middle(r, wo)
        out["observer_slopes"] = {**observer_slopes(r, wo, idx), "at": label}
    rho = np.max(d["rho_linear"], axis=-1)
    div = d["diverged"] > 0.5
    stab = {"predicted_unstable_fraction": float(np.mean(rho >= 1))}
    lost = div | (np.nan_to_num(d["max_error_m"], nan=np.inf) > LOST_ERROR_M)
    stab["lost_fraction"] = float(np.mean(lost))
    if len(r.dims) == 2 and r.dims != ("point",):
        preds = [("linear", rho >= 1)]
        if np.all(np.isfinite(d["rho_loop"])):
            preds.append(("jacobian", d["rho_loop"] >= 1))
        for name, pred in preds:
            for obs_name, obs in (("diverged", div), ("lost", lost)):
                ba = boundary_agreement(pred, obs)
                stab[f"{name}_vs_{obs_name}_nonadjacent"] = ba["agreement"]
                stab[f"{name}_vs_{obs_name}_all"] = ba["agreement_all"]
            stab[f"{name}_n_nonadjacent"] = ba["n_cells"]
    out["stability"] = stab
    return out
