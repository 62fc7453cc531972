"""Fourier excitation: rest start, derivatives, limits, conditioning, plan files."""

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import excitation as ex
from ladrc_jax.files import FileFormatError, load_plan, save_plan

RNG = np.random.default_rng(4)
A, B = (
    np.asarray(v)
    for v in ex.rest_start(
        jnp.asarray(RNG.normal(0, 0.3, (2, 4))), jnp.asarray(RNG.normal(0, 0.3, (2, 4)))
    )
)
PLAN = ex.FourierPlan(4.0, 2, np.array([0.2, 1.0]), A, B)


def test_series_starts_at_rest_is_periodic_and_derivatives_match_differences():
    ref = ex.fourier_reference(PLAN, dt=1e-3)
    q, qd, qdd = (np.asarray(v) for v in (ref.q, ref.qd, ref.qdd))
    np.testing.assert_allclose(q[0], PLAN.q0, atol=1e-14)
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-13)
    np.testing.assert_allclose(qdd[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[4000], q[0], atol=1e-12)  # one period later
    np.testing.assert_allclose(np.gradient(q, 1e-3, axis=0)[1:-1], qd[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(qd, 1e-3, axis=0)[1:-1], qdd[1:-1], atol=1e-4)
    np.testing.assert_allclose(ref.x, lj.forward_kinematics(lj.ArmParams(), q), atol=1e-14)
    np.testing.assert_allclose(
        np.gradient(np.asarray(ref.x), 1e-3, axis=0)[1:-1], np.asarray(ref.xd)[1:-1], atol=1e-5
    )
    np.testing.assert_allclose(
        np.gradient(np.asarray(ref.xd), 1e-3, axis=0)[1:-1], np.asarray(ref.xdd)[1:-1], atol=1e-4
    )


def test_optimised_plan_respects_limits_and_beats_a_random_one():
    limits = ex.Limits((-1.0, -2.0), (1.0, 2.0), (2.0, 2.5), (15.0, 15.0))
    plan, kappa = ex.optimize_excitation(4.0, 4, 1, limits=limits, restarts=1, maxiter=60)
    lo, hi, v, a = ex.plan_extremes(plan, samples=20000)
    assert np.all(lo >= limits.q_min) and np.all(hi <= limits.q_max)
    assert np.all(v <= limits.qd_max) and np.all(a <= limits.qdd_max)
    random = ex._feasible(PLAN._replace(period=4.0), limits)
    assert kappa < 0.8 * ex.plan_condition(random)
    assert kappa == pytest.approx(ex.plan_condition(plan, samples=200))


def test_plan_file_round_trip_and_errors(tmp_path):
    path = save_plan(tmp_path / "plan.toml", "fourier", ex.plan_rows(PLAN))
    ref = load_plan(path, lj.ArmParams(), 1e-3)
    np.testing.assert_allclose(ref.q, ex.fourier_reference(PLAN, dt=1e-3).q, atol=1e-14)
    text = path.read_text()
    (tmp_path / "bad.toml").write_text(text.replace("cycles = 2", "cycles = 'two'"))
    with pytest.raises(FileFormatError, match=r"\[plan\]\.cycles must be an integer >= 1"):
        load_plan(tmp_path / "bad.toml")
    (tmp_path / "bad2.toml").write_text(text.replace("period = 4.0", "period = -1.0"))
    with pytest.raises(FileFormatError, match=r"\[plan\]\.period must be .*\(s\)"):
        load_plan(tmp_path / "bad2.toml")


def test_bad_plan_fields_name_the_field():
    with pytest.raises(ValueError, match="FourierPlan.cycles"):
        ex.fourier_reference(PLAN._replace(cycles=0))
    with pytest.raises(ValueError, match="harmonics=1"):
        ex.optimize_excitation(harmonics=1)
