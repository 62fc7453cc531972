"""Figures of a sweep result: the error heatmap with the predicted stability boundary, the
observer errors against the Theorem 1 bound, the tracking errors against Theorem 2's."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tuning.sweep_analysis import (
    grid_axes,
    observer_slopes,
    slice_at_middle,
    squeeze,
    wc_axis_name,
    wo_axis_name,
)
from tuning.sweep_axes import axis_spacing

__all__ = ["heatmap_figure", "observer_figure", "tracking_figure", "write_figures"]

def _math_at(label: str) -> str:
    """``"wc=32.6"`` as ``"$\\omega_c$ = 32.6"`` (a figure's fixed-axis note)."""
    from tuning.axis_labels import AXES_TABLE

    parts = []
    for item in filter(None, label.split(", ")):
        name, _, value = item.partition("=")
        sym = AXES_TABLE[name][1] if name in AXES_TABLE else rf"\mathrm{{{name}}}"
        parts.append(f"${sym}$ = {value}")
    return ", ".join(parts)


def heatmap_figure(result):
    """RMS error over the first two multi-valued axes, with the rho = 1 contours."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    r = squeeze(result)
    ya, xa = r.dims[0], r.dims[1]
    extra = tuple(len(r.coords[d]) // 2 for d in r.dims[2:])
    sel = (slice(None), slice(None)) + extra
    x, y = r.coords[xa], r.coords[ya]
    rms = np.asarray(r.data["rms_error_m"][sel], float) * 1e3
    div = r.data["diverged"][sel] > 0.5
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Patch

    from tuning.axis_labels import axis_label

    fig, ax = plt.subplots(figsize=(7.5, 6.4), layout="constrained")
    Z = np.where(div | ~np.isfinite(rms), np.nan, np.maximum(rms, 1e-12))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.75")
    mesh = ax.pcolormesh(x, y, Z, shading="nearest", cmap=cmap,
                         norm=LogNorm() if np.any(np.isfinite(Z)) else None)
    fig.colorbar(mesh, ax=ax, label="RMS Cartesian error (mm)")
    rho = np.max(r.data["rho_linear"][sel], axis=-1)
    handles = [Patch(color="0.75", label="diverged")] if np.any(div) else []
    if np.nanmin(rho) < 1 < np.nanmax(rho):
        ax.contour(x, y, rho, levels=[1.0], colors="w", linestyles="--", linewidths=1.5)
        handles.append(Line2D([], [], color="w", ls="--",
                              label=r"linear loop: spectral radius $\rho = 1$"))
    rl = r.data["rho_loop"][sel]
    if np.all(np.isfinite(rl)) and np.min(rl) < 1 < np.max(rl):
        ax.contour(x, y, rl, levels=[1.0], colors="r", linewidths=1.5)
        handles.append(Line2D([], [], color="r", label=r"nonlinear step Jacobian: $\rho = 1$"))
    for a, name in ((ax.set_xscale, xa), (ax.set_yscale, ya)):
        if axis_spacing(name) == "log":
            a("log")
    ax.set_xlabel(axis_label(xa))
    ax.set_ylabel(axis_label(ya))
    if handles:  # below the axes: inside it would hide cells
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
                   facecolor="0.45", labelcolor="w")
    fixed = [f"{d}={result.coords[d][0]:.4g}" for d in result.dims
             if d != "point" and len(result.coords[d]) == 1]
    at = _math_at(", ".join([f"{d}={r.coords[d][i]:.4g}"
                             for d, i in zip(r.dims[2:], extra, strict=True)] + fixed))
    ax.set_title(f"RMS error, {r.attrs.get('eso')} observer, scenario {r.attrs.get('scenario')}"
                 + (f"\n({at})" if at else ""))
    return fig


def observer_figure(result):
    """Measured steady observer errors vs wo (log-log) with the Theorem 1 bound."""
    import matplotlib.pyplot as plt

    from tuning.assumptions import outside_assumptions

    r = squeeze(result)
    wo = wo_axis_name(r.dims)
    idx, label = slice_at_middle(r, wo)
    x = r.data["wo_eff"][idx]
    err, sig = r.data["obs_err_max"][idx], r.data["sigma"][idx]
    ok = r.data["diverged"][idx] < 0.5
    slopes = observer_slopes(r, wo, idx)["slopes"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), layout="constrained")
    units = ("rad", "rad/s", "rad/s$^2$")
    for i, ax in enumerate(axes):
        for j, c in ((0, "tab:blue"), (1, "tab:red")):
            ax.loglog(x[ok, j], err[ok, j, i], "o-", ms=3, color=c,
                      label=f"joint {j + 1} measured (slope {slopes[j][i]:.2f})")
            ax.loglog(x[ok, j], sig[ok, j, i], "--", color=c,
                      label=rf"joint {j + 1} bound $\sigma_{i + 1}$ (38)")
        ax.set_xlabel(r"$\omega_o$ (rad/s)")
        ax.set_ylabel(rf"max $|\tilde\xi_{i + 1}|$ ({units[i]}), $t \geq T_1$")
        ax.set_title(rf"$i = {i + 1}$ (eq. 38: $O(\omega_o^{{-{3 - i}}})$)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    outside = outside_assumptions(r)
    note = (f"\noutside its assumptions: {'; '.join(o.split(' (')[0] for o in outside)}"
            if outside else "")
    fig.suptitle(rf"Theorem 1: steady observer error vs $\omega_o$ ({_math_at(label)}){note}")
    return fig


def tracking_figure(result):
    """Steady joint tracking error vs wc with the Theorem 2 bounds."""
    import matplotlib.pyplot as plt

    r = squeeze(result)
    wc = wc_axis_name(r.dims)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    if "wo_wc" in r.dims:
        k = r.dims.index("wo_wc")
        lines = [(i, rf"$\omega_o/\omega_c$ = {v:g}") for i, v in enumerate(r.coords["wo_wc"])]
    else:
        lines = [(None, "")]
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(lines)))
    for (li, lab), col in zip(lines, colors, strict=True):
        if li is None:
            idx, label = slice_at_middle(r, wc)
        else:
            idx = [len(r.coords[d]) // 2 for d in r.dims]
            idx[r.dims.index(wc)] = slice(None)
            idx[k] = li
            idx = tuple(idx)
            label = lab
        x = r.data["wc_eff"][idx][:, 1]
        ok = r.data["diverged"][idx] < 0.5
        for j, ax in enumerate(axes):
            e = r.data["track_err_max"][idx][:, j, 0]
            ax.loglog(x[ok], e[ok], "o-", ms=3, color=col, label=f"measured {label}")
            ax.loglog(x[ok], r.data["lambda_paper"][idx][ok, j, 0], ":", color=col,
                      label=rf"eq. (55) $\lambda_1$ {label}")
            ax.loglog(x[ok], r.data["lambda_steady"][idx][ok, j, 0], "--", color=col,
                      label=f"from (46) {label}")
    for j, ax in enumerate(axes):
        ax.set_xlabel(r"$\omega_c$ (rad/s)")
        ax.set_ylabel(rf"max $|e_1|$, joint {j + 1} (rad), $t \geq T_1$")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.suptitle(r"Theorem 2: tracking error vs $\omega_c$" + (
        "" if lines[0][0] is not None else f" ({_math_at(label)})"))
    return fig


def write_figures(result, out) -> list:
    """Write the figures that apply to a grid result into directory ``out``: the heatmap
    (two or more multi-valued axes), the observer errors (a wo axis) and the tracking errors
    (a wc axis). Returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ladrc_jax.io import save_figure

    r = squeeze(result)
    figures = []
    if len(grid_axes(result)) >= 2:
        figures.append(("heatmap.png", heatmap_figure))
    if wo_axis_name(r.dims) not in (None, "wo_wc"):
        figures.append(("observer_error.png", observer_figure))
    if wc_axis_name(r.dims) is not None:
        figures.append(("tracking_error.png", tracking_figure))
    for name, make in figures:
        fig = make(result)
        save_figure(fig, Path(out) / name)
        plt.close(fig)
    return [name for name, _ in figures]
