"""Tracking against robustness: the front that shows what a margin costs in millimetres.

Every design is scored on two axes an engineer reads:

- tracking: the RMS Cartesian error (mm) in each of the paper's four scenarios (nominal, 1.5 kg
  payload, corner and edge disturbance pulses; default 9.5 s octagon, no noise, as
  ``ladrc-jax demo``), summarised by their mean;
- robustness: the envelope's minimum 1/Ms (the smallest distance of L from -1 over every
  joint and operating point of ``ladrc_jax.margins.envelope``; 0 for a design that is
  unstable anywhere), and the worst phase margin.

``robustness_front`` scores a cloud of random designs drawn log-uniformly in a box around a
reference design (x/÷ ``spread`` per coordinate; the paper's gains by default) plus any named
designs (Table 1, tuned LADRC, tuned PID), and marks the non-dominated ones (less tracking
error and more 1/Ms cannot both be had) and those that beat the reference on tracking in all
four scenarios *and* on 1/Ms. Rollouts are vmapped (``ladrc_jax.rollout_loss``, no trajectory
stored), margins vmapped over designs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ladrc_jax as lj
from ladrc_jax import margins as mg

SCENARIOS = ("nominal", "payload", "corner_steps", "edge_steps")


class Front(NamedTuple):
    """Scores of the designs; design axis m (random cloud first, then the named ones).

    Attributes
    ----------
    gains : gains NamedTuple with (m, 2) fields.
    names : (m,) "" for the random designs, else the given name.
    rms_mm : (m, 4) RMS error per paper scenario (mm; inf if diverged).
    inv_ms : (m,) envelope minimum 1/Ms (0 if unstable anywhere).
    pm_deg : (m,) envelope minimum phase margin (deg; -inf if unstable).
    pareto : (m,) bool, non-dominated in (mean rms_mm, inv_ms).
    beats_reference : (m,) bool, better than the reference in all four RMS and in inv_ms.
    """

    gains: object
    names: tuple
    rms_mm: np.ndarray
    inv_ms: np.ndarray
    pm_deg: np.ndarray
    pareto: np.ndarray
    beats_reference: np.ndarray


def _tracking(arm, gains_batch, options, dt, chunk):
    ref = lj.octagon_reference(arm, dt=dt)
    scens = lj.stack_scenarios([lj.scenario(n) for n in SCENARIOS])

    def one(g):
        def per(s):
            return lj.rollout_loss(arm, g, ref, s, dt=dt, options=options, checkpoint=False)
        return jax.vmap(per)(scens)

    fn = jax.jit(lambda gb: jax.lax.map(one, gb, batch_size=chunk))
    mse = np.asarray(fn(gains_batch), float)
    return 1e3 * np.sqrt(np.where(np.isfinite(mse), mse, np.inf))


def _robustness(arm, gains_batch, dt, eso, plant):
    env = mg.envelope(arm)
    fn = jax.jit(jax.vmap(lambda g: mg.envelope_margins(g, env, dt, eso, plant)))
    m = fn(gains_batch)
    stable = np.asarray(m.stable).reshape(len(np.asarray(m.ms)), -1).all(axis=1)
    ms = np.asarray(m.ms, float).reshape(stable.shape[0], -1).max(axis=1)
    pm = np.asarray(m.phase_margin_deg, float).reshape(stable.shape[0], -1).min(axis=1)
    return np.where(stable, 1.0 / ms, 0.0), np.where(stable, pm, -np.inf)


def nondominated(track, inv_ms) -> np.ndarray:
    """Bool mask of points no other point beats on both (lower track, higher inv_ms)."""
    track, inv_ms = np.asarray(track, float), np.asarray(inv_ms, float)
    out = np.ones(track.shape[0], bool)
    for i in range(track.shape[0]):
        better = (track <= track[i]) & (inv_ms >= inv_ms[i]) & (
            (track < track[i]) | (inv_ms > inv_ms[i]))
        out[i] = not better.any()
    return out & np.isfinite(track)


def robustness_front(arm=None, n: int = 256, *, seed: int = 0, reference=None,
                     spread: float = 3.0, named: dict | None = None, dt: float = 1e-3,
                     options=None, chunk: int = 64) -> Front:
    """Score ``n`` random LADRC designs around ``reference`` and the ``named`` designs.

    Parameters
    ----------
    arm : ArmParams (default ``ArmParams()``).
    n : random designs, log-uniform in [g / spread, g * spread] per entry of ``reference``
        (wo kept >= wc).
    reference : LADRCGains the box is centred on and that ``beats_reference`` compares with
        (default: Table 1).
    named : {name: gains} scored too (LADRC or PID), e.g. Table 1, tuned LADRC, tuned PID.
    dt : control period (s).  options : ``ladrc_jax.LoopOptions`` (default: RK4, ZOH).
    """
    arm = lj.ArmParams() if arm is None else arm
    lad, _ = lj.paper_gains("simulation")
    reference = lad if reference is None else lj.as_arrays(reference)
    named = dict(named or {})
    options = lj.LoopOptions() if options is None else options
    eso, plant = options.eso, options.plant
    key = jax.random.PRNGKey(seed)
    u = np.asarray(jax.random.uniform(key, (n, 3, 2)), float)
    nat = np.stack([np.asarray(reference.wc, float), np.asarray(reference.wo, float),
                    np.asarray(reference.b0, float)])
    draw = nat * np.exp((2 * u - 1) * np.log(spread))
    draw[:, 1] = np.maximum(draw[:, 1], draw[:, 0])
    dtype = jnp.result_type(float)
    cloud = lj.LADRCGains(jnp.asarray(draw[:, 0], dtype), jnp.asarray(draw[:, 1], dtype),
                          jnp.asarray(draw[:, 2], dtype),
                          jnp.broadcast_to(jnp.asarray(reference.alpha, dtype), (n, 3)))
    # one batch per controller type: the cloud, the reference and the named LADRC designs
    # together (one compilation), the named PID designs together
    lad_named = [k for k, g in named.items() if isinstance(g, lj.LADRCGains)]
    pid_named = [k for k, g in named.items() if not isinstance(g, lj.LADRCGains)]

    def stack(gs):
        gs = [lj.as_arrays(g) for g in gs]
        return type(gs[0])(*(jnp.stack([jnp.asarray(f, dtype) for f in fs])
                             for fs in zip(*gs, strict=True)))

    batch = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), cloud,
                                   stack([reference] + [named[k] for k in lad_named]))
    rms_l = _tracking(arm, batch, options, dt, chunk)
    inv_l, pm_l = _robustness(arm, batch, dt, eso, plant)
    ref_rms, ref_inv = rms_l[n], inv_l[n]
    keep = np.r_[np.arange(n), np.arange(n + 1, len(inv_l))]
    rms, invs, pms = [rms_l[keep]], [inv_l[keep]], [pm_l[keep]]
    names = [""] * n + lad_named
    if pid_named:
        pb = stack([named[k] for k in pid_named])
        rms.append(_tracking(arm, pb, options, dt, chunk))
        i1, p1 = _robustness(arm, pb, dt, eso, plant)
        invs.append(i1)
        pms.append(p1)
        names += pid_named
    rms, inv, pm = np.concatenate(rms), np.concatenate(invs), np.concatenate(pms)
    track = np.mean(rms, axis=1)
    beats = np.all(rms < ref_rms[None], axis=1) & (inv > ref_inv)
    return Front(cloud, tuple(names), rms, inv, pm, nondominated(track, inv), beats)


def front_figure(front: Front, title: str = "", reference: str = "Table 1 LADRC"):
    """Mean RMS error over the paper's scenarios against the envelope's minimum 1/Ms."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 4.8), layout="constrained")
    track = np.mean(front.rms_mm, axis=1)
    named = np.array([bool(n) for n in front.names])
    ok = np.isfinite(track) & (front.inv_ms > 0) & ~named
    ax.scatter(front.inv_ms[ok], track[ok], s=9, color="0.65", label="random designs (stable)")
    beat = ok & front.beats_reference
    if beat.any():
        ax.scatter(front.inv_ms[beat], track[beat], s=22, color="tab:green",
                   label=f"beat {reference} in all 4 scenarios and on $1/M_s$")
    par = front.pareto & ok
    order = np.argsort(front.inv_ms[par])
    ax.plot(front.inv_ms[par][order], track[par][order], "-", color="tab:purple", lw=1.2,
            label="non-dominated front")
    markers = ["*", "D", "s", "^", "v", "P"]
    for k, i in enumerate(np.nonzero(named)[0]):
        x, y = front.inv_ms[i], track[i]
        if np.isfinite(y):
            first = k == 0  # the reference, drawn last so a design beside it cannot hide it
            ax.scatter([x], [y], marker=markers[k % len(markers)], s=170 if first else 110,
                       zorder=7 if first else 5, edgecolor="k",
                       label=f"{front.names[i]} (PM {front.pm_deg[i]:.0f}°)")
    ax.axvline(0.5, color="tab:red", lw=0.8, ls="--", label="$M_s = 2$")
    n_beat = int(np.sum(front.beats_reference & ~named))
    ax.text(0.01, 0.01, f"{n_beat} of {int((~named).sum())} random designs beat {reference}"
            " in all 4 scenarios and on $1/M_s$", transform=ax.transAxes, fontsize=8,
            va="bottom")
    ax.set_yscale("log")
    ax.set_xlabel("envelope minimum $1/M_s$ (distance of $L$ from $-1$)")
    ax.set_ylabel("mean RMS Cartesian error, paper scenarios (mm)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "tracking against robustness (lower right is better)")
    return fig
