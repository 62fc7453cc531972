"""Optimiser loop: gradient modes agree, the objective falls, bad steps are rejected."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import TUNING_SHORT_PLAN as PLAN

import ladrc_jax as lj
from ladrc_jax import value_cache as vc
from tuning import cache as tuning_cache
from tuning.fit import (
    _compile_eval,
    _compile_value,
    choose_mode,
    default_optimizer,
    fit,
    gradient_cost,
    measure_costs,
    rollouts_to_reach,
)
from tuning.objective import CustomObjective, ObjectiveConfig, make_objective
from tuning.parameterization import StabilityLimit, parameterization, stability_limit

LAD, PID = lj.paper_gains("simulation")


@pytest.fixture(scope="module")
def problem():
    obj = make_objective(scenarios=("nominal@0.5",), plan=PLAN,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")))
    p = parameterization(LAD)
    return obj, p, stability_limit(obj)


def test_forward_and_reverse_gradients_agree_with_finite_differences(problem):
    obj, p, lim = problem
    theta = p.from_gains(LAD)
    measure_costs(obj, p, theta, limit=lim)  # compiles the value program used below
    # the documented gradient costs: forward S x (1 + free gains), reverse 4 S rollouts
    assert gradient_cost("forward", 6, 1) == 7 and gradient_cost("reverse", 6, 3) == 12
    w = jax.tree_util.tree_map(lambda x: jnp.full(1, x), obj.weights)
    th = jnp.asarray(theta)[None]
    vf, gf, rf = _compile_eval(obj, p, "forward", lim)(th, w)
    vr, gr, rr = _compile_eval(obj, p, "reverse", lim)(th, w)
    # the value, recomputed in NumPy from the scenario's full trajectory (module docstring of
    # tuning.objective: tracking, increment and saturation terms at their default scales)
    out = obj.simulate(p.to_gains(jnp.asarray(theta)), 0)
    e2 = np.sum((np.asarray(out.x) - np.asarray(out.x_ref)) ** 2, axis=1)
    u = np.asarray(out.u)
    du2 = np.r_[0.0, np.sum(np.diff(u, axis=0) ** 2, axis=1)]
    umax = np.asarray(obj.scenario(0).u_max)
    over = np.sum(np.maximum(np.abs(u) / umax - 0.8, 0.0) ** 2, axis=1) / 0.2**2
    j = np.mean(e2) / 1e-4**2 + np.mean(du2) / 0.1**2 + np.mean(over)
    np.testing.assert_allclose(float(vf[0]), j, rtol=1e-9)
    np.testing.assert_allclose(float(vr[0]), j, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(gf), np.asarray(gr), rtol=1e-8, atol=1e-8)
    assert float(rf[0]) == float(rr[0]) and 0 < float(rf[0]) < 1
    # central differences on two coordinates (log wc[0], log b0[1])
    value = _compile_value(obj, p)  # compiled by measure_costs already

    def f(t):
        return float(value(jnp.asarray(t)[None], w)[0])

    for i in (0, 5):
        e = np.zeros(6)
        e[i] = 1e-5
        fd = (f(theta + e) - f(theta - e)) / 2e-5
        np.testing.assert_allclose(float(gf[0, i]), fd, rtol=1e-4)


def test_members_get_their_own_gradients_in_reverse_mode(problem):
    """Reverse mode evaluates K members' rollouts on one lane axis and differentiates the
    sum of their values: each member still gets its own gradient (forward mode, vmapped
    member by member, is the reference)."""
    obj, p, lim = problem
    theta = jnp.asarray(p.from_gains(LAD))
    th = jnp.stack([theta, theta + 0.05, theta - 0.03])
    w = jax.tree_util.tree_map(lambda x: jnp.full(3, x), obj.weights)
    w = w._replace(effort=jnp.array([0.0, 1e-3, 1e-2]))
    vf, gf, rf = _compile_eval(obj, p, "forward", lim)(th, w)
    vr, gr, rr = _compile_eval(obj, p, "reverse", lim)(th, w)
    assert gr.shape == (3, 6) and len(set(np.asarray(vr).tolist())) == 3
    np.testing.assert_allclose(np.asarray(vr), np.asarray(vf), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(gr), np.asarray(gf), rtol=1e-8, atol=1e-8)
    np.testing.assert_array_equal(np.asarray(rr), np.asarray(rf))


def test_fit_lowers_the_objective_and_records_the_history(problem):
    obj, p, lim = problem
    seen, stages = [], []
    h = fit(obj, LAD, steps=8, param=p, limit=lim, mode="auto",
            callback=lambda i, info: seen.append(i), stage=stages.append)
    assert h.mode in ("forward", "reverse") and h.stop_reason == "steps"
    # auto mode: each program compiled, then timed, before the run iterates
    assert stages[:6] == [f"{w} the {n}" for n in ("objective", "forward gradient",
                                                   "reverse gradient")
                          for w in ("compiling", "timing")]
    assert stages[-1] == "iterating"
    assert h.objective.shape == (9,) and h.theta.shape == (9, 6) and h.gains.wc.shape == (9, 2)
    assert seen == list(range(1, 9))
    assert h.final_objective < 0.8 * h.objective[0]
    assert h.best_objective <= h.final_objective
    np.testing.assert_allclose(h.objective[h.best_index()], h.best_objective)
    assert np.all(np.diff(h.rollouts) > 0)
    np.testing.assert_allclose(np.diff(h.rollouts), h.rollouts_per_grad)
    assert np.all(np.isfinite(h.theta)) and np.all(h.radius < 1.0)
    assert rollouts_to_reach(h, h.objective[0]) == h.rollouts[0]
    assert rollouts_to_reach(h, -1.0) is None
    # the recorded gains are the map of the recorded theta
    g3 = p.to_gains(jnp.asarray(h.theta[3]))
    np.testing.assert_allclose(np.asarray(g3.wo), h.gains.wo[3], rtol=1e-12)


def test_the_iteration_runs_from_a_stored_program_with_the_same_numbers(problem, values_dir):
    obj, p, lim = problem
    runs = {}
    for where in ("traced here", "stored"):
        tuning_cache.clear()  # no compiled step kept from an earlier run in the process
        vc.enable_value_cache(values_dir) if where == "stored" else vc.disable_value_cache()
        runs[where] = fit(obj, LAD, steps=3, param=p, limit=lim, mode="forward")
    tuning_cache.clear()
    assert len(list(values_dir.glob("fit-step-*.jaxexport"))) == 1
    for field in ("objective", "theta", "grad_norm", "radius"):
        np.testing.assert_array_equal(getattr(runs["stored"], field),
                                      getattr(runs["traced here"], field))


def test_another_learning_rate_shares_the_stored_iteration_with_the_same_numbers(
        problem, values_dir):
    """lr and the plateau's patience are arguments of the compiled iteration: two settings,
    one stored program, each run the numbers of an optimiser that folds them in (a chain
    built by hand)."""
    from tuning.fit import DEFAULT_CLIP, PLATEAU_FACTOR, PLATEAU_FLOOR, PLATEAU_RTOL

    obj, p, lim = problem
    tuning_cache.clear()
    vc.enable_value_cache(values_dir)
    settings = {0.05: 5, 0.1: 1}  # lr: patience
    runs = {lr: fit(obj, LAD, default_optimizer(lr, patience=n), steps=3, param=p, limit=lim,
                    mode="forward") for lr, n in settings.items()}
    assert len(list(values_dir.glob("fit-step-*.jaxexport"))) == 1
    vc.disable_value_cache()
    for lr, run in runs.items():
        by_hand = optax.chain(optax.clip_by_global_norm(DEFAULT_CLIP), optax.adam(lr),
                              optax.contrib.reduce_on_plateau(
                                  factor=PLATEAU_FACTOR, patience=settings[lr],
                                  rtol=PLATEAU_RTOL,
                                  min_scale=PLATEAU_FLOOR))
        want = fit(obj, LAD, by_hand, steps=3, param=p, limit=lim, mode="forward")
        np.testing.assert_allclose(run.theta, want.theta, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(run.objective, want.objective, rtol=1e-12)
    tuning_cache.clear()
    step = np.abs(runs[0.1].theta[1] - runs[0.1].theta[0])
    assert np.all(step > 1.5 * np.abs(runs[0.05].theta[1] - runs[0.05].theta[0]))


def test_the_patience_argument_is_the_one_each_run_gave():
    """On a plateau (the objective falls by far less than the plateau's 0.1 %), patience 1
    halves the step after one iteration and patience 5 does not: the program shared by the
    two settings reads each run's patience, not the first one's."""
    traces = []

    def flat(g, w):
        traces.append(1)
        return 1.0 + 1e-4 * jnp.sum(jnp.log(g.wc))

    obj = CustomObjective(flat, names=("flat",))
    p = parameterization(LAD)
    tuning_cache.clear()
    steps = {}
    for n in (5, 1, 5):
        h = fit(obj, LAD, default_optimizer(0.1, patience=n), steps=3, param=p, mode="forward")
        steps.setdefault(n, []).append(np.abs(np.diff(h.theta[:, 0])))
        if len(steps) == 1:
            first = len(traces)
    assert len(traces) == first  # the later runs traced nothing
    np.testing.assert_allclose(steps[5][0], [0.1, 0.1, 0.1], rtol=1e-3)
    np.testing.assert_allclose(steps[1][0], [0.1, 0.05, 0.025], rtol=1e-3)
    np.testing.assert_array_equal(steps[5][1], steps[5][0])
    tuning_cache.clear()


def test_pid_is_tuned_by_the_same_loop(problem):
    obj, _, _ = problem
    h = fit(obj, PID, steps=4, mode="forward", rollouts_per_grad=10.0)
    assert h.names == ("kp[0]", "kp[1]", "ki[0]", "ki[1]", "kd[0]", "kd[1]")
    assert h.final_objective < h.objective[0]
    np.testing.assert_allclose(h.gains.tf[-1], np.asarray(PID.tf))


def _wall_objective():
    """(log wc - log 400)^2 summed, NaN beyond wc = 100 rad/s (a region with no valid value)."""
    def f(g, w):
        val = jnp.sum((jnp.log(g.wc) - jnp.log(400.0)) ** 2)
        return jnp.where(jnp.any(g.wc > 100.0), jnp.nan, val)
    return CustomObjective(f)


def test_non_finite_steps_are_rejected_and_never_recorded():
    h = fit(_wall_objective(), LAD, optax.adam(0.3), steps=40, mode="forward",
            rollouts_per_grad=1.0, freeze=("wo", "b0"))
    assert np.all(np.isfinite(h.objective)) and np.all(np.isfinite(h.theta))
    assert np.all(h.gains.wc <= 100.0)
    assert (~h.accepted).sum() >= 3
    rejected = np.nonzero(~h.accepted)[0]
    # the trial after a rejection uses half the step scale
    i = rejected[0]
    assert h.step_scale[i + 1] == 0.5 * h.step_scale[i]
    np.testing.assert_array_equal(h.theta[i], h.theta[i - 1])  # a rejected step does not move
    assert float(np.max(h.gains.wc[-1])) > 60.0  # it still went as far as it could


def test_stability_limit_is_respected_during_the_run():
    lim = StabilityLimit((lj.ArmParams(),), 1e-3, "zoh")
    # pulls b0 down to the box floor, through the edge of the stability region
    pull = CustomObjective(lambda g, w: jnp.sum(jnp.log(g.b0) ** 2))
    h = fit(pull, LAD, optax.adam(0.2), steps=40, mode="forward", rollouts_per_grad=1.0,
            limit=lim, freeze=("wc", "wo"))
    assert np.all(h.radius < 1.0)
    assert (~h.accepted).any()  # steps into the unstable region were refused
    assert lim.report(h.final_gains).stable
    assert float(np.min(h.gains.b0[-1])) < float(np.min(LAD.b0))  # moved towards the edge


def test_run_stops_when_no_step_is_admissible():
    start = jnp.asarray(LAD.wc)
    only_start = CustomObjective(  # finite only within 1e-9 of the start
        lambda g, w: jnp.where(jnp.all(jnp.abs(g.wc / start - 1) < 1e-9), 0.0, jnp.nan)
        + jnp.sum(jnp.log(g.wc)))
    h = fit(only_start, LAD, steps=100, mode="forward", rollouts_per_grad=1.0,
            freeze=("wo", "b0"))
    assert h.stop_reason == "min_scale" and h.iterations < 40
    assert not h.accepted[1:].any()


def test_any_optax_transformation_is_accepted():
    target = np.array([50.0, 60.0])
    quad = CustomObjective(lambda g, w: jnp.sum((jnp.log(g.wc) - jnp.log(target)) ** 2))
    h = fit(quad, LAD, optax.sgd(0.2), steps=60, mode="reverse", rollouts_per_grad=1.0,
            freeze=("wo", "b0"))
    np.testing.assert_allclose(h.final_gains.wc, target, rtol=1e-3)
    np.testing.assert_allclose(h.final_gains.b0, np.asarray(LAD.b0), rtol=1e-12)


def test_mode_choice_and_argument_checks():
    assert choose_mode({"forward": 1.0, "reverse": 0.5}) == "reverse"
    assert choose_mode({"forward": 1.0, "reverse": 0.9}) == "forward"
    quad = CustomObjective(lambda g, w: jnp.sum(jnp.log(g.wc) ** 2))
    with pytest.raises(ValueError, match="mode"):
        fit(quad, LAD, steps=1, mode="sideways", rollouts_per_grad=1.0)
    with pytest.raises(ValueError, match="steps"):
        fit(quad, LAD, steps=-1)
    with pytest.raises(ValueError, match="lr"):
        default_optimizer(-0.1)
    with pytest.raises(ValueError, match="not finite at the start"):
        fit(CustomObjective(lambda g, w: jnp.sum(g.wc) * jnp.inf), LAD, steps=1,
            mode="forward", rollouts_per_grad=1.0)
    # a start said to be checked that is outside the stability region still fails there
    bare = StabilityLimit((lj.ArmParams(armature=(0.0, 0.0)),), 1e-3, "zoh")
    with pytest.raises(ValueError, match="not finite at the start.*spectral radius"):
        fit(quad, LAD, steps=1, mode="forward", limit=bare, on_unstable="checked",
            rollouts_per_grad=1.0)


def test_the_step_size_halves_at_each_plateau_of_the_objective_down_to_its_floor():
    # Adam's step under a constant gradient is the step size itself (m/sqrt(v) = 1)
    lr, p = 0.05, 3
    opt = optax.with_extra_args_support(default_optimizer(lr, patience=p))
    for falling in (True, False):  # 1 % per step (progress) or a constant objective
        state = opt.init(jnp.zeros(1))
        for k in range(10 * p):
            value = jnp.asarray(0.99 ** k if falling else 1.0)
            upd, state = opt.update(jnp.ones(1), state, jnp.zeros(1), value=value)
            size = lr if falling else lr * max(0.5 ** (k // p), 0.02)
            np.testing.assert_allclose(-float(upd[0]), size, rtol=1e-6)
    constant = default_optimizer(lr, patience=None)
    upd, _ = constant.update(jnp.ones(1), constant.init(jnp.zeros(1)))
    np.testing.assert_allclose(-float(upd[0]), lr, rtol=1e-6)
    with pytest.raises(ValueError, match="patience=0"):
        default_optimizer(lr, patience=0)


def test_the_plateau_rule_settles_adam_where_a_constant_step_keeps_circling():
    target = 1.2 * np.asarray(LAD.wc)  # 0.18 away in log: within reach of either
    quad = CustomObjective(lambda g, w: jnp.sum(jnp.abs(jnp.log(g.wc) - jnp.log(target))))
    errors = {}
    for patience in (None, 5):
        h = fit(quad, LAD, default_optimizer(0.05, patience=patience), steps=150,
                mode="reverse", rollouts_per_grad=1.0, freeze=("wo", "b0"))
        errors[patience] = np.max(np.abs(np.log(h.final_gains.wc / target)))
    assert errors[5] < 0.25 * errors[None]  # measured 0.09


def test_the_batched_initial_state_is_one_program_per_optimiser():
    """The multi-start check and the run get the same jitted ``init`` for one optimiser (so
    the second traces nothing), equal to the vmapped ``init``; an optimiser that cannot be
    hashed gets a program of its own."""
    from tuning.fit import batched_init, default_optimizer

    opt = default_optimizer(0.05)
    assert batched_init(opt) is batched_init(opt)
    theta = np.arange(6.0).reshape(2, 3)
    for a, b in zip(jax.tree_util.tree_leaves(batched_init(opt)(theta)),
                    jax.tree_util.tree_leaves(jax.vmap(opt.init)(theta)), strict=True):
        np.testing.assert_array_equal(a, b)

    class Unhashable(optax.GradientTransformation):
        __hash__ = None

    odd = Unhashable(*optax.adam(0.1))
    for a, b in zip(jax.tree_util.tree_leaves(batched_init(odd)(theta)),
                    jax.tree_util.tree_leaves(jax.vmap(odd.init)(theta)), strict=True):
        np.testing.assert_array_equal(a, b)
