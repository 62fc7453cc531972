"""Float32 round-off against the control period: where does it dominate the tracking error?

    python benchmarks/bench_float32.py                 # dt = 1e-3 .. 1e-5 (about a minute)
    python benchmarks/bench_float32.py --dt 3e-6 1e-6  # finer periods (minutes each)

For each dt, the default octagon with Table 1 LADRC (ZOH observer, RK4 plant, nominal
scenario) is rolled out in float32 and in float64 (the reference is planned in float64 either
way) and the RMS Cartesian errors are printed with their ratio. ``precision.FLOAT32_MIN_DT``
is the smallest dt at which the float32 error stays within 10 % of the float64 one.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ladrc_jax as lj
from ladrc_jax.precision import float64


def rms_error(dt: float) -> float:
    arm = lj.ArmParams()
    lad, _ = lj.paper_gains("simulation")
    ref = lj.octagon_reference(arm, dt=dt)
    return float(np.sqrt(lj.rollout_loss(arm, lad, ref, dt=dt, checkpoint=False)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dt", type=float, nargs="+", default=[1e-3, 3e-4, 1e-4, 3e-5, 1e-5])
    args = p.parse_args()
    print(f"{'dt (s)':>9} {'float32 (mm)':>13} {'float64 (mm)':>13} {'ratio':>7} {'s':>6}")
    for dt in args.dt:
        t0 = time.perf_counter()
        e32 = rms_error(dt)
        with float64():
            e64 = rms_error(dt)
        print(
            f"{dt:9.1e} {e32 * 1e3:13.5f} {e64 * 1e3:13.5f} {e32 / e64:7.3f}"
            f" {time.perf_counter() - t0:6.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
