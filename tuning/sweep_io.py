"""Sweep results: the labelled ``SweepResult``, its fields, and its files.

Results
-------
``SweepResult``: labelled arrays (``dims``, ``coords``, ``data`` with trailing dimensions
named in ``extra_dims``, and ``attrs``), saved atomically by ``save_npz`` / ``save_csv``.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ladrc_jax.io import atomic_write, json_safe

__all__ = ["FIELDS", "FIELD_DOCS", "DIM_SIZES", "field_shape", "SweepResult", "save_npz",
           "load_npz", "csv_text", "save_csv"]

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
