"""Vectorised, sharded parameter sweeps of the closed loop, with the theorems' bounds.

A sweep evaluates one octagon rollout per parameter point and reduces it on the fly (no
trajectory is ever stored) to tracking metrics, the measured observer and tracking errors,
the bounds of Theorems 1 and 2 and the predicted stability (``ladrc_jax.theory``).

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

Execution
---------
Points are evaluated by ``jit(vmap(...))`` in chunks of ``chunk_size`` points per device
(bounded memory: O(chunk_size) state per device, independent of the number of points and of
the rollout length), with a tqdm progress bar on stderr. Every chunk is sharded over all JAX
devices along one mesh axis ``"points"`` (``jax.sharding.NamedSharding``); each point is
computed independently and every device runs the same program shape, so results are
bit-identical on 1 or N devices. On a CPU-only machine,
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (set before JAX starts) makes N host
devices, one per core.

Multi-host: start every process with ``jax.distributed.initialize(coordinator_address=...,
num_processes=..., process_id=...)`` (or with no arguments under SLURM / Cloud TPU), then
call ``sweep`` with the same arguments in every process. The mesh spans ``jax.devices()``,
i.e. all processes' devices; each process fills only its addressable shards
(``jax.make_array_from_callback``) and the results are gathered to every process with
``jax.experimental.multihost_utils.process_allgather``; write files from process 0 only
(``jax.process_index() == 0``).

Results
-------
``SweepResult``: labelled arrays (``dims``, ``coords``, ``data`` with trailing dimensions
named in ``extra_dims``, and ``attrs``), saved atomically by ``save_npz`` / ``save_csv``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import re
import sys
from dataclasses import dataclass, field
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

import ladrc_jax as lj
from ladrc_jax import theory
from ladrc_jax.io import atomic_write, json_safe
from ladrc_jax.rollout import guarded_loop, plant_arm

GAIN_AXES = ("wc", "wo", "b0", "wc1", "wc2", "wo1", "wo2", "b01", "b02")
RATIO_AXES = ("wo_wc", "b0_ratio", "b0_ratio1", "b0_ratio2")
SCENARIO_AXES = ("payload", "noise", "noise1", "noise2", "u_max", "u_max1", "u_max2")
AXES = GAIN_AXES + RATIO_AXES + SCENARIO_AXES + ("dt",)
LOG_AXES = ("wc", "wo", "wc1", "wc2", "wo1", "wo2", "b0", "b01", "b02")
B0_THETA2 = float(np.pi / 2)  # configuration at which b0_ratio refers to the true gain
PLANT_OF_INTEGRATOR = {"rk4": "exact", "euler": "euler", "semi_implicit": "semi_implicit"}

# trailing dimensions of every output field
FIELDS = {
    "rms_error_m": (), "max_error_m": (), "rms_joint_rad": (), "rms_torque_Nm": (),
    "max_torque_Nm": (), "diverged": (), "diverged_time_s": (),
    "sat_fraction": ("joint",),
    "obs_err_max": ("joint", "component"), "obs_err_rms": ("joint", "component"),
    "delta": ("joint",), "xi_sum0": ("joint",), "sigma": ("joint", "component"),
    "track_err_max": ("joint", "component2"), "e_s0": ("joint",),
    "lambda_paper": ("joint", "component2"), "lambda_steady": ("joint", "component2"),
    "rho_linear": ("joint",), "rho_loop": (), "b_range": ("joint", "minmax"),
    "wc_eff": ("joint",), "wo_eff": ("joint",), "b0_eff": ("joint",),
    "T1_s": ("joint",), "T4_s": ("joint",), "delta_apriori": ("joint",),
    "sigma_apriori": ("joint", "component"), "xi_start": ("joint", "component"),
    "e_start": ("joint", "component2"), "track_err_T5": ("joint", "component2"),
}
DIM_SIZES = {"joint": 2, "component": 3, "component2": 2, "minmax": 2}


def field_shape(name: str) -> tuple:
    """Trailing shape of output field ``name`` (e.g. (2, 3) for ``obs_err_max``)."""
    return tuple(DIM_SIZES[d] for d in FIELDS[name])


FIELD_DOCS = {
    "rms_error_m": "RMS Cartesian error over the whole run (m); inf if diverged",
    "max_error_m": "max Cartesian error (m); inf if diverged",
    "rms_joint_rad": "RMS joint-angle error (rad); inf if diverged",
    "rms_torque_Nm": "RMS applied torque (N m); inf if diverged",
    "max_torque_Nm": "max |applied torque| (N m); inf if diverged",
    "diverged": "1 if the rollout diverged",
    "diverged_time_s": "time of divergence (s), nan if none",
    "sat_fraction": "fraction of steps with the torque at its limit, per joint",
    "obs_err_max": "max |xi tilde_i| for t >= steady_start (rad, rad/s, rad/s^2)",
    "obs_err_rms": "RMS xi tilde_i for t >= steady_start",
    "delta": "sup |df/dt| for t >= t_r = steady_start - T1 (rad/s^3)",
    "xi_sum0": "|xi1(0)| + |xi2(0)| + |xi3(0)|",
    "sigma": "Theorem 1 bound (eq. 38, corrected scaling) restarted at t_r, i = 1, 2, 3",
    "track_err_max": "max |e1|, |e2| = |q_r - q|, |qd_r - qd| for t >= steady_start",
    "e_s0": "|e1(0)| + |e2(0)|",
    "lambda_paper": "Theorem 2 bounds (eq. 55) as printed (k12 typo corrected), e_s(0) taken"
                    " at steady_start, for t >= steady_start + T4",
    "lambda_steady": "Theorem 2 bound from (46) restarted at steady_start: free response of"
                     " e(steady_start) plus the input's L1 bound (theory.tracking_bound)",
    "rho_linear": "worst-case linear spectral radius per joint (theory.stability_radius)",
    "rho_loop": "max spectral radius of the nonlinear step Jacobian at reference samples",
    "b_range": "min and max of the true input gain (M^-1)_jj over the theta2 samples",
    "wc_eff": "controller bandwidth used (rad/s)", "wo_eff": "observer bandwidth used (rad/s)",
    "b0_eff": "b0 used",
    "T1_s": "T1 of eq. (31) (s): Theorem 1 restarts at t_r = max(steady_start - T1, 0)",
    "T4_s": "T4 of eq. (49) (s): eq. (55) holds from steady_start + T4",
    "delta_apriori": "a-priori delta: sup |df*/dt| for t >= t_r along the reference,"
                     " f* = qdd_r - b0 u*, u* the inverse dynamics (rad/s^3)",
    "sigma_apriori": "Theorem 1 bound with delta_apriori",
    "xi_start": "|xi tilde_i| at t_r, the initial condition of the restarted Theorem 1",
    "e_start": "|e1|, |e2| at steady_start, the initial condition of the restarted Theorem 2",
    "track_err_T5": "max |e1|, |e2| for t >= steady_start + T4",
}


class Axis(NamedTuple):
    """One sweep axis: ``name`` (see ``AXES``) and its 1-D ``values``."""

    name: str
    values: np.ndarray


@dataclass
class SweepResult:
    """Labelled sweep output.

    Attributes
    ----------
    dims : axis names of the point dimensions (grid: one per axis; list: ``("point",)``).
    coords : {axis name: 1-D values}; for a list sweep every axis has the ``point`` length.
    data : {field: array of shape ``shape + trailing``}, fields in ``FIELDS``.
    extra_dims : {field: names of its trailing dimensions}.
    attrs : JSON-serialisable configuration (arm, base gains, scenario, dt, eso, ...).
    """

    dims: tuple
    coords: dict
    data: dict
    extra_dims: dict
    attrs: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple:
        """Shape of the point dimensions."""
        return next(iter(self.data.values())).shape[: len(self.dims)]

    def points(self) -> dict:
        """{axis: (n_points,) value of that axis at every point}, row-major over ``dims``."""
        if self.dims == ("point",):
            return {k: np.asarray(v) for k, v in self.coords.items()}
        mesh = np.meshgrid(*[self.coords[d] for d in self.dims], indexing="ij")
        return {d: m.reshape(-1) for d, m in zip(self.dims, mesh, strict=True)}


# ----------------------------------------------------------------------------------------
# axis parsing


def axis_spacing(name: str) -> str:
    """"log" for bandwidths and b0 (positive, spanning decades), "lin" otherwise."""
    return "log" if name in LOG_AXES else "lin"


def _check_axis_values(name: str, values: np.ndarray) -> None:
    if name not in AXES:
        raise ValueError(f"axis name={name!r} is not allowed; choose one of {list(AXES)}")
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"axis {name}: values must be a non-empty 1-D list")
    if not np.all(np.isfinite(values)) and not name.startswith("u_max"):
        raise ValueError(f"axis {name}={values.tolist()} is out of range; allowed finite values")
    positive = GAIN_AXES + RATIO_AXES + ("dt", "u_max", "u_max1", "u_max2")
    if name in positive and np.any(values <= 0):
        raise ValueError(f"axis {name}={values[values <= 0].tolist()} is out of range;"
                         " allowed (0, inf)")
    if name in ("payload", "noise", "noise1", "noise2") and np.any(values < 0):
        raise ValueError(f"axis {name}={values[values < 0].tolist()} is out of range;"
                         " allowed [0, inf)")
    if name == "dt" and np.any(values > 0.05):
        raise ValueError(f"axis dt={values[values > 0.05].tolist()} is out of range;"
                         " allowed (0, 0.05]")


def parse_axis(spec: str) -> Axis:
    """Parse ``NAME=LO:HI:N`` (N points, log-spaced for bandwidths and b0, linear otherwise;
    prefix the range with ``lin:`` or ``log:`` to choose) or ``NAME=V1,V2,...``.

    Examples: ``wo=50:1500:64``, ``wc1=5:200:32``, ``payload=0:1.5:4``, ``dt=0.0005,0.001``,
    ``wo=lin:100:1000:10``.
    """
    if "=" not in spec:
        raise ValueError(f"grid spec {spec!r} is not allowed; expected NAME=LO:HI:N or"
                         " NAME=V1,V2,...")
    name, rhs = (s.strip() for s in spec.split("=", 1))
    if name not in AXES:
        raise ValueError(f"grid name={name!r} is not allowed; choose one of {list(AXES)}")
    spacing = axis_spacing(name)
    m = re.fullmatch(r"(?:(lin|log):)?([^:,]+):([^:,]+):([^:,]+)", rhs)
    try:
        if m:
            spacing = m.group(1) or spacing
            lo, hi, n = float(m.group(2)), float(m.group(3)), m.group(4)
            if not n.isdigit() or int(n) < 1:
                raise ValueError(f"grid {name}: N={n!r} is not allowed; allowed integer >= 1")
            n = int(n)
            if spacing == "log":
                if lo <= 0 or hi <= 0:
                    raise ValueError(f"grid {name}: log spacing needs LO, HI > 0, got {rhs!r}")
                values = np.geomspace(lo, hi, n)
            else:
                values = np.linspace(lo, hi, n)
        else:
            values = np.array([float(v) for v in rhs.split(",")])
    except ValueError as exc:
        if str(exc).startswith("grid"):
            raise
        raise ValueError(f"grid spec {spec!r} is not allowed; expected NAME=LO:HI:N or"
                         " NAME=V1,V2,... with numbers") from None
    _check_axis_values(name, values)
    return Axis(name, values)


def _as_axes(axes) -> list[Axis]:
    if isinstance(axes, dict):
        axes = [Axis(k, v) for k, v in axes.items()]
    out = []
    for a in axes:
        a = parse_axis(a) if isinstance(a, str) else Axis(a[0], np.asarray(a[1], float))
        _check_axis_values(a.name, a.values)
        out.append(a)
    names = [a.name for a in out]
    if len(set(names)) != len(names):
        raise ValueError(f"axes {names} are not allowed; each axis name may appear once")
    for tied, pair in (("wc", ("wc1", "wc2")), ("wo", ("wo1", "wo2")), ("b0", ("b01", "b02")),
                       ("noise", ("noise1", "noise2")), ("u_max", ("u_max1", "u_max2")),
                       ("b0_ratio", ("b0_ratio1", "b0_ratio2"))):
        if tied in names and any(p in names for p in pair):
            raise ValueError(f"axes {tied} and {'/'.join(pair)} are not allowed together")
    if "wo_wc" in names and any(n in names for n in ("wo", "wo1", "wo2")):
        raise ValueError("axes wo_wc and wo are not allowed together (wo = wo_wc x wc)")
    if any(n.startswith("b0_ratio") for n in names) and any(n in names
                                                            for n in ("b0", "b01", "b02")):
        raise ValueError("axes b0_ratio and b0 are not allowed together")
    return out


# ----------------------------------------------------------------------------------------
# one point: parameters, then a reducing rollout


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
        b_true = theory.true_input_gains(plant_arm(arm, s), (B0_THETA2,))[0]
        for name in ratio_names:
            j = None if name == "b0_ratio" else int(name[-1]) - 1
            b0 = _set(b0, j, (values[name] * b_true) if j is None else values[name] * b_true[j])
    return gains._replace(wc=wc, wo=wo, b0=b0), s


@dataclass(frozen=True)
class _Static:
    dt: float
    eso: str
    integrator: str
    substeps: int
    steady_start: float
    diverge_threshold: float
    jacobian_samples: tuple
    theta2: tuple
    alpha: tuple = (3.0, 3.0, 1.0)


def _rollout_stats(arm, gains, ref, s, cfg: _Static) -> dict:
    """One closed-loop rollout reduced to the ``FIELDS`` statistics inside ``lax.scan``."""
    guarded, xs, loop0 = guarded_loop(arm, gains, ref, s, dt=cfg.dt, integrator=cfg.integrator,
                                      substeps=cfg.substeps, eso=cfg.eso,
                                      diverge_threshold=cfg.diverge_threshold)
    plant0 = loop0[0]
    f_dtype = ref.q.dtype
    t_ss = cfg.steady_start
    t_delta = theory.theorem1_restart(t_ss, gains.wo, cfg.alpha)  # (2,) Theorem 1's t_r
    t_five = t_ss + theory.theorem2_time(gains.wc)  # (2,) eq. (55) holds from here
    finite_umax = jnp.isfinite(s.u_max)
    z2 = jnp.zeros(2, f_dtype)
    z23 = jnp.zeros((2, 3), f_dtype)
    acc0 = dict(se=jnp.zeros((), f_dtype), emax=jnp.zeros((), f_dtype),
                sej=jnp.zeros((), f_dtype), su=jnp.zeros((), f_dtype),
                umax=jnp.zeros((), f_dtype), nsat=z2, xi_max=z23, xi_ss=z23,
                n_ss=jnp.zeros((), f_dtype), delta=z2, f_prev=z2, xi0=z2,
                tr_max=jnp.zeros((2, 2), f_dtype), xi_r=z23, e_ss=jnp.zeros((2, 2), f_dtype),
                tr_t5=jnp.zeros((2, 2), f_dtype))

    def step(carry, inputs):
        inp, x_ref = inputs
        first_at = partial(theory.is_first_sample, inp.t, inp.k, cfg.dt)
        loop, acc = carry
        loop, ((q, qd, y, u, d, z, f_true), now) = guarded(loop, inp)
        u = jnp.where(now, 0.0, u)
        e = lj.forward_kinematics(arm, q) - x_ref
        se = jnp.sum(e**2)
        xi = jnp.abs(jnp.stack([q, qd, f_true], -1) - z)
        ss = inp.t >= t_ss
        tr = jnp.abs(jnp.stack([inp.q_r - q, inp.qd_r - qd], -1))
        rate = jnp.abs(f_true - acc["f_prev"]) / cfg.dt
        in_delta = (inp.t >= t_delta) & (inp.k > 0)
        sat = finite_umax & (jnp.abs(u) >= s.u_max * (1 - 1e-6))
        acc = dict(
            se=acc["se"] + se, emax=jnp.maximum(acc["emax"], jnp.sqrt(se)),
            sej=acc["sej"] + jnp.sum((q - inp.q_r) ** 2), su=acc["su"] + jnp.sum(u**2),
            umax=jnp.maximum(acc["umax"], jnp.max(jnp.abs(u))),
            nsat=acc["nsat"] + sat,
            xi_max=jnp.where(ss, jnp.maximum(acc["xi_max"], xi), acc["xi_max"]),
            xi_ss=acc["xi_ss"] + jnp.where(ss, xi**2, 0.0), n_ss=acc["n_ss"] + ss,
            delta=jnp.where(in_delta, jnp.maximum(acc["delta"], rate), acc["delta"]),
            f_prev=f_true,
            xi0=jnp.where(inp.k == 0, jnp.abs(q - y) + jnp.abs(qd) + jnp.abs(f_true),
                          acc["xi0"]),
            tr_max=jnp.where(ss, jnp.maximum(acc["tr_max"], tr), acc["tr_max"]),
            xi_r=jnp.where(first_at(t_delta)[:, None], xi, acc["xi_r"]),
            e_ss=jnp.where(first_at(t_ss), tr, acc["e_ss"]),
            tr_t5=jnp.where((inp.t >= t_five)[:, None], jnp.maximum(acc["tr_t5"], tr),
                            acc["tr_t5"]))
        return (loop, acc), None

    ((_, _, diverged, first), acc), _ = jax.lax.scan(step, (loop0, acc0), (xs, ref.x))
    n = ref.t.shape[0]
    inf = jnp.asarray(jnp.inf, f_dtype)
    bad = partial(jnp.where, diverged, inf)
    e0 = jnp.stack([jnp.abs(ref.q[0] - plant0.q), jnp.abs(ref.qd[0] - plant0.qd)], -1)
    out = dict(
        rms_error_m=bad(jnp.sqrt(acc["se"] / n)), max_error_m=bad(acc["emax"]),
        rms_joint_rad=bad(jnp.sqrt(acc["sej"] / n)), rms_torque_Nm=bad(jnp.sqrt(acc["su"] / n)),
        max_torque_Nm=bad(acc["umax"]), diverged=diverged.astype(f_dtype),
        diverged_time_s=jnp.where(first >= 0, first * cfg.dt, jnp.nan).astype(f_dtype),
        sat_fraction=acc["nsat"] / n,
        obs_err_max=bad(acc["xi_max"]),
        obs_err_rms=bad(jnp.sqrt(acc["xi_ss"] / jnp.maximum(acc["n_ss"], 1.0))),
        delta=bad(acc["delta"]), xi_sum0=acc["xi0"],
        track_err_max=bad(acc["tr_max"]), e0=e0, e_s0=jnp.sum(e0, axis=-1),
        xi_start=acc["xi_r"], e_start=acc["e_ss"], track_err_T5=bad(acc["tr_t5"]),
        T1_s=theory.theorem1_time(gains.wo, cfg.alpha), T4_s=t_five - t_ss,
        delta_apriori=theory.reference_disturbance_rate(plant_arm(arm, s), gains.b0, ref, s,
                                                        t_delta),
    )
    return out


def _point_fns(arm, base_gains, ref, scen, names, cfg: _Static):
    """Functions of the point's parameter vector: rollout statistics, linear spectral radius
    and (when ``cfg.jacobian_samples``) the step-Jacobian radius. They are compiled as
    separate programs. The eigenvalues are taken on the host (``_host_radius``): batched
    LAPACK ``geev`` inside a program sharded over several host devices was seen to
    deadlock, and numpy on the host gives the same numbers on any device count."""
    plant = PLANT_OF_INTEGRATOR[cfg.integrator]

    def setup(vec):
        return apply_point(arm, base_gains, scen, {n: vec[i] for i, n in enumerate(names)})

    def stats(vec):
        gains, s = setup(vec)
        out = _rollout_stats(arm, gains, ref, s, cfg)
        out["wc_eff"], out["wo_eff"] = gains.wc, gains.wo
        out["b0_eff"] = jnp.broadcast_to(gains.b0, (2,))
        return out

    def linear(vec):
        gains, s = setup(vec)
        b = theory.true_input_gains(plant_arm(arm, s), jnp.asarray(cfg.theta2, ref.q.dtype))

        def mat(wc, wo, b0, bj):
            return theory.linear_closed_loop(wc, wo, b0, bj, cfg.dt, cfg.eso, gains.alpha,
                                             plant)

        per_joint = jax.vmap(mat)  # over joints
        b0 = jnp.broadcast_to(gains.b0, (2,))
        return {"A_linear": jax.vmap(lambda bb: per_joint(gains.wc, gains.wo, b0, bb))(b),
                "b_range": jnp.stack([jnp.min(b, axis=0), jnp.max(b, axis=0)], -1)}

    def loop(vec):
        gains, s = setup(vec)
        jac = partial(theory.loop_jacobian, arm, gains, ref, scenario=s, dt=cfg.dt,
                      integrator=cfg.integrator, substeps=cfg.substeps, eso=cfg.eso)
        return {"J_loop": jax.vmap(jac)(jnp.asarray(cfg.jacobian_samples))}

    return (stats, linear, loop) if cfg.jacobian_samples else (stats, linear)


# ----------------------------------------------------------------------------------------
# driver


def _points_table(axes: list[Axis], mode: str):
    if mode == "grid":
        grids = np.meshgrid(*[a.values for a in axes], indexing="ij")
        table = np.stack([g.reshape(-1) for g in grids], axis=-1)
        dims = tuple(a.name for a in axes)
        coords = {a.name: np.asarray(a.values) for a in axes}
        shape = tuple(len(a.values) for a in axes)
    elif mode == "list":
        lens = {len(a.values) for a in axes}
        if len(lens) != 1:
            raise ValueError(f"mode='list' needs axes of one length, got "
                             f"{ {a.name: len(a.values) for a in axes} }")
        table = np.stack([a.values for a in axes], axis=-1)
        dims, shape = ("point",), (table.shape[0],)
        coords = {a.name: np.asarray(a.values) for a in axes}
    else:
        raise ValueError(f"mode={mode!r} is not allowed; choose 'grid' or 'list'")
    return table, dims, coords, shape


def _to_host(x) -> np.ndarray:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


_COMPILED: dict = {}  # content key -> jitted point functions (a few entries)


def _digest(tree) -> str:
    """A key for the values of a pytree of arrays (dtypes, shapes and bytes)."""
    h = hashlib.sha1()
    for leaf in jax.tree_util.tree_leaves(tree):
        if jnp.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)  # typed PRNG keys have no numpy form
        a = np.asarray(leaf)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _compiled_fns(arm, gains, ref, scen, names: tuple, cfg: _Static, sharding) -> list:
    """``jit(vmap)`` of ``_point_fns``, the points sharded. The functions close over the
    context (arm, gains, reference, scenario), which XLA then folds as constants the same way
    on any device count (bit-identical results); they are kept across calls keyed on the
    context's values, so a second sweep with the same context does not compile again."""
    key = (_digest((arm, gains, ref, scen)), names, cfg, sharding)
    if key not in _COMPILED:
        if len(_COMPILED) >= 8:
            _COMPILED.clear()
        _COMPILED[key] = [jax.jit(jax.vmap(f), in_shardings=sharding, out_shardings=sharding)
                          for f in _point_fns(arm, gains, ref, scen, list(names), cfg)]
    return _COMPILED[key]


def _evaluate(fns, table: np.ndarray, sharding, chunk: int, bar) -> dict:
    """Run every function in ``fns`` (jit(vmap)) over the rows of ``table`` in padded
    chunks; their output dicts are merged."""
    n = table.shape[0]
    parts: dict[str, list] = {}
    dtype = jnp.result_type(float)
    for lo in range(0, n, chunk):
        rows = table[lo:lo + chunk]
        m = rows.shape[0]
        if m < chunk:  # pad with the last row (valid values), dropped afterwards
            rows = np.concatenate([rows, np.repeat(rows[-1:], chunk - m, axis=0)])
        host = np.asarray(rows, dtype=dtype)
        arr = jax.make_array_from_callback(host.shape, sharding, lambda idx, h=host: h[idx])
        for fn in fns:
            out = fn(arr)
            for k, v in out.items():
                parts.setdefault(k, []).append(_to_host(v)[:m])
        if bar is not None:
            bar.update(m)
    out = {k: np.concatenate(v) for k, v in parts.items()}
    if "A_linear" in out:  # (n, theta, joint, 5, 5) -> worst case over theta, per joint
        out["rho_linear"] = _host_radius(out.pop("A_linear")).max(axis=1)
    if "J_loop" in out:  # (n, samples, 12, 12) -> max over samples
        out["rho_loop"] = _host_radius(out.pop("J_loop")).max(axis=1)
    return out


def _host_radius(mats: np.ndarray) -> np.ndarray:
    """Spectral radius of a stack of square matrices (numpy); inf where not finite."""
    ok = np.all(np.isfinite(mats), axis=(-2, -1))
    safe = np.where(ok[..., None, None], mats, 0.0)
    rho = np.max(np.abs(np.linalg.eigvals(safe.astype(np.float64))), axis=-1)
    return np.where(ok, rho, np.inf).astype(mats.dtype)


def _add_bounds(results: dict, alpha) -> None:
    """Theorem 1 and 2 bounds from the measured statistics, for all points at once.

    Computed after the sharded rollouts, on one device and one array shape, so that the
    bounds are bit-identical whatever the device count."""
    results.pop("e0")
    bounds = theory.window_bounds(results["wo_eff"], results["wc_eff"], results["delta"],
                                  results["delta_apriori"], results["xi_start"],
                                  results["e_start"], alpha)
    div = results["diverged"] > 0.5
    for name, v in bounds.items():
        v = np.asarray(v, results["delta"].dtype)
        results[name] = np.where(div.reshape(div.shape + (1,) * (v.ndim - 1)), np.inf, v)


def sweep(axes, *, mode: str = "grid", arm: lj.ArmParams | None = None,
          gains: lj.LADRCGains | None = None, scenario: str | lj.Scenario = "nominal",
          plan: lj.OctagonPlan = lj.OctagonPlan(), reference=None, dt: float = 1e-3,
          eso: str = "zoh",
          integrator: str = "rk4", substeps: int = 1, steady_start: float = 0.5,
          diverge_threshold: float = float(np.pi), chunk_size: int = 256,
          jacobian_samples: int = 8, theta2=theory.OCTAGON_THETA2, devices=None,
          progress: bool | None = None) -> SweepResult:
    """Evaluate the LADRC closed loop over a grid or list of parameter points.

    Parameters
    ----------
    axes : {name: values} or a list of ``Axis`` / ``"NAME=LO:HI:N"`` strings (module doc).
    mode : "grid" (Cartesian product) or "list" (zipped, equal lengths).
    arm : nominal arm; default ``ArmParams()``.
    gains : base LADRC gains the axes override; default Table 1 (``paper_gains``).
    scenario : scenario name (built with ``plan``) or a ``Scenario``.
    plan : octagon timing of the reference (and of a named scenario's pulses).
    reference : optional ``reference(dt) -> Reference`` used instead of the octagon.
    dt : control period (s) unless ``dt`` is an axis.
    eso, integrator, substeps : as in ``simulate``.
    steady_start : start of the window (s) in which steady-state errors are measured (T1).
    diverge_threshold : joint error (rad) that counts as divergence.
    chunk_size : points per device per compiled batch (at most the number of points).
    jacobian_samples : number of reference samples for ``rho_loop`` (0: skip).
    theta2 : samples (rad) for the worst case of ``rho_linear``.
    devices : devices to shard over; default all (``jax.devices()``).
    progress : tqdm bar on stderr (None: only when stderr is a terminal).

    Returns
    -------
    SweepResult with the fields of ``FIELDS``.
    """
    from tqdm import tqdm

    arm = lj.ArmParams() if arm is None else arm
    gains = lj.paper_gains("simulation")[0] if gains is None else gains
    lj.check_arm(arm)
    lj.check_gains(gains)
    if not isinstance(gains, lj.LADRCGains):
        raise TypeError(f"gains must be LADRCGains, got {type(gains).__name__}")
    scen = lj.scenario(scenario, plan=plan) if isinstance(scenario, str) else scenario
    lj.check_scenario(scen)
    if eso not in lj.ESO_METHODS:
        raise ValueError(f"eso={eso!r} is not allowed; choose one of {lj.ESO_METHODS}")
    if integrator not in lj.INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} is not allowed; choose one of"
                         f" {lj.INTEGRATORS}")
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size={chunk_size!r} is out of range; allowed integers >= 1")
    axes = _as_axes(axes)
    if not axes:
        raise ValueError("axes=[] is not allowed; give at least one axis")
    table, dims, coords, shape = _points_table(axes, mode)
    names = [a.name for a in axes]
    devs = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.array(devs), ("points",))
    sharding = NamedSharding(mesh, PartitionSpec("points"))
    # the per-device batch depends on chunk_size and the number of points only, never on the
    # device count, so every device runs the same program shape and results are identical
    chunk = min(chunk_size, table.shape[0]) * len(devs)
    arm_a, gains_a = lj.as_arrays(arm), lj.as_arrays(gains)
    dt_col = names.index("dt") if "dt" in names else None
    dts = np.unique(table[:, dt_col]) if dt_col is not None else np.array([dt])
    results: dict[str, np.ndarray] = {}
    bar = tqdm(total=table.shape[0], desc="sweep", unit="pt", file=sys.stderr,
               disable=(not sys.stderr.isatty()) if progress is None else not progress)
    try:
        for dt_v in dts:
            dt_v = float(dt_v)
            rows = (np.flatnonzero(table[:, dt_col] == dt_v) if dt_col is not None
                    else np.arange(table.shape[0]))
            ref = (lj.octagon_reference(arm, dt=dt_v, plan=plan) if reference is None
                   else reference(dt_v))
            n = ref.t.shape[0]
            js = tuple(int(k) for k in np.linspace(0, n - 1, jacobian_samples + 2)[1:-1])
            cfg = _Static(dt_v, eso, integrator, substeps, float(steady_start),
                          float(diverge_threshold), js, tuple(float(x) for x in theta2),
                          tuple(float(a) for a in np.asarray(gains.alpha)))
            pnames = [nm for nm in names if nm != "dt"]
            sub = table[rows][:, [names.index(nm) for nm in pnames]]
            fns = _compiled_fns(arm_a, gains_a, ref, scen, tuple(pnames), cfg, sharding)
            part = _evaluate(fns, sub, sharding, chunk, bar)
            for k, v in part.items():
                if k not in results:
                    results[k] = np.empty((table.shape[0],) + v.shape[1:], v.dtype)
                results[k][rows] = v
    finally:
        bar.close()
    _add_bounds(results, gains.alpha)
    if "rho_loop" not in results:
        results["rho_loop"] = np.full(table.shape[0], np.nan, results["rms_error_m"].dtype)
    data = {k: results[k].reshape(shape + results[k].shape[1:]) for k in FIELDS}
    attrs = dict(mode=mode, dt=float(dt), eso=eso, integrator=integrator, substeps=substeps,
                 steady_start=float(steady_start), diverge_threshold=float(diverge_threshold),
                 arm={k: np.asarray(v).tolist() for k, v in arm._asdict().items()},
                 gains={k: np.asarray(v).tolist() for k, v in gains._asdict().items()},
                 scenario=scenario if isinstance(scenario, str) else "custom",
                 plan={k: np.asarray(v).tolist() for k, v in plan._asdict().items()},
                 jacobian_samples=int(jacobian_samples), n_devices=len(devs),
                 b0_ratio_theta2=B0_THETA2, dtype=str(jnp.result_type(float)),
                 noise_std=np.asarray(scen.noise_std).tolist(),
                 u_max=[float(x) for x in np.asarray(scen.u_max)])
    return SweepResult(dims, coords, data, {k: FIELDS[k] for k in FIELDS}, attrs)


# ----------------------------------------------------------------------------------------
# files


def save_npz(result: SweepResult, path) -> Any:
    """Write the result as one ``.npz`` atomically: ``data/<field>``, ``coord/<axis>`` and a
    JSON ``meta`` entry (dims, extra_dims, attrs). ``load_npz`` reads it back."""
    meta = json.dumps(json_safe(dict(dims=list(result.dims), extra_dims=result.extra_dims,
                                     attrs=result.attrs)))
    arrays = {f"data/{k}": v for k, v in result.data.items()}
    arrays.update({f"coord/{k}": np.asarray(v) for k, v in result.coords.items()})
    arrays["meta"] = np.array(meta)

    def write(f):
        np.savez(f, **arrays)

    return atomic_write(path, write, mode="wb")


def load_npz(path) -> SweepResult:
    """Read a file written by ``save_npz``."""
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        data = {k[5:]: z[k] for k in z.files if k.startswith("data/")}
        coords = {k[6:]: z[k] for k in z.files if k.startswith("coord/")}
    return SweepResult(tuple(meta["dims"]), coords, data,
                       {k: tuple(v) for k, v in meta["extra_dims"].items()}, meta["attrs"])


def _column_names(name: str, trailing: tuple, shape: tuple) -> list[str]:
    if not trailing:
        return [name]
    labels = []
    for idx in itertools.product(*[range(s) for s in shape]):
        parts = []
        for d, i in zip(trailing, idx, strict=True):
            parts.append(f"j{i + 1}" if d == "joint" else f"i{i + 1}" if d.startswith(
                "component") else f"{d}{i}")
        labels.append(name + "_" + "_".join(parts))
    return labels


def csv_text(result: SweepResult) -> str:
    """The result as CSV text: one row per point, axis columns then every field flattened
    (``obs_err_max_j2_i3`` = joint 2, component 3)."""
    pts = result.points()
    n = int(np.prod(result.shape))
    cols, header = [], []
    for k, v in pts.items():
        header.append(k)
        cols.append(np.asarray(v, float).reshape(n, 1))
    for k, v in result.data.items():
        trailing = result.extra_dims.get(k, ())
        flat = np.asarray(v, float).reshape(n, -1)
        header += _column_names(k, tuple(trailing), v.shape[len(result.dims):])
        cols.append(flat)
    table = np.concatenate(cols, axis=1)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in table:
        w.writerow([repr(float(x)) if np.isfinite(x) else ("nan" if np.isnan(x) else
                                                           ("inf" if x > 0 else "-inf"))
                    for x in row])
    return buf.getvalue()


def save_csv(result: SweepResult, path) -> Any:
    """Write ``csv_text(result)`` atomically."""
    text = csv_text(result)
    return atomic_write(path, lambda f: f.write(text))


# ----------------------------------------------------------------------------------------
# analysis of a result: slopes, monotonicity and its failures, boundary agreement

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
    """Fractions of the regime's points with ``measured`` <= ``bound`` (module doc)."""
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
