"""LADRC against PID with LADRC's model parameter, b0, off by a known factor.

The default arm's armature is fitted so that the true input gain b = diag(M^-1) equals
Table 1's b0 at theta2 = 90 deg: LADRC's one model parameter is right by construction there,
while PID's gains get no fitting. This script makes the dependence explicit. For each arm
(``default``: Table 2 plus the armature; ``bare``: Table 2 with armature 0) and each of the
four paper scenarios it runs

- Table 1 PID, as printed;
- Table 1 LADRC with Table 1's b0 = (20, 55);
- Table 1 LADRC (the same wc, wo) with b0_j = ratio x b_j for every ratio in ``RATIOS``
  (0.25 ... 4), where b_j is the largest true input gain (M^-1)_jj of the scenario's plant
  (payload included) along the planned reference. ratio = 1 on the bare arm is "b0 set from
  its true gains".

A ratio b0/b above 1 means b0 over-estimates the input gain (the loop gain is lower than
designed), below 1 under-estimates it, the dangerous side. b varies with theta2 along the path
(by 31 % on joint 1 and 4 % on joint 2 on the default arm, 35 % and 73 % on the bare arm, up to
5.9x and 14x with the 1.5 kg payload), so the largest b is the anchor: with ratio >= 1, b0
over-estimates b everywhere on the path (``b0_over_b_range`` in the JSON gives the range). The
planned reference, the ZOH observer, the RK4 plant and the 1 ms period are the same for both
controllers (``lj.simulate`` defaults).

Usage::

    python benchmarks/fair_comparison.py            # writes docs/fair_comparison.json
    python benchmarks/fair_comparison.py --print    # the Markdown table of the stored file

The run takes about a minute on 2 CPU cores (float64, 56 rollouts of 9.6 s).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

RATIOS = (0.25, 0.5, 1.0, 2.0, 4.0)
SCENARIOS = ("nominal", "payload", "corner_steps", "edge_steps")
ARMS = ("default", "bare")
JSON_PATH = Path(__file__).resolve().parents[1] / "docs" / "fair_comparison.json"


def _arm(name):
    import ladrc_jax as lj

    if name not in ARMS:
        raise ValueError(f"arm={name!r} is not allowed; choose one of {ARMS}")
    return lj.ArmParams() if name == "default" else lj.ArmParams(armature=(0.0, 0.0))


def _result(out, controller: str, b0=None, ratio=None, b_range=None) -> dict:
    import ladrc_jax as lj

    m = lj.tracking_metrics(out)
    row = {"controller": controller, "diverged": m["diverged"],
           "diverged_time_s": m["diverged_time_s"],
           "rms_error_mm": None if m["diverged"] else 1e3 * m["rms_error_m"],
           "max_error_mm": None if m["diverged"] else 1e3 * m["max_error_m"]}
    if b0 is not None:
        row["b0"] = [float(x) for x in np.asarray(b0)]
        row["b0_over_b"] = ratio
        row["b0_over_b_range"] = [[float(b0[j] / b_range[j][1]), float(b0[j] / b_range[j][0])]
                                  for j in range(2)]
    return row


def comparison(ratios=RATIOS, scenarios=SCENARIOS, arms=ARMS, plan=None, dt: float = 1e-3):
    """Run every (arm, scenario) with PID, Table 1 LADRC and LADRC at each b0/b ratio.

    Parameters
    ----------
    ratios : b0/b values (> 0); b the largest true gain along the reference.
    scenarios : names for ``lj.scenario``.  arms : subset of ``ARMS``.
    plan : ``lj.OctagonPlan`` (default: the paper's octagon).  dt : control period (s).

    Returns
    -------
    {"config": {...}, "cases": [{"arm", "scenario", "b_range" [[min, max] per joint] of the
    true gain along the reference, "rows": [{"controller": "pid" | "ladrc_table1" |
    "ladrc_ratio", "rms_error_mm", "max_error_mm" (None when diverged), "diverged",
    "diverged_time_s", and for LADRC "b0", "b0_over_b" (b0 / max b; per joint for Table 1),
    "b0_over_b_range" [[b0 / max b, b0 / min b] per joint]}]}]}.
    """
    import ladrc_jax as lj
    from ladrc_jax.loop import plant_arm

    ratios = [float(r) for r in ratios]
    if not ratios or min(ratios) <= 0:
        raise ValueError(f"ratios={ratios} is out of range; allowed a non-empty list of values > 0")
    plan = lj.OctagonPlan() if plan is None else plan
    lad, pid = (lj.as_arrays(g) for g in lj.paper_gains("simulation"))  # one program per type
    cases = []
    for arm_name in arms:
        arm = _arm(arm_name)
        ref = lj.octagon_reference(arm, dt=dt, plan=plan)
        for sc_name in scenarios:
            s = lj.scenario(sc_name, plan=plan)
            b_path = np.asarray(lj.input_gains(plant_arm(arm, s), ref.q))  # (n, 2)
            b_range = [[float(b_path[:, j].min()), float(b_path[:, j].max())] for j in range(2)]
            b_max = b_path.max(axis=0)
            b0_t1 = np.asarray(lad.b0, float)
            rows = [_result(lj.simulate(arm, pid, ref, s, dt=dt), "pid"),
                    _result(lj.simulate(arm, lad, ref, s, dt=dt), "ladrc_table1", b0_t1,
                            [float(x) for x in b0_t1 / b_max], b_range)]
            for r in ratios:
                g = lad._replace(b0=r * b_max)
                rows.append(_result(lj.simulate(arm, g, ref, s, dt=dt), "ladrc_ratio", g.b0, r,
                                    b_range))
            cases.append({"arm": arm_name, "scenario": sc_name, "b_range": b_range,
                          "rows": rows})
    config = {"ratios": ratios, "scenarios": list(scenarios), "arms": list(arms), "dt": dt,
              "plan": {k: np.asarray(v).tolist() for k, v in plan._asdict().items()},
              "ladrc": {k: np.asarray(v).tolist() for k, v in lad._asdict().items()},
              "pid": {k: np.asarray(v).tolist() for k, v in pid._asdict().items()},
              "b_anchor": "max along the reference", "eso": "zoh", "integrator": "rk4"}
    return {"config": config, "cases": cases}


def _cell(row) -> str:
    if row["diverged"]:
        return f"diverges ({row['diverged_time_s']:.3f} s)"
    return f"{row['rms_error_mm']:.3f} / {row['max_error_mm']:.2f}"


def wins(result) -> dict:
    """{(arm, scenario): [ratio for which LADRC's RMS error is below PID's]} as a dict keyed
    "arm/scenario", plus "table1" entries for Table 1's b0."""
    out = {}
    for c in result["cases"]:
        pid = next(r for r in c["rows"] if r["controller"] == "pid")
        beats = [r for r in c["rows"] if r["controller"] != "pid" and not r["diverged"]
                 and (pid["diverged"] or r["rms_error_mm"] < pid["rms_error_mm"])]
        out[f"{c['arm']}/{c['scenario']}"] = {
            "ratios": [r["b0_over_b"] for r in beats if r["controller"] == "ladrc_ratio"],
            "pid_rms_mm": pid["rms_error_mm"],
            "table1": any(r["controller"] == "ladrc_table1" for r in beats)}
    return out


def markdown(result) -> str:
    """The comparison as a Markdown table: RMS / max Cartesian error (mm) per cell; for Table 1
    LADRC its b0 / max b per joint."""
    ratios = result["config"]["ratios"]
    head = (["arm", "scenario", "PID (Table 1)", "LADRC, Table 1 b0"]
            + [f"LADRC, b0 = {r:g} max b" for r in ratios])
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---"] * len(head)) + " |"]
    for c in result["cases"]:
        rows = {(r["controller"], r.get("b0_over_b") if r["controller"] == "ladrc_ratio"
                 else None): r for r in c["rows"]}
        t1 = rows[("ladrc_table1", None)]
        ratio_t1 = "/".join(f"{x:.2g}" for x in t1["b0_over_b"])
        cells = [c["arm"], c["scenario"].replace("_", " "), _cell(rows[("pid", None)]),
                 f"{_cell(t1)} (b0 = {ratio_t1} max b)"]
        cells += [_cell(rows[("ladrc_ratio", r)]) for r in ratios]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--print", action="store_true", help="print the table of the stored JSON")
    p.add_argument("--out", type=Path, default=JSON_PATH, help="JSON file to write")
    args = p.parse_args(argv)
    if args.print:
        print(markdown(json.loads(args.out.read_text())))
        return 0
    import jax

    jax.config.update("jax_enable_x64", True)
    from ladrc_jax.io import write_json

    result = comparison()
    write_json(args.out, result)
    print(markdown(result))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
