"""Figures analogous to the paper's Figures 5-7: x and y tracking, errors, the octagon."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

COLORS = {"reference": "k", "LADRC": "tab:red", "PID": "tab:blue"}


def _traj_np(out):
    return {k: np.asarray(getattr(out, k)) for k in ("t", "x", "x_ref")}


def tracking_figure(runs: dict, title: str = "", events=None):
    """Five panels like the paper's Figure 5: x(t), x error, y(t), y error, path in the plane.

    Parameters
    ----------
    runs : {label: Trajectory}, e.g. {"LADRC": out1, "PID": out2}.
    title : figure title.
    events : optional (K,) times (s) of disturbance pulses, drawn as vertical lines.

    Returns
    -------
    matplotlib Figure.
    """
    fig = plt.figure(figsize=(12, 7.5), layout="constrained")
    gs = fig.add_gridspec(2, 3)
    ax_x, ax_ex = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
    ax_y, ax_ey = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])
    ax_p = fig.add_subplot(gs[:, 2])
    first = _traj_np(next(iter(runs.values())))
    t = first["t"]
    for ax, i in ((ax_x, 0), (ax_y, 1)):
        ax.plot(t, first["x_ref"][:, i] * 1e3, color="k", lw=2.5, alpha=0.35, label="reference")
    ax_p.plot(first["x_ref"][:, 0] * 1e3, first["x_ref"][:, 1] * 1e3, color="k", lw=3,
              alpha=0.3, label="reference")
    for label, out in runs.items():
        d = _traj_np(out)
        c = COLORS.get(label)
        for ax, eax, i in ((ax_x, ax_ex, 0), (ax_y, ax_ey, 1)):
            ax.plot(d["t"], d["x"][:, i] * 1e3, color=c, lw=1, label=label)
            eax.plot(d["t"], (d["x"][:, i] - d["x_ref"][:, i]) * 1e3, color=c, lw=1, label=label)
        ax_p.plot(d["x"][:, 0] * 1e3, d["x"][:, 1] * 1e3, color=c, lw=1, label=label)
    for ax, name in ((ax_x, "x (mm)"), (ax_y, "y (mm)"), (ax_ex, "x error (mm)"),
                     (ax_ey, "y error (mm)")):
        ax.set_ylabel(name)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        if events is not None:
            for te in np.atleast_1d(events):
                ax.axvline(te, color="gray", ls=":", lw=0.8)
    ax_x.legend(loc="best", fontsize=8)
    ax_ex.legend(loc="best", fontsize=8)
    ax_p.set_aspect("equal")
    ax_p.set_xlabel("x (mm)")
    ax_p.set_ylabel("y (mm)")
    ax_p.grid(alpha=0.3)
    ax_p.legend(loc="best", fontsize=8)
    ax_p.set_title("end-effector path")
    fig.suptitle(title)
    return fig


def error_figure(runs: dict, title: str = "", events=None):
    """Euclidean Cartesian error |x - x_ref| (mm) against time, one line per run (Figure 7)."""
    fig, ax = plt.subplots(figsize=(8, 3.2), layout="constrained")
    for label, out in runs.items():
        d = _traj_np(out)
        ax.plot(d["t"], np.linalg.norm(d["x"] - d["x_ref"], axis=-1) * 1e3,
                color=COLORS.get(label), lw=1, label=label)
    if events is not None:
        for te in np.atleast_1d(events):
            ax.axvline(te, color="gray", ls=":", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|error| (mm)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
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
