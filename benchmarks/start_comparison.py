"""The singular start's share of the demo's maximum error: from rest against the paper's rate.

For the default octagon with its start ramp (``OctagonPlan().start_ramp``, the reference
leaves A at rest) and without it (``start_ramp=0``: the escape leaves A at the paper's rate
theta2_dot = c2 while the arm is at rest), this prints

- the reference's steps: max |qd_r(k+1) - qd_r(k)| (rad/s) and max |qdd_r(k+1) - qdd_r(k)|
  (rad/s^2) per 1 ms step, including the step from the arm's rest to qd_r(0);
- how far the reference tip fk(q_r) leaves the path x_r (mm), and where the path ends (s);
- for Table 1 LADRC and PID in the demo's four scenarios (RK4 plant, ZOH observer, 1 ms):
  the max Cartesian error over the whole run, in the first ``START_WINDOW_S`` and after it,
  and the time of the maximum (mm, s);
- per disturbance pulse, the largest excess of the error over the nominal run at the same
  instant within 0.5 s of the pulse's start (mm), as a range over the 8 pulses.

Usage::

    python benchmarks/start_comparison.py     # about 16 rollouts of 9.5-9.6 s, a minute on 2 cores
"""

from __future__ import annotations

import numpy as np

SCENARIOS = ("nominal", "payload", "corner_steps", "edge_steps")


def reference_steps(arm, ref) -> dict:
    """Steps of the reference per sample (from rest before t = 0) and its distance from the
    path (m)."""
    import ladrc_jax as lj

    qd = np.concatenate([np.zeros((1, 2)), np.asarray(ref.qd)])
    qdd = np.concatenate([np.zeros((1, 2)), np.asarray(ref.qdd)])
    off = np.linalg.norm(np.asarray(lj.forward_kinematics(arm, ref.q)) - np.asarray(ref.x), axis=1)
    return {
        "velocity_step": float(np.abs(np.diff(qd, axis=0)).max()),
        "acceleration_step": float(np.abs(np.diff(qdd, axis=0)).max()),
        "off_path_m": float(off.max()),
        "end_s": float(np.asarray(ref.t)[-1]),
    }


def errors(out) -> np.ndarray:
    return np.linalg.norm(np.asarray(out.x) - np.asarray(out.x_ref), axis=-1)


def pulse_excess(out, nominal, scen) -> list:
    """Per pulse: max of e(t) - e_nominal(t) within 0.5 s of its start (m)."""
    t, extra = np.asarray(out.t), errors(out) - errors(nominal)
    return [float(extra[(t >= t0) & (t < t0 + 0.5)].max()) for t0 in np.asarray(scen.dist_t)]


def main() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import ladrc_jax as lj
    from ladrc_jax.study import START_WINDOW_S

    arm = lj.ArmParams()
    lad, pid = lj.paper_gains("simulation")
    for ramp in (lj.OctagonPlan().start_ramp, 0.0):
        plan = lj.OctagonPlan(start_ramp=ramp)
        ref = lj.octagon_reference(arm, dt=1e-3, plan=plan)
        st = reference_steps(arm, ref)
        print(
            f"start_ramp = {ramp:g} s: velocity step {st['velocity_step']:.3f} rad/s,"
            f" acceleration step {st['acceleration_step']:.3f} rad/s^2 per 1 ms, reference"
            f" tip off the path {st['off_path_m'] * 1e3:.4f} mm, path ends at {st['end_s']:g} s"
        )
        print(f"  {'scenario':<13}{'controller':<7}{'max':>8}{'first':>8}{'after':>8}  t_max (s)")
        for name, g in (("LADRC", lad), ("PID", pid)):
            nominal = None
            excess = []
            for sc_name in SCENARIOS:
                scen = lj.scenario(sc_name, plan=plan)
                out = lj.simulate(arm, g, ref, scen, dt=1e-3)
                e, t = errors(out), np.asarray(out.t)
                first = t < START_WINDOW_S
                print(
                    f"  {sc_name:<13}{name:<7}{e.max() * 1e3:8.4f}{e[first].max() * 1e3:8.4f}"
                    f"{e[~first].max() * 1e3:8.4f}  {t[e.argmax()]:.3f}"
                )
                if sc_name == "nominal":
                    nominal = out
                elif scen.dist_t.shape[0]:
                    excess += pulse_excess(out, nominal, scen)
            print(
                f"  {name} extra error per pulse {min(excess) * 1e3:.2f}-{max(excess) * 1e3:.2f} mm"
            )


if __name__ == "__main__":
    main()
