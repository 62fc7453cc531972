"""Tuning objective: terms match the full rollout, noise amplification, reductions, held-out."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN as PLAN

import ladrc_jax as lj
from tuning.objective import (
    DEFAULT_SCENARIOS,
    TUNING_PLAN,
    CustomObjective,
    ObjectiveConfig,
    Weights,
    build_scenarios,
    heldout_scenarios,
    make_heldout,
    make_objective,
    parse_spec,
)

CFG = ObjectiveConfig(loop=lj.LoopOptions(integrator="euler"))


@pytest.fixture(scope="module")
def setup():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, plan=PLAN)
    obj = make_objective(arm, ("nominal@0.5", "corner_steps"), plan=PLAN, config=CFG,
                         reference=ref)
    lad, pid = lj.paper_gains("simulation")
    return arm, ref, obj, lad, pid


def test_terms_equal_those_of_the_full_trajectory(setup):
    arm, ref, obj, lad, _ = setup
    terms = jax.tree_util.tree_map(np.asarray, jax.jit(obj.terms)(lad))
    for i in range(obj.n_scenarios):
        out = obj.simulate(lad, i)
        e2 = np.sum((np.asarray(out.x) - np.asarray(out.x_ref)) ** 2, axis=-1)
        u = np.asarray(out.u)
        du = np.diff(u, axis=0)
        umax = np.asarray(obj.scenario(i).u_max)
        over = np.maximum(np.abs(u) / umax - CFG.sat_onset, 0.0)
        np.testing.assert_allclose(terms.track[i], e2.mean(), rtol=1e-10)
        np.testing.assert_allclose(terms.effort[i], np.sum(u**2, -1).mean(), rtol=1e-10)
        np.testing.assert_allclose(terms.increment[i], np.sum(du**2, -1).sum() / len(u),
                                   rtol=1e-10)
        np.testing.assert_allclose(terms.saturation[i],
                                   np.sum(over**2, -1).mean() / (1 - CFG.sat_onset) ** 2,
                                   rtol=1e-10, atol=1e-300)
        assert not terms.diverged[i] and not bool(out.diverged)


def test_plant_arms_are_each_scenario_s_plant_arm(setup):
    _, _, obj, _, _ = setup
    arms = obj.plant_arms()
    assert len(arms) == obj.n_scenarios
    for i, a in enumerate(arms):
        s = jax.tree_util.tree_map(lambda x, i=i: jnp.asarray(x)[i], obj.scenarios)
        alone = lj.plant_arm(obj.arm, s)
        for f in ("m1", "m2", "payload", "armature"):
            np.testing.assert_array_equal(np.asarray(getattr(a, f)),
                                          np.asarray(getattr(alone, f)), err_msg=f)
    assert float(arms[0].payload) == 0.5


def test_objective_is_deterministic_and_a_weighted_sum(setup):
    _, _, obj, lad, _ = setup
    f = jax.jit(obj.__call__)
    a, b = float(f(lad)), float(f(lad))
    assert a == b  # common random numbers: fixed noise keys
    t = jax.jit(obj.terms)(lad)
    c = obj.config
    w = obj.weights
    manual = np.mean(w.track * t.track / c.e0**2 + w.effort * t.effort / c.u0**2
                     + w.increment * t.increment / c.du0**2 + w.saturation * t.saturation)
    np.testing.assert_allclose(a, manual, rtol=1e-12)
    only_track = float(f(lad, Weights(1.0, 0.0, 0.0, 0.0)))
    np.testing.assert_allclose(only_track, np.mean(t.track) / c.e0**2, rtol=1e-12)


def test_smooth_max_lies_between_mean_and_max(setup):
    _, _, obj, lad, _ = setup
    js = np.asarray(obj.per_scenario(jax.jit(obj.terms)(lad)))
    for tau in (0.1, 10.0, 1e4):
        worst = make_objective(obj.arm, ("nominal@0.5", "corner_steps"), plan=PLAN,
                               reference=obj.reference,
                               config=ObjectiveConfig(loop=CFG.loop, reduce="max",
                                                      temperature=tau))
        v = float(worst.reduce(jnp.asarray(js)))
        assert js.mean() - 1e-9 <= v <= js.max() + 1e-9
    # small temperature -> the max, large -> the mean
    sharp = make_objective(obj.arm, ("nominal",), plan=PLAN, reference=obj.reference,
                           config=ObjectiveConfig(reduce="max", temperature=1e-3))
    np.testing.assert_allclose(float(sharp.reduce(jnp.asarray(js))), js.max(), rtol=1e-4)


def test_noise_is_amplified_into_torque_increments_by_the_observer_bandwidth(setup):
    _, _, obj, lad, _ = setup
    quiet = make_objective(obj.arm, ("nominal@0.5", "corner_steps"), plan=PLAN, config=CFG,
                           reference=obj.reference, noise_std=0.0)
    noisy, calm = jax.jit(obj.terms), jax.jit(quiet.terms)
    extra = []
    for wo in (100.0, 250.0, 500.0):
        g = lad._replace(wo=jnp.full(2, wo))
        extra.append(float(np.mean(noisy(g).increment) - np.mean(calm(g).increment)))
    # the part of the torque chatter caused by sensor noise grows with wo
    assert 0 < extra[0] < extra[1] < extra[2]


def test_diverged_rollout_gives_inf_not_nan(setup):
    _, _, obj, lad, _ = setup
    # no torque limit, b0 far below the true input gains: the loop is unstable
    obj = make_objective(obj.arm, ("nominal",), plan=PLAN, config=CFG, reference=obj.reference,
                         u_max=(np.inf, np.inf))
    bad = lad._replace(b0=jnp.asarray([0.5, 0.5]))
    t = jax.jit(obj.terms)(bad)
    assert bool(np.all(np.asarray(t.diverged)))
    assert np.isinf(float(jax.jit(obj)(bad)))
    for leaf in jax.tree_util.tree_leaves(t):
        assert not np.any(np.isnan(np.asarray(leaf, float)))


def test_default_set_and_heldout_are_disjoint():
    names, scens = heldout_scenarios()
    assert DEFAULT_SCENARIOS == ("nominal", "nominal@0.75", "nominal@1.5", "corner_steps",
                                 "edge_steps")
    payloads = sorted(float(s.payload) for s in scens)
    assert payloads == [0.0, 0.0, 0.3, 1.0]
    _, tr = build_scenarios(DEFAULT_SCENARIOS)
    train_times = set(np.round(np.concatenate([np.asarray(s.dist_t) for s in tr]), 6))
    held_times = set(np.round(np.concatenate([np.asarray(s.dist_t) for s in scens]), 6))
    assert held_times and not (train_times & held_times)
    train_keys = {tuple(np.asarray(s.noise_key)) for s in tr}
    held_keys = {tuple(np.asarray(s.noise_key)) for s in scens}
    assert not (train_keys & held_keys)
    assert all(float(s.smooth_sat) == 1.0 and np.all(np.asarray(s.noise_std) > 0)
               and np.all(np.isfinite(np.asarray(s.u_max))) for s in tr + scens)
    # disturbance times fall inside the tuning path
    assert max(held_times) < TUNING_PLAN.duration()


def test_make_heldout_keeps_weights_and_config(setup):
    _, _, obj, _, _ = setup
    held = make_heldout(obj)
    assert held.weights == obj.weights and held.config == obj.config
    assert held.n_steps == obj.n_steps and held.names[0] == "payload@0.3"


def test_specs_and_config_are_validated():
    assert parse_spec("nominal@0.75") == ("nominal", 0.75)
    assert parse_spec("edge_steps") == ("edge_steps", None)
    for bad in ("bogus", "nominal@heavy", "nominal@-1"):
        with pytest.raises(ValueError, match="scenario"):
            parse_spec(bad)
    with pytest.raises(ValueError, match="reduce"):
        ObjectiveConfig(reduce="median")
    with pytest.raises(ValueError, match="sat_onset"):
        ObjectiveConfig(sat_onset=1.0)
    with pytest.raises(ValueError, match="empty"):
        make_objective(scenarios=())


def test_custom_objective_wraps_a_function():
    f = CustomObjective(lambda g, w: jnp.sum(jnp.log(g.wc) ** 2) * w, weights=2.0, cost=3)
    lad, _ = lj.paper_gains("simulation")
    assert f.n_scenarios == 3
    np.testing.assert_allclose(float(f(lad)), 2.0 * float(np.sum(np.log(lad.wc) ** 2)))


def test_batched_terms_are_those_of_each_gain_set(setup):
    """K gain sets on one lane axis give the numbers of vmapping the objective over them."""
    _, _, obj, lad, _ = setup
    k = 3
    gains = jax.tree_util.tree_map(
        lambda a: jnp.stack([jnp.asarray(a, float) * (1.0 + 0.05 * i) for i in range(k)]),
        lj.as_arrays(lad))
    w = obj.weights._replace(effort=jnp.array([0.0, 1e-3, 1e-2]))
    w = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a, float), (k,)), w)
    want = jax.jit(jax.vmap(obj.terms))(gains)
    got = jax.jit(obj.batched_terms)(gains)
    for a, b in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(got),
                    strict=True):
        assert np.shape(a) == np.shape(b) == (k, obj.n_scenarios)
        np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-12)
    v = jax.jit(obj.batched)(gains, w)
    def member(tree, i):
        return jax.tree_util.tree_map(lambda a: a[i], tree)

    call = jax.jit(obj)
    each = [float(call(member(gains, i), member(w, i))) for i in range(k)]
    np.testing.assert_allclose(np.asarray(v), each, rtol=1e-12)
    assert len(set(each)) == k  # the weights and gains differ between the members


def test_another_seed_or_arm_shares_the_stored_program_and_gives_its_own_numbers(
        setup, values_dir):
    """The stored programs take the arm, the reference and the scenario set as arguments:
    the objectives of two seeds (other noise keys), of another arm (its own reference) and
    of another load (another scenario name) share one program, each call gives the numbers
    of a program that folds its own values in, and a digest by value still tells them
    apart."""
    from ladrc_jax import value_cache as vc
    from ladrc_jax.program_cache import SUFFIX
    from tuning import cache

    arm, ref, _, lad, _ = setup
    cache.clear()
    heavy = arm._replace(m2=1.3 * arm.m2, armature=(0.01, 0.005))
    objs = [make_objective(a, ("nominal", "corner_steps"), plan=PLAN, config=CFG,
                           reference=r, seed=seed)
            for a, r, seed in ((arm, ref, 0), (arm, ref, 1),
                               (heavy, lj.octagon_reference(heavy, plan=PLAN), 1))]
    # another load under another name: the names are labels, not part of the program
    objs.append(make_objective(arm, ("nominal@0.75", "corner_steps"), plan=PLAN, config=CFG,
                               reference=ref))
    got = [o.concrete_terms(lad) for o in objs]
    for o, g in zip(objs, got, strict=True):
        folded = jax.jit(o.terms)(lad)  # outside a stored program: the values as constants
        for a, b in zip(jax.tree_util.tree_leaves(folded), jax.tree_util.tree_leaves(g),
                        strict=True):
            np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-12)
    assert not np.allclose(got[0].increment, got[1].increment, rtol=1e-6)  # other noise
    assert not np.allclose(got[1].effort, got[2].effort, rtol=1e-3)  # another plant
    assert len(list(values_dir.glob(f"objective-terms-*{SUFFIX}"))) == 1
    assert len({vc.value_key(o) for o in objs}) == 4
    assert len({vc.digest(o, [])[0] for o in objs}) == 1
    # the scenarios enter digests through arrays only
    key = np.asarray(objs[1].arrays.scenarios.noise_key.value)
    assert key.dtype == np.uint32
    assert key.tolist() == np.asarray(objs[1].scenarios.noise_key).tolist()


def test_an_objective_built_in_traced_code_differentiates_through_its_arm(setup):
    """Its arrays traced (``grad`` with respect to the plant's link mass): they stay
    traced, not program arguments, and the derivative matches central differences."""
    import dataclasses

    _, _, obj, lad, _ = setup

    def value(m2):
        return dataclasses.replace(obj, arm=obj.arm._replace(m2=m2))(lad)

    m2 = float(obj.arm.m2)
    got = float(jax.jit(jax.grad(value))(m2))
    h = 1e-4 * m2
    want = (float(value(m2 + h)) - float(value(m2 - h))) / (2 * h)
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert got != 0.0
