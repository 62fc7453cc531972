"""Figures of rollouts (tracking, torque, disturbance, observer; cf. the paper's Figures 5-7)
and of loop margins (``ladrc-jax analyze``)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

COLORS = {"reference": "k", "LADRC": "tab:red", "PID": "tab:blue"}
PULSE_COLOR = "0.85"


def _traj_np(out):
    return {k: np.asarray(getattr(out, k)) for k in ("t", "x", "x_ref", "u", "d", "eso", "f_true")}


def _colors(runs: dict) -> dict:
    """A colour per run label: the fixed ones for LADRC / PID, the colour cycle otherwise."""
    return {label: COLORS.get(label, f"C{i}") for i, label in enumerate(runs)}


def pulse_spans(t, d) -> list:
    """[(start, end)] (s) of the intervals where the disturbance torque d (n, 2) is non-zero."""
    on = np.any(np.asarray(d) != 0, axis=-1).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on, [0]])))
    t = np.asarray(t)
    dt = t[1] - t[0] if t.size > 1 else 0.0
    return [(t[a], t[b - 1] + dt) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _shade(ax, spans, events=None):
    for a, b in spans:
        ax.axvspan(a, b, color=PULSE_COLOR, lw=0, zorder=0)
    for te in np.atleast_1d(events) if events is not None else ():
        ax.axvline(te, color="gray", ls=":", lw=0.8)


def tracking_figure(runs: dict, title: str = "", events=None):
    """Tracking errors, torques and disturbance, and the observer's disturbance-estimate error.

    Panels (time on every x axis, disturbance pulses shaded): x and y Cartesian error (mm),
    as in the paper's Figure 5 (b, d); torque u_j of each joint (N m) with the disturbance
    torque d_j; the error of the observer's total-disturbance estimate, z3_j - f_j
    (rad/s^2), against the exact ``f_true`` (runs without an observer, PID, are left out;
    the row is dropped when no run has one).

    Parameters
    ----------
    runs : {label: Trajectory}, e.g. {"LADRC": out1, "PID": out2}; same time base.
    title : figure title (name the scenario and its parameters there).
    events : optional (K,) extra times (s) marked by dotted vertical lines.

    Returns
    -------
    matplotlib Figure.
    """
    data = {label: _traj_np(out) for label, out in runs.items()}
    colors = _colors(runs)
    observed = [label for label, d in data.items() if np.any(d["eso"] != 0)]
    rows = 3 if observed else 2
    fig, axes = plt.subplots(rows, 2, figsize=(10, 2.3 * rows + 0.8), sharex=True,
                             layout="constrained")
    first = next(iter(data.values()))
    spans = pulse_spans(first["t"], first["d"])
    for k, (label, d) in enumerate(data.items()):
        e = (d["x"] - d["x_ref"]) * 1e3
        style = dict(color=colors[label], label=label, zorder=2 + len(data) - k)  # first on top
        for j in range(2):
            axes[0, j].plot(d["t"], e[:, j], lw=0.9, **style)
            axes[1, j].plot(d["t"], d["u"][:, j], lw=0.8, **style)
            if label in observed:
                axes[2, j].plot(d["t"], d["eso"][:, j, 2] - d["f_true"][:, j], lw=0.8, **style)
    for j in range(2):
        if np.any(first["d"][:, j] != 0):
            axes[1, j].plot(first["t"], first["d"][:, j], color="k", lw=1.2, ls="--",
                            label="disturbance torque $d_j$", zorder=10)
    names = ("x", "y")
    for j in range(2):
        axes[0, j].set_ylabel(f"${names[j]} - {names[j]}_r$ (mm)")
        axes[0, j].set_title(f"{names[j]} tracking error")
        axes[1, j].set_ylabel(f"$u_{j + 1}$ (N m)")
        axes[1, j].set_title(f"joint {j + 1} torque")
        if observed:
            axes[2, j].set_ylabel(r"$\hat z_3 - f$ (rad/s$^2$)")
            axes[2, j].set_title(f"joint {j + 1}: observer error of the total disturbance f")
    for ax in axes.flat:
        _shade(ax, spans, events)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    for h, lab in zip(*axes[1, 1].get_legend_handles_labels(), strict=True):
        if lab not in labels:
            handles.append(h)
            labels.append(lab)
    if spans:
        handles.append(Patch(color=PULSE_COLOR, label="disturbance pulse"))
        labels.append("disturbance pulse")
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(title)
    return fig


def _log_floor(values, q: float = 2.0) -> float:
    """A log-axis bottom from the data: half the q-th percentile of the positive values
    (so an exactly or nearly zero error at t = 0 does not stretch the axis)."""
    v = np.concatenate([np.ravel(x) for x in values])
    v = v[np.isfinite(v) & (v > 0)]
    return 0.5 * float(np.percentile(v, q)) if v.size else 1e-6


def error_figure(runs: dict, title: str = "", events=None):
    """Euclidean Cartesian error |x - x_ref| (mm, log scale) against time, one line per run
    (cf. the paper's Figure 7), disturbance pulses shaded."""
    fig, ax = plt.subplots(figsize=(10, 3.4), layout="constrained")
    colors = _colors(runs)
    errs = []
    first = None
    for label, out in runs.items():
        d = _traj_np(out)
        first = d if first is None else first
        err = np.linalg.norm(d["x"] - d["x_ref"], axis=-1) * 1e3
        errs.append(err)
        ax.plot(d["t"], err, color=colors[label], lw=1, label=label)
    spans = pulse_spans(first["t"], first["d"])
    _shade(ax, spans, events)
    ax.set_yscale("log")
    ax.set_ylim(bottom=_log_floor(errs))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$|x - x_r|$ (mm)")
    ax.grid(alpha=0.3, which="both")
    handles, labels = ax.get_legend_handles_labels()
    if spans:
        handles.append(Patch(color=PULSE_COLOR, label="disturbance pulse"))
    ax.legend(handles=handles, fontsize=8)
    ax.set_title(title)
    return fig


# ------------------------------------------------------------------------------------------
# loop margins (ladrc-jax analyze)

JOINT_COLORS = ("tab:blue", "tab:orange")


def _curve_label(c) -> str:
    state = "" if c["stable"] else ", UNSTABLE"
    return (f"joint {c['joint']}: $\\theta_2$ = {c['theta2']:.2f} rad, {c['payload']:g} kg,"
            f" b = {c['b']:.3g} rad/s$^2$/(N m){state}")


def _plotted(c):
    """omega and the responses without the last grid point, the Nyquist frequency, where
    the exact plant's zero at z = -1 leaves L at rounding level (its phase meaningless)."""
    return {k: (v[:-1] if isinstance(v, np.ndarray) else v) for k, v in c.items()}


def _info(ax, rows, x=0.01, y=0.03, va="bottom", step=0.055):
    """Coloured lines of text stacked in axes coordinates; rows = [(text, colour)]."""
    for k, (text, color) in enumerate(rows):
        yy = y + (len(rows) - 1 - k) * step if va == "bottom" else y - k * step
        ax.text(x, yy, text, transform=ax.transAxes, color=color, fontsize=8, va=va,
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1))


def _phase_deg(c):
    """Unwrapped phase of L (deg), shifted by a multiple of 360 so that the phase at the
    gain crossover (else at the lowest frequency) lies in (-360, 0]."""
    ph = np.degrees(np.unwrap(np.angle(c["L"])))
    w_gc = c["margins"]["crossover_rad_s"]
    i = int(np.argmin(np.abs(np.log(c["omega"] / w_gc)))) if np.isfinite(w_gc) else 0
    return ph - 360.0 * np.ceil(ph[i] / 360.0)


def phase_crossovers(omega, L):
    """(omega (rad/s), gain margin dB) at each crossing of the negative real axis, by linear
    interpolation of Im L between grid points (for marking the figures)."""
    im, re = np.imag(L), np.real(L)
    i = np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (np.minimum(re[:-1], re[1:]) < 0)
                   & (im[:-1] != 0))[0]
    f = im[i] / (im[i] - im[i + 1])
    lw = np.log(omega[i]) + f * (np.log(omega[i + 1]) - np.log(omega[i]))
    mag = np.abs(L[i]) ** (1 - f) * np.abs(L[i + 1]) ** f
    return np.exp(lw), -20 * np.log10(mag)


def _nearest(ws, gms, target):
    if not np.isfinite(target) or ws.size == 0:
        return None
    k = int(np.argmin(np.abs(gms - target)))
    return (ws[k], gms[k]) if abs(gms[k] - target) < 0.5 else None


def bode_figure(curves, title: str = ""):
    """|L| (dB) and the phase of L (deg) against omega (rad/s), one colour per joint, with
    the gain crossover and phase margin, and the phase crossovers and gain margins, marked."""
    fig, (ax_m, ax_p, ax_t) = plt.subplots(3, 1, figsize=(9, 8.8), layout="constrained",
                                           gridspec_kw=dict(height_ratios=[3, 3, 0.9]))
    ax_p.sharex(ax_m)
    ax_m.tick_params(labelbottom=False)
    ax_t.axis("off")
    rows_m, rows_p = [], []
    for c, color in zip(curves, JOINT_COLORS, strict=False):
        m = c["margins"]
        c = _plotted(c)
        w, L = c["omega"], c["L"]
        mag = 20 * np.log10(np.abs(L))
        ph = _phase_deg(c)
        ax_m.semilogx(w, mag, color=color, lw=1.4, label=_curve_label(c))
        ax_p.semilogx(w, ph, color=color, lw=1.4)
        j = c["joint"]
        if not c["stable"]:
            rows_m.append((f"joint {j}: unstable, no margins", color))
            continue
        w_gc, pm = m["crossover_rad_s"], m["phase_margin_deg"]
        if np.isfinite(w_gc):
            ph_gc = np.interp(np.log(w_gc), np.log(w), ph)
            ax_m.plot([w_gc], [0.0], "o", color=color, ms=6)
            ax_p.plot([w_gc, w_gc], [ph_gc - pm, ph_gc], color=color, lw=3, alpha=0.5)
            ax_p.plot([w_gc], [ph_gc], "o", color=color, ms=6)
            rows_p.append((f"joint {j}: PM = {pm:.1f}° at $\\omega_{{gc}}$ = {w_gc:.3g} rad/s"
                           f" (delay margin {m['delay_margin_s'] * 1e3:.2f} ms ="
                           f" {m['delay_margin_samples']:.2f} samples)", color))
        else:
            rows_p.append((f"joint {j}: no gain crossover", color))
        ws, gms = phase_crossovers(w, L)
        text = []
        for key, name in (("gain_margin_up_db", "GM$_+$"), ("gain_margin_down_db", "GM$_-$")):
            hit = _nearest(ws, gms, m[key])
            if hit is None:
                text.append(f"{name} none")
                continue
            wp, gm = hit
            ax_m.plot([wp, wp], [0.0, -gm], color=color, lw=3, alpha=0.5)
            ax_m.plot([wp], [-gm], "s", color=color, ms=5)
            ax_p.plot([wp], [np.interp(np.log(wp), np.log(w), ph)], "s", color=color, ms=5)
            text.append(f"{name} = {m[key]:+.1f} dB at $\\omega$ = {wp:.3g} rad/s")
        rows_m.append((f"joint {j}: " + ", ".join(text), color))
    ax_m.axhline(0.0, color="k", lw=0.8)
    lo, hi = ax_p.get_ylim()
    for k in range(int(np.floor((lo + 180) / 360)), int(np.ceil((hi + 180) / 360)) + 1):
        ax_p.axhline(-180.0 + 360.0 * k, color="k", lw=0.8, ls="--")
    ax_p.set_ylim(lo, hi)
    ax_m.set_ylim(max(ax_m.get_ylim()[0], -80), min(ax_m.get_ylim()[1], 120))
    ax_m.set_ylabel("|L| (dB)")
    ax_p.set_ylabel(r"phase $\varphi$ of L (deg)")
    ax_p.set_xlabel(r"$\omega$ (rad/s)")
    for ax in (ax_m, ax_p):
        ax.grid(alpha=0.3, which="both")
    ax_m.legend(loc="upper right", fontsize=8)
    _info(ax_t, rows_m + rows_p + [
        ("dashed: -180° (mod 360°); circle: gain crossover (|L| = 0 dB), its bar the phase"
         " margin; square: phase crossover, its bar the gain margin", "0.3")],
        x=0.0, y=1.0, va="top", step=0.2)
    fig.suptitle(title or "Loop L = -C P broken at the plant input", fontsize=11)
    return fig


def nyquist_figure(curves, title: str = ""):
    """L in the complex plane near -1, the unit circle and, per joint, the circle of radius
    1/Ms around -1 (the closest approach of L)."""
    fig, ax = plt.subplots(figsize=(8.5, 7.5), layout="constrained")
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="0.5", lw=0.8, ls="--", label="unit circle |L| = 1")
    for c, color in zip(curves, JOINT_COLORS, strict=False):
        m = c["margins"]
        L = _plotted(c)["L"]
        ax.plot(L.real, L.imag, color=color, lw=1.4, label=_curve_label(c))
        ax.plot(L.real, -L.imag, color=color, lw=0.8, ls=":", alpha=0.7)
        k = int(np.argmin(np.abs(1 + L)))
        if np.isfinite(m["ms"]) and m["ms"] > 0:
            r = 1.0 / m["ms"]
            ax.plot(-1 + r * np.cos(t), r * np.sin(t), color=color, lw=1.0, ls="-.",
                    label=f"radius 1/Ms = {r:.2f} around -1 (joint {c['joint']}, Ms ="
                    f" {m['ms']:.2f})")
            ax.plot([-1, L[k].real], [0, L[k].imag], color=color, lw=0.8)
        # arrow in the direction of increasing omega, just after the closest approach
        k2 = min(k + 40, L.size - 1)
        ax.annotate("", xy=(L[k2].real, L[k2].imag), xytext=(L[k].real, L[k].imag),
                    arrowprops=dict(arrowstyle="->", color=color, lw=1.5))
    ax.plot([-1], [0], "k+", ms=12, mew=2)
    ax.annotate("-1", (-1, 0), xytext=(-14, 6), textcoords="offset points")
    ax.set_xlim(-3.0, 1.5)
    ax.set_ylim(-2.25, 2.25)
    ax.set_aspect("equal")
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.grid(alpha=0.3)
    ax.set_xlabel(r"Re $L(e^{j\omega T})$ (dimensionless: N m per N m)")
    ax.set_ylabel(r"Im $L(e^{j\omega T})$ (dimensionless)")
    ax.legend(loc="lower left", fontsize=7)
    ax.text(0.99, 0.99, "solid: $\\omega$ > 0 (arrow: increasing $\\omega$); dotted: $\\omega$ < 0"
            "\nstraight segment: closest approach to -1", transform=ax.transAxes, ha="right",
            va="top", fontsize=7, color="0.3")
    fig.suptitle(title or "Nyquist plot of L near -1", fontsize=11)
    return fig


def sensitivity_figure(curves, title: str = ""):
    """|S| and |T| (dB) against omega (rad/s) per joint, Ms marked."""
    fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
    rows = []
    for c, color in zip(curves, JOINT_COLORS, strict=False):
        m = c["margins"]
        c = _plotted(c)
        w = c["omega"]
        ax.semilogx(w, 20 * np.log10(np.abs(c["S"])), color=color, lw=1.4,
                    label=f"|S|, {_curve_label(c)}")
        ax.semilogx(w, 20 * np.log10(np.abs(c["T"])), color=color, lw=1.0, ls="--",
                    label=f"|T|, joint {c['joint']}")
        if np.isfinite(m["ms"]):
            db = 20 * np.log10(m["ms"])
            ax.plot([m["ms_rad_s"]], [db], "v", color=color, ms=8)
            rows.append((f"joint {c['joint']}: Ms = {m['ms']:.2f} ({db:.1f} dB) at $\\omega$ ="
                         f" {m['ms_rad_s']:.3g} rad/s", color))
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhline(20 * np.log10(2.0), color="0.5", lw=0.8, ls=":")
    lo, hi = ax.get_ylim()
    ax.set_ylim(max(lo, -60), max(min(hi, 40), 22))
    ax.annotate("Ms = 2 (6 dB)", (ax.get_xlim()[0], 20 * np.log10(2.0)), xytext=(4, 3),
                textcoords="offset points", fontsize=7, color="0.4")
    ax.set_xlabel(r"$\omega$ (rad/s)")
    ax.set_ylabel("magnitude (dB)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="lower left", fontsize=7)
    _info(ax, rows + [("triangle: peak sensitivity Ms = max |S|", "0.3")], x=0.99, y=0.97,
          va="top")
    for t in ax.texts[-len(rows) - 1:]:
        t.set_ha("right")
    fig.suptitle(title or "Sensitivity S = 1/(1+L) and complementary sensitivity T = L/(1+L)",
                 fontsize=11)
    return fig


WHERE = "each joint at its envelope point of largest Ms (of largest radius if none is stable)"


def margin_figures(curves, title: str = "") -> dict:
    """{"bode.png", "nyquist.png", "sensitivity.png"} figures of ``analysis`` curves."""
    head = f"{title}: " if title else ""
    return {"bode.png": bode_figure(curves, f"{head}loop L = -C P broken at the plant input\n"
                                            f"{WHERE}"),
            "nyquist.png": nyquist_figure(curves, f"{head}Nyquist plot of L near -1\n{WHERE}"),
            "sensitivity.png": sensitivity_figure(
                curves, f"{head}S = 1/(1+L), T = L/(1+L)\n{WHERE}")}
