"""Search baselines: budget accounting, the box, stability filtering, determinism."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN

import ladrc_jax as lj
from tuning.baselines import evaluate, grid_points, grid_search, random_search
from tuning.fit import fit
from tuning.objective import CustomObjective, ObjectiveConfig, make_objective
from tuning.parameterization import StabilityLimit, natural, parameterization, stability_limit

LAD, PID = lj.paper_gains("simulation")


def _bowl(cost=5):
    target = jnp.log(jnp.asarray([60.0, 70.0]))

    def f(g, w):
        return (jnp.sum((jnp.log(g.wc) - target) ** 2) + jnp.sum(jnp.log(g.wo / g.wc) ** 2)
                + jnp.sum((jnp.log(g.b0) - jnp.log(jnp.asarray([20.0, 55.0]))) ** 2))
    return CustomObjective(f, cost=cost)


def test_random_search_spends_the_budget_in_the_box():
    obj, p = _bowl(cost=5), parameterization(LAD)
    r = random_search(obj, p, budget=503.0, seed=3, start=LAD)
    assert len(r.objective) == 100  # floor(503 / 5) candidates
    np.testing.assert_allclose(r.rollouts, 5.0 * np.arange(1, 101))
    assert r.rollouts[-1] <= r.budget
    np.testing.assert_allclose(r.theta[0], p.from_gains(LAD))  # candidate 0: the start
    assert np.all(np.diff(r.best_so_far) <= 0) and r.best_so_far[-1] == r.best_objective
    np.testing.assert_allclose(r.objective, evaluate(obj, p, r.theta, batch=7), rtol=1e-12)
    for t in r.theta:
        nat = natural(p.to_gains(jnp.asarray(t)))
        assert np.all(nat >= p.lower * (1 - 1e-9)) and np.all(nat <= p.upper * (1 + 1e-9))
    same = random_search(obj, p, budget=503.0, seed=3, start=LAD)
    other = random_search(obj, p, budget=503.0, seed=4, start=LAD)
    np.testing.assert_array_equal(same.theta, r.theta)
    assert not np.allclose(other.theta[1:], r.theta[1:])


def test_grid_search_is_a_full_grid_within_budget():
    obj, p = _bowl(cost=1), parameterization(LAD, freeze=("wo", "b0"))
    assert grid_points(p, 50) == 7 and grid_points(p, 49) == 7 and grid_points(p, 48) == 6
    g = grid_search(obj, p, budget=50.0, start=LAD)
    assert len(g.objective) == 50  # start + 7 x 7 grid
    pts = g.theta[1:]
    for j in range(2):
        assert len(np.unique(np.round(pts[:, j], 9))) == 7
    np.testing.assert_allclose(pts.min(axis=0), np.log(p.lower[0]))
    np.testing.assert_allclose(pts.max(axis=0), np.log(p.upper[0]))
    # the grid point nearest the bowl's bottom (60, 70) wins: 2 * 250^(4/6) = 79.4 rad/s
    np.testing.assert_allclose(g.best_gains.wc, 2.0 * 250.0 ** (4 / 6), rtol=1e-9)
    assert g.best_objective < g.objective[0]


def test_unstable_candidates_are_discarded_before_any_rollout():
    obj, p = _bowl(cost=2), parameterization(LAD)
    lim = StabilityLimit((lj.ArmParams(),), 1e-3, "zoh")
    r = random_search(obj, p, budget=200.0, seed=0, limit=lim)
    assert len(r.objective) == 100 and r.discarded > 0
    rad = [lim.report(p.to_gains(jnp.asarray(t))).radius.max() for t in r.theta[:20]]
    assert max(rad) < 1.0
    g = grid_search(obj, p, budget=200.0, limit=lim)
    assert 0 < len(g.objective) <= 100 and g.discarded > 0


def test_gradient_beats_random_search_at_equal_budget_on_the_rollout_objective():
    plan = TUNING_SHORT_PLAN
    obj = make_objective(scenarios=("nominal@0.5",), plan=plan,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")))
    p, lim = parameterization(LAD), stability_limit(obj)
    h = fit(obj, LAD, steps=6, param=p, limit=lim, mode="forward", rollouts_per_grad=8.0)
    budget = float(h.rollouts[-1])  # 7 gradient evaluations = 56 rollouts
    r = random_search(obj, p, budget, seed=0, start=LAD, limit=lim)
    assert len(r.objective) == 56
    assert h.final_objective < r.best_objective


def test_budget_is_validated():
    with pytest.raises(ValueError, match="budget"):
        random_search(_bowl(), parameterization(PID), budget=-1.0)


def test_screening_on_the_extreme_gains_keeps_the_answer_of_the_whole_envelope():
    """Under loop constraints the draws are screened on the envelope points of extreme input
    gain first: the same designs pass as when every draw is checked on the whole envelope."""
    import jax

    from tuning.baselines import _radius, _screen, _stable
    from tuning.constraints import Constraints, margin_limit

    obj = make_objective(scenarios=("nominal",), plan=TUNING_SHORT_PLAN)
    limit = margin_limit(obj, Constraints())
    # around a design that meets the default constraints (a restored start)
    near = LAD._replace(wc=jnp.asarray([25.9, 24.6]), wo=jnp.asarray([447.0, 495.0]),
                        b0=jnp.asarray([14.8, 40.8]))
    p = parameterization(LAD).around(near, 3.0)
    theta = np.asarray(p.sample(jax.random.PRNGKey(0), 256))
    whole = _radius(p, limit, theta, 64) < limit.rho_max
    screen = _screen(limit)
    assert screen.b.shape[0] <= 4 < limit.b.shape[0]
    refused = _radius(p, screen, theta, 512) >= limit.rho_max
    assert not np.any(refused & whole)  # it refuses no design the envelope admits
    assert refused.sum() > 0.8 * (~whole).sum() and 0 < whole.sum() < 256
    np.testing.assert_array_equal(_stable(p, limit, theta), whole)


def test_boxes_around_other_starts_share_the_search_program():
    """The search's value program maps theta to gains, which the box does not enter: the
    box around another start is the same program and gives each candidate its value."""
    from tuning.baselines import _batch_fn

    obj, p = _bowl(), parameterization(LAD)
    a, b = p.around(LAD, 1.5), p.around(LAD._replace(wc=LAD.wc * 1.2), 1.5)
    assert not np.array_equal(a.lower, b.lower)
    assert _batch_fn(obj, a) is _batch_fn(obj, b)
    assert _batch_fn(obj, a) is not _batch_fn(_bowl(), a)  # another objective
    theta = np.stack([p.from_gains(LAD), p.from_gains(LAD._replace(wc=LAD.wc * 1.1))])
    want = [float(obj(p.to_gains(jnp.asarray(t)))) for t in theta]
    for box in (a, b):
        np.testing.assert_allclose(evaluate(obj, box, theta), want, rtol=1e-12)
