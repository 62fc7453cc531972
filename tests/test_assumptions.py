"""outside_assumptions: each departure from the theorems' assumptions is named."""

import numpy as np

from tuning.assumptions import outside_assumptions
from tuning.sweep import SweepResult


def _result(b0_over_b=1.0, coords=None, **attrs):
    """A 2-point sweep result with only the fields the check reads."""
    b = np.array([[20.0, 20.0], [55.0, 55.0]])  # (joint, min/max)
    data = {
        "b0_eff": np.full((2, 2), b0_over_b) * b[:, 0],
        "b_range": np.stack([b, b]),
        "wo_eff": np.full((2, 2), 300.0),
    }
    base = dict(
        eso="zoh",
        scenario="nominal",
        dt=1e-3,
        dtype="float64",
        noise_std=[0.0, 0.0],
        u_max=[None, None],
    )
    coords = coords or {"wc": np.array([10.0, 20.0])}
    return SweepResult(tuple(coords), coords, data, {}, {**base, **attrs})


def test_inside_the_assumptions_nothing_is_said():
    assert outside_assumptions(_result()) == []


def test_each_departure_is_named_with_what_the_theorem_assumes():
    (msg,) = outside_assumptions(_result(b0_over_b=0.2))
    assert "b0/b from 0.2 to 0.2" in msg and "b0 = b" in msg
    assert "y = q" in outside_assumptions(_result(noise_std=[1e-4, 1e-4]))[0]
    noisy_axis = _result(coords={"noise": np.array([0.0, 2e-4])})
    assert "0.2 mrad" in outside_assumptions(noisy_axis)[0]
    assert "3 N m" in outside_assumptions(_result(u_max=[3.0, None]))[0]
    assert "pulses" in outside_assumptions(_result(scenario="edge_steps"))[0]
    assert "euler observer" in outside_assumptions(_result(eso="euler"))[0]
    assert "wo T up to 1.5" in outside_assumptions(_result(dt=5e-3))[0]
    assert "float32" in outside_assumptions(_result(dtype="float32"))[0]
    assert len(outside_assumptions(_result(0.2, eso="euler", dtype="float32"))) == 3
