"""benchmarks/fair_comparison.py: the rollouts it tabulates and the stored table."""

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import SWEEP_PLAN

import ladrc_jax as lj

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "fair_comparison.py"
_spec = importlib.util.spec_from_file_location("ladrc_benchmark_fair", _PATH)
fc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fc)

PLAN = SWEEP_PLAN


@pytest.fixture(scope="module")
def small():
    return fc.comparison(ratios=(1.0,), scenarios=("nominal",), arms=("bare",), plan=PLAN)


def test_rows_are_the_rollouts_of_simulate(small):
    arm = lj.ArmParams(armature=(0.0, 0.0))
    ref = lj.octagon_reference(arm, dt=1e-3, plan=PLAN)
    s = lj.scenario("nominal", plan=PLAN)
    lad, pid = (lj.as_arrays(g) for g in lj.paper_gains("simulation"))
    (case,) = small["cases"]
    rows = {(r["controller"], str(r.get("b0_over_b"))): r for r in case["rows"]}
    # b0 = ratio x the largest (M^-1)_jj along the reference, from the mass matrix (NumPy)
    M = np.asarray(jax.vmap(lambda q: lj.mass_matrix(arm, q))(ref.q))
    b = np.diagonal(np.linalg.inv(M), axis1=-2, axis2=-1)
    np.testing.assert_allclose(case["b_range"], np.stack([b.min(0), b.max(0)], -1), rtol=1e-10)
    r1 = rows[("ladrc_ratio", "1.0")]
    np.testing.assert_allclose(r1["b0"], b.max(0), rtol=1e-10)
    for key, gains in ((("pid", "None"), pid), (("ladrc_ratio", "1.0"), lad._replace(b0=b.max(0)))):
        m = lj.tracking_metrics(lj.simulate(arm, gains, ref, s))
        assert rows[key]["rms_error_mm"] == pytest.approx(1e3 * m["rms_error_m"], rel=1e-9)
    # Table 1 LADRC diverges on the bare arm (b0_2 = 55 against b2 = 500-866)
    assert next(r for r in case["rows"] if r["controller"] == "ladrc_table1")["diverged"]
    assert fc.markdown(small).count("\n") == 2


def test_bad_ratios():
    with pytest.raises(ValueError, match="ratios"):
        fc.comparison(ratios=(0.0,), scenarios=("nominal",), arms=("bare",), plan=PLAN)
    with pytest.raises(ValueError, match="arm"):
        fc.comparison(ratios=(1.0,), scenarios=("nominal",), arms=("tiny",), plan=PLAN)


def test_stored_table_covers_the_stated_configuration():
    """docs/fair_comparison.json (shown in README and notebook 01) has every arm x scenario x
    ratio of the script's defaults, and its b0 are ratio x the stored max b."""
    stored = json.loads(fc.JSON_PATH.read_text())
    assert stored["config"]["ratios"] == list(fc.RATIOS)
    pairs = {(c["arm"], c["scenario"]) for c in stored["cases"]}
    assert pairs == {(a, s) for a in fc.ARMS for s in fc.SCENARIOS}
    for c in stored["cases"]:
        lad = [r for r in c["rows"] if r["controller"] == "ladrc_ratio"]
        assert [r["b0_over_b"] for r in lad] == list(fc.RATIOS)
        for r in lad:
            np.testing.assert_allclose(r["b0"], r["b0_over_b"] * np.array(c["b_range"])[:, 1])
        for r in c["rows"]:
            assert r["diverged"] == (r["rms_error_mm"] is None)
    assert fc.markdown(stored).count("\n") == 1 + len(stored["cases"])
