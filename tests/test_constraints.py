"""Loop-margin constraints: conservative surrogates, barrier, restoration, hard acceptance,
and the limits as arguments of the programs (other limits, the same programs)."""

import dataclasses
import importlib

import jax
import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN as PLAN
from helpers import compilations

import ladrc_jax as lj
from ladrc_jax import margins as mg
from ladrc_jax import value_cache as vc
from tuning import cache
from tuning.constraints import ConstraintError, Constraints, margin_limit, restore
from tuning.fit import fit
from tuning.objective import ObjectiveConfig, make_objective
from tuning.parameterization import parameterization

LAD, PID = lj.paper_gains("simulation")


@pytest.fixture(scope="module")
def setup():
    obj = make_objective(lj.ArmParams(), ("nominal@1.5", "corner_steps"), plan=PLAN,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")),
                         constraints=Constraints())
    param = parameterization(LAD)
    start = restore(param, obj.constraint, LAD)
    return obj, param, start


_EXACT: dict = {}


def _exact(limit, gains):
    """Exact worst PM and Ms per joint at the limit's envelope points (compiled once)."""
    if id(limit) not in _EXACT:
        def margins(g):
            return [jax.vmap(lambda b, j=j: mg.joint_margins(g, j, b, limit.dt, limit.eso,
                                                             limit.plant))(limit.b[:, j])
                    for j in range(2)]
        _EXACT[id(limit)] = (limit, jax.jit(margins))
    ms = _EXACT[id(limit)][1](lj.as_arrays(gains))
    return (np.array([float(np.min(m.phase_margin_deg)) for m in ms]),
            np.array([float(np.max(m.ms)) for m in ms]))


def test_table1_violates_the_default_constraints_and_the_limit_refuses_it(setup):
    obj, _, _ = setup
    lim = obj.constraint
    pm, ms = _exact(lim, LAD)
    assert np.all(pm < 40) and np.all(ms < 2)  # Table 1: PM 33.8 / 35.3 deg, Ms 1.76 / 1.68
    rep = lim.report(LAD)
    assert not rep.feasible and np.all(rep.slack["min_phase_margin_deg"] < 0)
    assert np.all(np.asarray(jax.jit(lim.radius)(LAD)) > lim.rho_max)
    assert not np.isfinite(float(jax.jit(lim.barrier)(LAD)))
    value = jax.jit(obj.__call__, static_argnames="barrier")
    assert not np.isfinite(float(value(LAD))) and np.isfinite(float(value(LAD, barrier=False)))


def test_surrogates_never_flatter(setup):
    obj, _, start = setup
    lim = obj.constraint
    pm, ms = _exact(lim, start)
    rep = lim.report(start)
    assert np.all(rep.values["min_phase_margin_deg"] <= pm + 1e-9)
    assert np.all(rep.values["min_phase_margin_deg"] >= pm - 0.5 * np.log(len(lim.b)) - 1e-9)
    assert np.all(rep.values["max_ms"] >= ms - 1e-9)
    assert np.all(rep.values["max_ms"] <= ms + 0.01 * np.log(len(lim.b)) + 1e-9)


def test_restored_start_is_feasible_with_a_finite_barrier(setup):
    obj, _, start = setup
    lim = obj.constraint
    pm, ms = _exact(lim, start)
    assert np.all(pm >= 45.0) and np.all(ms <= 2.0)
    assert lim.report(start).feasible
    assert np.all(np.asarray(jax.jit(lim.radius)(start)) < 1.0)
    b = float(jax.jit(lim.barrier)(start))
    assert 0.0 <= b < np.inf
    value = jax.jit(obj.__call__, static_argnames="barrier")
    assert float(value(start)) == pytest.approx(float(value(start, barrier=False)) * (1 + b),
                                                rel=1e-9)


def test_barrier_vanishes_deep_inside():
    obj = make_objective(lj.ArmParams(), ("nominal",), plan=PLAN,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")),
                         constraints=Constraints(min_phase_margin_deg=5.0, max_ms=20.0))
    g = restore(parameterization(LAD), obj.constraint, LAD)
    assert g is LAD  # Table 1 already meets these
    assert float(jax.jit(obj.constraint.barrier)(LAD)) == 0.0


def test_every_accepted_iterate_is_feasible(setup):
    obj, param, start = setup
    h = fit(obj, start, steps=6, param=param, mode="forward", rollouts_per_grad=1.0)
    for i in np.nonzero(h.accepted)[0]:
        g = h.at(i)
        pm, ms = _exact(obj.constraint, g)
        assert np.all(pm >= 45.0) and np.all(ms <= 2.0), i
    assert np.all(np.isfinite(h.objective))


def test_impossible_constraints_name_the_constraint_and_the_best_value(monkeypatch):
    """PM >= 89 deg is out of reach: the restoration's least violation levels off (108.5
    from step 100 on) and it gives up after 125 of its 300 steps, naming the constraint."""
    fit_module = importlib.import_module("tuning.fit")  # (tuning.fit is also the function)
    obj = make_objective(lj.ArmParams(), ("nominal",), plan=PLAN,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")),
                         constraints=Constraints(min_phase_margin_deg=89.0))
    chunks = []
    real_fit = fit_module.fit
    monkeypatch.setattr(fit_module, "fit", lambda *a, **k: chunks.append(1) or real_fit(*a, **k))
    with pytest.raises(ConstraintError, match=r"min_phase_margin_deg=89.0 .*best value"):
        restore(parameterization(LAD), obj.constraint, LAD)
    assert 4 <= len(chunks) <= 6


def test_the_restoration_stops_where_two_chunks_gained_under_one_percent():
    from tuning.constraints import _plateau

    inf = float("inf")
    assert not _plateau([inf, 10.0, 9.95])  # too early to tell
    assert not _plateau([inf, 10.0, 5.0, 4.99])  # halved over the last two chunks
    assert _plateau([inf, 10.0, 9.95, 9.95])
    assert not _plateau([inf, 10.0, 9.95, 9.85])  # 1.5 % over two chunks: still going


def test_constraints_validate_their_fields():
    with pytest.raises(ValueError, match="Constraints.max_ms"):
        Constraints(max_ms=0.5)
    with pytest.raises(ValueError, match="Constraints.b_uncertainty"):
        Constraints(b_uncertainty=0.5)


def test_robust_mode_checks_scaled_gains(setup):
    obj, _, _ = setup
    robust = margin_limit(obj, Constraints(b_uncertainty=1.5))
    assert len(robust.b) == 3 * len(obj.constraint.b)
    np.testing.assert_allclose(robust.b[len(obj.constraint.b):2 * len(obj.constraint.b)],
                               obj.constraint.b)
    assert np.all(robust.report(LAD).values["max_ms"] >= obj.constraint.report(
        LAD).values["max_ms"] - 1e-9)
    # another uncertainty: other envelope gains (an argument), the same programs
    wider = margin_limit(obj, Constraints(b_uncertainty=1.8))
    assert vc.digest(wider, [])[0] == vc.digest(robust, [])[0]
    assert vc.value_key(wider) != vc.value_key(robust)
    assert wider.constraints.b_uncertainty == 1.8


def _at_level(obj, pm: float):
    return dataclasses.replace(obj, constraint=margin_limit(
        obj, Constraints(min_phase_margin_deg=pm)))


def test_other_limits_share_the_programs_and_keep_their_own_numbers(setup, monkeypatch):
    """A second phase-margin limit restores, tunes and reports with the first one's
    programs (none built), and gets what it gets with programs built for it alone."""
    obj, param, start = setup
    built = []
    real = cache._taking_arguments
    monkeypatch.setattr(cache, "_taking_arguments", lambda *a: built.append(a[0]) or real(*a))

    def run(pm):
        o = _at_level(obj, pm)
        g = restore(param, o.constraint, start)
        h = fit(o, g, steps=3, param=param, mode="forward", rollouts_per_grad=1.0)
        return o.constraint.report(h.final_gains), h

    rep50, _ = run(50.0)
    n = len(built)
    rep47, h47 = run(47.0)
    assert len(built) == n  # every program of the second limit was the first one's
    assert np.all(rep47.values["min_phase_margin_deg"] >= 47.0)
    assert np.all(rep50.values["min_phase_margin_deg"] >= 50.0)
    cache.clear()
    jax.clear_caches()
    alone, h_alone = run(47.0)
    assert {"loop margins", "fit evaluate"} <= set(built[n:])  # built again once cleared
    for a, b in ((h47.objective, h_alone.objective), (h47.theta, h_alone.theta)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(rep47.slack["min_phase_margin_deg"],
                                  alone.slack["min_phase_margin_deg"])


def test_another_arm_shares_the_programs_and_keeps_its_own_numbers(setup, monkeypatch):
    """Another arm (armature, link mass): its objective, envelope and limits are arguments
    of the first arm's programs, so restoring, tuning and reporting build none, and the
    numbers are those of programs built for it alone."""
    obj, param, start = setup
    built = []
    real = cache._taking_arguments
    monkeypatch.setattr(cache, "_taking_arguments", lambda *a: built.append(a[0]) or real(*a))

    def run(arm):
        o = make_objective(arm, ("nominal@1.5", "corner_steps"), plan=PLAN, config=obj.config,
                           constraints=Constraints())
        g = restore(param, o.constraint, start)
        h = fit(o, g, steps=3, param=param, mode="forward", rollouts_per_grad=1.0)
        return o.constraint.report(h.final_gains), h

    nominal = lj.ArmParams()
    other = nominal._replace(armature=(0.012, 0.006), m2=1.2 * nominal.m2)
    rep0, h0 = run(nominal)
    n = len(built)
    rep1, h1 = run(other)
    assert len(built) == n  # every program of the second arm was the first one's
    assert not np.allclose(h0.objective, h1.objective, rtol=1e-3)  # another plant
    assert not np.allclose(rep0.values["max_ms"], rep1.values["max_ms"], rtol=1e-3)
    cache.clear()
    jax.clear_caches()
    alone, h_alone = run(other)
    assert {"loop margins", "fit evaluate"} <= set(built[n:])  # built again once cleared
    for a, b in ((h1.objective, h_alone.objective), (h1.theta, h_alone.theta)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for name in rep1.values:
        np.testing.assert_array_equal(rep1.values[name], alone.values[name])


def test_a_design_s_slack_moves_with_the_limit_over_its_scale(setup):
    """The same design against PM limits 47 and 50 deg: the same worst-case values, slacks
    (value - limit) / 5 deg apart by 3 / 5, and Ms (limit 2.0 in both) unchanged."""
    obj, _, start = setup
    low, high = (margin_limit(obj, Constraints(min_phase_margin_deg=pm)).report(start)
                 for pm in (47.0, 50.0))
    np.testing.assert_array_equal(low.values["min_phase_margin_deg"],
                                  high.values["min_phase_margin_deg"])
    np.testing.assert_allclose(low.slack["min_phase_margin_deg"]
                               - high.slack["min_phase_margin_deg"], 0.6, rtol=1e-9)
    np.testing.assert_array_equal(low.slack["max_ms"], high.slack["max_ms"])
    assert margin_limit(obj, Constraints(min_phase_margin_deg=47.0)).constraints == Constraints(
        min_phase_margin_deg=47.0)


def _one(gains):
    """``gains`` as a batch of one design (the margins program's argument)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x, float)[None], lj.as_arrays(gains))


def test_the_margins_program_gives_the_slacks_and_their_jacobian(setup):
    """``margins_program``: the slacks of ``values_and_slack`` and their derivative with
    respect to wc, wo and b0 of each joint against central differences (float64)."""
    obj, _, start = setup
    lim = obj.constraint
    m = lim.margins_program()(_one(start))
    direct = jax.jit(lim.values_and_slack)(lj.as_arrays(start))
    np.testing.assert_allclose(m.slack[0], np.stack([direct[1][n] for n in lim.active]),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(m.stable[0], direct[2])
    lm = lim.margins_program()

    def slack_at(k, j, step):
        f = np.array(start[k], float)
        f[j] += step
        return np.asarray(lm(_one(start._replace(**{start._fields[k]: f}))).slack[0])

    for k in range(3):
        for j in range(2):
            h = 1e-6 * float(start[k][j])
            fd = (slack_at(k, j, h) - slack_at(k, j, -h)) / (2 * h)
            np.testing.assert_allclose(np.asarray(m.jac[k][0])[..., j], fd, rtol=1e-5,
                                       atol=1e-6 * np.abs(fd).max(), err_msg=f"field {k}, {j}")


@pytest.mark.parametrize("mode", ["forward", "reverse"])
def test_the_iteration_reads_the_margins_program_and_keeps_the_one_program_numbers(
        setup, mode, values_dir):
    """The constrained iteration (trial point, margins program, the rest) gives the value,
    gradient and feasibility index of the whole objective differentiated as one function,
    and refuses Table 1, which violates the constraints. Its three programs, loaded ahead
    side by side (``step.prefetch``), leave nothing to compile at the first call."""
    from tuning.fit import _compile_eval, batch_tree, compile_step, default_optimizer

    obj, param, start = setup
    lim = obj.constraint
    w = batch_tree(obj.weights, 1, np.float64)
    opt = default_optimizer()
    cache.clear()  # programs built with the store on (``values_dir``), so each is its own
    step = compile_step(obj, param, mode, lim, opt)
    for g, feasible in ((start, True), (LAD, False)):
        th = jax.numpy.asarray(param.from_gains(g))[None]
        z = np.zeros(1)
        args = (th, z, np.zeros_like(th), z, jax.vmap(opt.init)(th), z, w)
        if feasible:
            step.prefetch(*args)
            with compilations() as compiled:
                out = step(*args)
            assert compiled == []
        else:
            out = step(*args)
        assert bool(out.ok[0]) is feasible
        v, grad, r = _compile_eval(obj, param, mode, lim)(th, w)
        np.testing.assert_allclose(out.trial_radius, r, rtol=1e-12)
        if feasible:
            np.testing.assert_allclose(out.trial_value, v, rtol=1e-12)
            np.testing.assert_allclose(out.grad, grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())
        else:
            assert not np.isfinite(out.trial_value[0]) and not np.isfinite(v[0])


def test_restoring_tuning_and_reporting_trace_the_margins_once(setup, monkeypatch):
    """A constrained fit from an infeasible start (its restoration, the iterations, the
    report of the result) traces the loop margins once: in the program they all share."""
    obj, param, _ = setup
    traced = []
    real = mg.joint_margins
    monkeypatch.setattr(mg, "joint_margins", lambda *a: traced.append(1) or real(*a))
    before = vc.value_cache_dir()  # off: no stored program stands in for the tracing
    vc.disable_value_cache()
    cache.clear()
    jax.clear_caches()
    try:
        h = fit(obj, LAD, steps=2, param=param, mode="reverse", rollouts_per_grad=1.0)
        assert obj.constraint.report(h.final_gains).feasible
    finally:
        if before is not None:
            vc.enable_value_cache(before)
    assert len(traced) == 1
