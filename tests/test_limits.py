"""Size limits: checked up front, messages say what a request needs."""

import pytest
from helpers import TINY_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax import limits


def test_steps_count_samples_and_refuse_overflowing_requests():
    assert limits.steps_for(9.5, 1e-3) == 9501
    assert limits.steps_for(1.0, 0.3) == 4  # round(3.33) + 1
    for dur, dt in ((1e6, 1e-3), (9.5, 1e-9), (1.0, 0.0)):
        with pytest.raises(lj.InputError, match="steps; allowed at most"):
            limits.steps_for(dur, dt)


@pytest.mark.parametrize("n", [1, 63, 64, 65, 1000, 1025, 9626, 65_536, 65_537, 20_000_000])
def test_padded_steps_cover_n_in_few_lengths(n):
    """At least n; a power of two up to PADDED_STEP (so at most 2 n), a multiple of it above
    (at most PADDED_STEP - 1 steps more)."""
    m = limits.padded_steps(n)
    assert m >= n and m >= 64
    if n <= limits.PADDED_STEP:
        assert m & (m - 1) == 0 and (m == 64 or m < 2 * n)
    else:
        assert m % limits.PADDED_STEP == 0 and m - n < limits.PADDED_STEP


def test_points_and_memory_limits(monkeypatch):
    assert limits.check_points(4096) == 4096
    with pytest.raises(lj.InputError, match="1e\\+08 points are not allowed"):
        limits.check_points(1e8)
    monkeypatch.setenv("LADRC_JAX_MEMORY_LIMIT_GB", "0.001")
    with pytest.raises(lj.InputError, match=r"would need about .* GB; allowed 0.001 GB"):
        limits.check_points(10_000)
    with pytest.raises(lj.InputError, match="stored rollout of 1,000,000 steps"):
        limits.check_rollout_memory(1_000_000, 8)
    monkeypatch.setenv("LADRC_JAX_MEMORY_LIMIT_GB", "lots")
    with pytest.raises(lj.InputError, match="LADRC_JAX_MEMORY_LIMIT_GB='lots'"):
        limits.memory_limit_bytes()


def test_sweeps_refuse_huge_grids_and_an_empty_steady_window_before_any_work():
    from tuning.sweep import parse_axis, sweep

    with pytest.raises(lj.InputError, match=r"grid wc: 1e\+08 points are not allowed"):
        parse_axis("wc=1:200:100000000")  # refused before 800 MB of values exist
    with pytest.raises(lj.InputError, match=r"grid: 1e\+08 points are not allowed"):
        sweep(["wc=1:200:10000", "wo=50:1500:10000"])
    with pytest.raises(
        lj.InputError,
        match=r"steady_start=100 s is out of range; allowed"
        rf" \[0, {SHORT.duration():g}\)",  # 0.9 s of legs and the start ramp's lag
    ):
        sweep(["wc=30,35"], plan=SHORT, steady_start=100.0, jacobian_samples=0)
