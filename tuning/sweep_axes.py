"""Sweep axes: names, parsing of ``NAME=LO:HI:N`` specs, the table of points, and how one
point's values set the gains and the scenario.

Axes
----
An axis is a name and a 1-D array of values. Names:

- gains, tied over both joints or per joint: ``wc``, ``wo``, ``b0`` / ``wc1``, ``wc2``,
  ``wo1``, ``wo2``, ``b01``, ``b02``; ratios applied after them: ``wo_wc`` (wo = ratio x wc,
  both joints) and ``b0_ratio`` / ``b0_ratio1`` / ``b0_ratio2`` (b0_j = ratio x b_j, where
  b_j = (M^-1)_jj of the scenario's plant at theta2 = 90 deg, ``B0_THETA2``);
- scenario fields: ``payload`` (kg, added to the scenario's), ``noise`` / ``noise1`` /
  ``noise2`` (measurement noise std, rad), ``u_max`` / ``u_max1`` / ``u_max2`` (N m);
- ``dt``: the control period (s); each value gets its own reference and compilation.

``mode="grid"`` takes the Cartesian product of the axes (array shape = axis lengths, in the
given order); ``mode="list"`` zips axes of equal length into one ``point`` dimension.
"""

from __future__ import annotations

import re
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

import ladrc_jax as lj
from ladrc_jax import theory
from ladrc_jax.errors import InputError
from ladrc_jax.limits import check_points

__all__ = ["GAIN_AXES", "RATIO_AXES", "SCENARIO_AXES", "AXES", "LOG_AXES", "B0_THETA2", "Axis",
           "axis_spacing", "parse_axis", "as_axes", "points_table", "apply_point"]

GAIN_AXES = ("wc", "wo", "b0", "wc1", "wc2", "wo1", "wo2", "b01", "b02")

RATIO_AXES = ("wo_wc", "b0_ratio", "b0_ratio1", "b0_ratio2")

SCENARIO_AXES = ("payload", "noise", "noise1", "noise2", "u_max", "u_max1", "u_max2")

AXES = GAIN_AXES + RATIO_AXES + SCENARIO_AXES + ("dt",)

LOG_AXES = ("wc", "wo", "wc1", "wc2", "wo1", "wo2", "b0", "b01", "b02")

B0_THETA2 = float(np.pi / 2)  # configuration at which b0_ratio refers to the true gain


class Axis(NamedTuple):
    """One sweep axis: ``name`` (see ``AXES``) and its 1-D ``values``."""

    name: str
    values: np.ndarray

def axis_spacing(name: str) -> str:
    """"log" for bandwidths and b0 (positive, spanning decades), "lin" otherwise."""
    return "log" if name in LOG_AXES else "lin"

def _check_axis_values(name: str, values: np.ndarray) -> None:
    if name not in AXES:
        raise InputError(f"axis name={name!r} is not allowed; choose one of {list(AXES)}")
    if values.ndim != 1 or values.size == 0:
        raise InputError(f"axis {name}: values must be a non-empty 1-D list")
    if np.any(np.isnan(values)):
        raise InputError(f"axis {name}={values.tolist()} is out of range; allowed numbers, not"
                         " NaN")
    if not np.all(np.isfinite(values)) and not name.startswith("u_max"):
        raise InputError(f"axis {name}={values.tolist()} is out of range; allowed finite values")
    positive = GAIN_AXES + RATIO_AXES + ("dt", "u_max", "u_max1", "u_max2")
    if name in positive and np.any(values <= 0):
        raise InputError(f"axis {name}={values[values <= 0].tolist()} is out of range;"
                         " allowed (0, inf)")
    if name in ("payload", "noise", "noise1", "noise2") and np.any(values < 0):
        raise InputError(f"axis {name}={values[values < 0].tolist()} is out of range;"
                         " allowed [0, inf)")
    if name == "dt" and np.any(values > 0.05):
        raise InputError(f"axis dt={values[values > 0.05].tolist()} is out of range;"
                         " allowed (0, 0.05]")

def parse_axis(spec: str) -> Axis:
    """Parse ``NAME=LO:HI:N`` (N points, log-spaced for bandwidths and b0, linear otherwise;
    prefix the range with ``lin:`` or ``log:`` to choose) or ``NAME=V1,V2,...``.

    Examples: ``wo=50:1500:64``, ``wc1=5:200:32``, ``payload=0:1.5:4``, ``dt=0.0005,0.001``,
    ``wo=lin:100:1000:10``.
    """
    if "=" not in spec:
        raise InputError(f"grid spec {spec!r} is not allowed; expected NAME=LO:HI:N or"
                         " NAME=V1,V2,...")
    name, rhs = (s.strip() for s in spec.split("=", 1))
    if name not in AXES:
        raise InputError(f"grid name={name!r} is not allowed; choose one of {list(AXES)}")
    spacing = axis_spacing(name)
    m = re.fullmatch(r"(?:(lin|log):)?([^:,]+):([^:,]+):([^:,]+)", rhs)
    try:
        if m:
            spacing = m.group(1) or spacing
            lo, hi, n = float(m.group(2)), float(m.group(3)), m.group(4)
            if not n.isdigit() or int(n) < 1:
                raise InputError(f"grid {name}: N={n!r} is not allowed; allowed integer >= 1")
            n = check_points(int(n), f"grid {name}")
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise InputError(f"grid {name}: LO, HI = {lo:g}, {hi:g} are out of range;"
                                 " allowed finite numbers")
            if spacing == "log":
                if lo <= 0 or hi <= 0:
                    raise InputError(f"grid {name}: log spacing needs LO, HI > 0, got {rhs!r}")
                values = np.geomspace(lo, hi, n)
            else:
                with np.errstate(over="ignore", invalid="ignore"):  # refused below if so
                    values = np.linspace(lo, hi, n)
        else:
            values = np.array([float(v) for v in rhs.split(",")])
    except ValueError as exc:
        if str(exc).startswith("grid"):
            raise
        raise InputError(f"grid spec {spec!r} is not allowed; expected NAME=LO:HI:N or"
                         " NAME=V1,V2,... with numbers") from None
    _check_axis_values(name, values)
    return Axis(name, values)

def as_axes(axes) -> list[Axis]:
    if isinstance(axes, dict):
        axes = [Axis(k, v) for k, v in axes.items()]
    out = []
    for a in axes:
        a = parse_axis(a) if isinstance(a, str) else Axis(a[0], np.asarray(a[1], float))
        _check_axis_values(a.name, a.values)
        out.append(a)
    names = [a.name for a in out]
    if len(set(names)) != len(names):
        raise InputError(f"axes {names} are not allowed; each axis name may appear once")
    for tied, pair in (("wc", ("wc1", "wc2")), ("wo", ("wo1", "wo2")), ("b0", ("b01", "b02")),
                       ("noise", ("noise1", "noise2")), ("u_max", ("u_max1", "u_max2")),
                       ("b0_ratio", ("b0_ratio1", "b0_ratio2"))):
        if tied in names and any(p in names for p in pair):
            raise InputError(f"axes {tied} and {'/'.join(pair)} are not allowed together")
    if "wo_wc" in names and any(n in names for n in ("wo", "wo1", "wo2")):
        raise InputError("axes wo_wc and wo are not allowed together (wo = wo_wc x wc)")
    if any(n.startswith("b0_ratio") for n in names) and any(n in names
                                                            for n in ("b0", "b01", "b02")):
        raise InputError("axes b0_ratio and b0 are not allowed together")
    return out

def points_table(axes: list[Axis], mode: str):
    if mode == "grid":
        check_points(float(np.prod([float(len(a.values)) for a in axes])), "grid")
        grids = np.meshgrid(*[a.values for a in axes], indexing="ij")
        table = np.stack([g.reshape(-1) for g in grids], axis=-1)
        dims = tuple(a.name for a in axes)
        coords = {a.name: np.asarray(a.values) for a in axes}
        shape = tuple(len(a.values) for a in axes)
    elif mode == "list":
        lens = {len(a.values) for a in axes}
        if len(lens) != 1:
            raise InputError(f"mode='list' needs axes of one length, got "
                             f"{ {a.name: len(a.values) for a in axes} }")
        table = np.stack([a.values for a in axes], axis=-1)
        dims, shape = ("point",), (table.shape[0],)
        coords = {a.name: np.asarray(a.values) for a in axes}
    else:
        raise InputError(f"mode={mode!r} is not allowed; choose 'grid' or 'list'")
    return table, dims, coords, shape

def _set(x, j, v):
    x = jnp.asarray(x)
    return x.at[j].set(v) if j is not None else jnp.broadcast_to(v, x.shape).astype(x.dtype)

def apply_point(arm, gains: lj.LADRCGains, scen: lj.Scenario, values: dict):
    """Gains and scenario of one point: ``values`` {axis: scalar} override the base ones.

    Absolute gains first, then ``wo_wc`` and ``b0_ratio*`` (relative to the result).
    """
    wc, wo, b0 = (jnp.asarray(x) for x in (gains.wc, gains.wo, gains.b0))
    s = scen
    for name, v in values.items():
        base, j = (name[:-1], int(name[-1]) - 1) if name[-1] in "12" else (name, None)
        if base == "wc":
            wc = _set(wc, j, v)
        elif base == "wo":
            wo = _set(wo, j, v)
        elif base == "b0":
            b0 = _set(b0, j, v)
        elif base == "payload":
            s = s._replace(payload=s.payload + v)
        elif base == "noise":
            s = s._replace(noise_std=_set(s.noise_std, j, v))
        elif base == "u_max":
            s = s._replace(u_max=_set(s.u_max, j, v))
    if "wo_wc" in values:
        wo = values["wo_wc"] * wc
    ratio_names = [n for n in values if n.startswith("b0_ratio")]
    if ratio_names:
        b_true = theory.true_input_gains(lj.plant_arm(arm, s), (B0_THETA2,))[0]
        for name in ratio_names:
            j = None if name == "b0_ratio" else int(name[-1]) - 1
            b0 = _set(b0, j, (values[name] * b_true) if j is None else values[name] * b_true[j])
    return gains._replace(wc=wc, wo=wo, b0=b0), s
