"""Gradient-based tuning on optax: ``fit(objective, init, optimizer, steps, ...)``.

The optimiser works on the free unconstrained coordinates theta of a ``Parameterization``
(log bandwidths, log wo/wc through a softplus, log b0; or log kp, ki, kd). One iteration:

1. ``updates = optimizer.update(grad, state, theta, value=objective)``; the trial point is
   ``clip(theta + s * updates)`` (box projection), ``s`` the step scale (starts at 1);
2. objective, gradient and the stability radius are evaluated at the trial point;
3. the step is *accepted* when objective and gradient are finite and the linearised discrete
   loop is stable (``StabilityLimit``); then ``s <- min(1, 2 s)``. Otherwise the step is
   rejected: theta and the optimiser state stay, ``s <- s / 2`` (the next trial is shorter).

So gains with NaN or a diverged rollout are never accepted, recorded or written. The run stops
early when ``s`` falls below ``min_scale``.

Gradient modes: ``"forward"`` (``jax.jacfwd``, one tangent per free coordinate, constant
memory), ``"reverse"`` (``jax.value_and_grad`` with the rollout step under
``jax.checkpoint``), or ``"auto"``: both are compiled and timed once and the faster is used.
Forward mode is the more accurate one in float32 (against float64, the default objective's
gradient errs by 1.6 % of its norm at the feasible start in forward mode, 2.6 % in reverse
mode, whose loop parameters' cotangents are summed pairwise over the steps, see
``ladrc_jax.run_loop``; ``benchmarks/bench_gradient_accuracy.py``), so auto keeps forward mode
unless reverse mode is faster by more than ``AUTO_REVERSE_MARGIN``. For the default objective
reverse mode is 3.4x faster per gradient on 2 cores, and ``ladrc-jax tune`` uses it by default.

Rollout accounting: one objective value costs S rollouts (S scenarios); one gradient costs a
fixed, documented number of rollouts per mode (``gradient_cost``): S (1 + n) in forward mode
(n free coordinates: one primal and n tangents; measured 6.5-7.3 x the value for n = 6 on 2
cores, 10.1 x for the constrained default objective) and 4 S in reverse mode (measured
3.7-4.3 x; 2.8 x for the constrained default objective). ``History.rollouts`` is the cumulative
count, so a search baseline can be given the same budget, and two identical runs count the
same (``measure_costs`` still times both modes for ``mode="auto"``; the loop-margin
evaluations of constrained tuning are not counted: they cost well under one rollout).

Checkpoints: with ``checkpoint=path`` the complete loop state (``tuning.run_state``: theta,
objective, gradient, optimiser state, step scale, history) is saved atomically every
``checkpoint_every`` iterations, at the end, and when the run is interrupted
(KeyboardInterrupt, then re-raised).
``resume=True`` continues from it and reproduces the uninterrupted run.

One module past 400 lines: the optimiser defaults, the compiled iteration, the gradient modes
it is compiled for and their rollout accounting share one signature and one loop; the run's
state and its checkpoint validation are in ``tuning.run_state``.
"""

from __future__ import annotations

import time
from functools import lru_cache, partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ladrc_jax.errors import InputError
from ladrc_jax.program_args import Argument
from ladrc_jax.program_cache import load_ahead
from tuning.cache import memoised, memoised_program, row_shards
from tuning.checkpoint import (
    remove_stale_temporaries,
)
from tuning.constraints import MarginLimit, frozen_slack
from tuning.objective import Objective, Weights
from tuning.parameterization import (
    Parameterization,
    StabilityLimit,
    check_start,
    default_limit,
    limit_applies,
    parameterization,
)
from tuning.run_state import (
    REC_KEYS,
    LoopState,
    load_state,
    record,
    run_fingerprint,
    save_state,
)

MODES = ("auto", "forward", "reverse")
AUTO_REVERSE_MARGIN = 1.25
DEFAULT_LR = 0.05
DEFAULT_CLIP = 1.0
DEFAULT_PATIENCE = 5  # accepted iterations without progress before the step halves
PLATEAU_RTOL = 1e-3  # progress: the objective falls below (1 - rtol) x its best
PLATEAU_FACTOR = 0.5  # the step size's fall at a plateau
PLATEAU_FLOOR = 0.02  # the step size stops falling at this fraction of lr
MIN_SCALE = 1e-6  # the run stops when every step scale falls below this


def default_optimizer(lr: float = DEFAULT_LR, clip: float = DEFAULT_CLIP,
                      patience: int | None = DEFAULT_PATIENCE):
    """``optax.chain(clip_by_global_norm(clip), adam(lr), reduce_on_plateau(...))``.

    lr is in units of the log coordinates: 0.05 moves a gain by about 5 % per iteration.
    The step size halves (``PLATEAU_FACTOR``) whenever ``patience`` accepted iterations pass
    without the objective falling below (1 - ``PLATEAU_RTOL``) times its best, down to
    ``PLATEAU_FLOOR`` x lr (``optax.contrib.reduce_on_plateau``, fed the objective at the
    current iterate); ``patience=None`` keeps it at lr. A start far from the optimum (PID
    from Table 1) keeps the full step while it makes progress; near one, where Adam at a
    constant step circles the optimum (the default LADRC problem's objective wanders by
    0.1 % from iteration 60 to 200), the step shrinks and the iterate settles. The state
    is the optimiser's, so checkpoints keep it and a resumed run follows the same path.
    The same (lr, clip, patience) gives the same object, and lr and patience are arguments
    of the compiled iteration of ``fit``, not constants: a run with another lr or patience
    (not None) reuses the iteration that an earlier run in the process, or a stored program
    on disk, has (``ladrc_jax.program_args``).
    """
    if not (lr > 0 and np.isfinite(lr)):
        raise InputError(f"lr={lr} is out of range; allowed (0, inf)")
    if patience is not None and not (isinstance(patience, (int, np.integer)) and patience >= 1):
        raise InputError(f"patience={patience!r} is out of range; allowed integers >= 1 or"
                         " None")
    return _optimizer(float(lr), float(clip), None if patience is None else int(patience))


_SETTINGS: dict = {}  # id of a default_optimizer object -> its settings (objects kept alive)


@lru_cache(maxsize=None)
def _optimizer(lr: float, clip: float, patience: int | None):
    opt = _chain(lr, clip, patience)
    # lr and patience as program arguments: another --lr or --lr-patience reuses the
    # compiled iteration (_traced_optimizer); None (no plateau) is another program
    count = None if patience is None else Argument(np.int32(patience))
    _SETTINGS[id(opt)] = ("default_optimizer", Argument(lr), clip, count, PLATEAU_FACTOR,
                          PLATEAU_RTOL, PLATEAU_FLOOR)
    return opt


def _chain(lr, clip: float, patience):
    """The transformation of ``default_optimizer``; ``lr`` and ``patience`` (an integer or
    None) numbers or traced scalars."""
    parts = [optax.clip_by_global_norm(clip), optax.adam(lr)]
    if patience is not None:
        parts.append(optax.contrib.reduce_on_plateau(
            factor=PLATEAU_FACTOR, patience=patience, rtol=PLATEAU_RTOL,
            min_scale=PLATEAU_FLOOR))
    return optax.chain(*parts)


def _optimizer_value(optimizer):
    """The settings of a ``default_optimizer`` object (a value that names what it computes;
    its lr and patience ``Argument`` s); any other transformation as itself (a value only by
    identity)."""
    return _SETTINGS.get(id(optimizer), optimizer)


def _traced_optimizer(optimizer):
    """``optimizer`` for a traced program: a ``default_optimizer`` built again with its lr
    and patience read by ``Argument.get`` (the program's arguments in a stored program), any
    other as it is. Its state is the same tree (Adam's and the plateau's state hold neither)."""
    settings = _SETTINGS.get(id(optimizer))
    if settings is None:
        return optimizer
    _, lr, clip, count = settings[:4]
    return _chain(lr.get(), clip, None if count is None else count.get())


class History(NamedTuple):
    """Per-iteration record of a run; index 0 is the start, index i after i iterations.

    Arrays have a leading iteration axis (N + 1); a Pareto run adds a member axis after it.

    Attributes
    ----------
    objective : (N+1,) objective at the current (accepted) iterate.
    gains : gains NamedTuple whose fields are stacked (N+1, 2).
    grad_norm : (N+1,) Euclidean norm of the gradient in theta.
    theta : (N+1, n) free coordinates.
    accepted : (N+1,) bool, whether the step of iteration i was accepted (True at 0).
    step_scale : (N+1,) step scale s used for the trial of iteration i.
    radius : (N+1,) worst-case spectral radius of the linear loop (0 when not computed).
    rollouts : (N+1,) cumulative cost in forward rollouts.
    wall_time_s : (N+1,) wall time since the start of the run (s).
    mode : gradient mode used ("forward" or "reverse").
    rollouts_per_grad : cost of one gradient evaluation (rollouts).
    stop_reason : "steps", "min_scale" or "interrupted".
    names : names of the free coordinates.
    """

    objective: np.ndarray
    gains: Any
    grad_norm: np.ndarray
    theta: np.ndarray
    accepted: np.ndarray
    step_scale: np.ndarray
    radius: np.ndarray
    rollouts: np.ndarray
    wall_time_s: np.ndarray
    mode: str
    rollouts_per_grad: float
    stop_reason: str
    names: tuple

    @property
    def iterations(self) -> int:
        return int(self.objective.shape[0]) - 1

    def at(self, i: int):
        """Gains of iterate i (fields (2,) numpy)."""
        return type(self.gains)(*(np.asarray(f)[i] for f in self.gains))

    @property
    def final_gains(self):
        return self.at(-1)

    @property
    def final_objective(self) -> float:
        return float(self.objective[-1])

    def best_index(self) -> int:
        return int(np.argmin(np.where(np.isfinite(self.objective), self.objective, np.inf),
                             axis=0))

    @property
    def best_gains(self):
        return self.at(self.best_index())

    @property
    def best_objective(self) -> float:
        return float(self.objective[self.best_index()])


# ------------------------------------------------------------------------------------------
# compiled pieces


def _value_fn(objective: Objective, param: Parameterization, remat: bool):
    """value(theta, w, *margins): ``margins`` (when given) are the slacks and their Jacobian
    at theta (``tuning.constraints.LoopSlacks``' ``slack``, ``jac``), which the objective's
    barrier then reads instead of computing the margins (``frozen_slack``)."""
    def value(theta, w, *margins):
        gains = param.to_gains(theta)
        slack = frozen_slack(gains, *margins) if margins else None
        return _call(objective, gains, w, remat, slack)
    return value


def _call(objective, gains, w, remat, slack):
    if slack is None:
        return objective(gains, w, remat=remat)
    return objective(gains, w, remat=remat, slack=slack)


def _value_and_grad_fn(objective, param, mode: str):
    """vg(theta, w, *margins) -> (value, gradient with respect to theta)."""
    if mode == "forward":
        value = _value_fn(objective, param, remat=False)

        def vg(theta, w, *margins):
            def pair(t):  # the value traced once, returned as output and as aux
                v = value(t, w, *margins)
                return v, v

            g, v = jax.jacfwd(pair, has_aux=True)(theta)
            return v, g
        return vg
    if mode == "reverse":
        return jax.value_and_grad(_value_fn(objective, param, remat=True))
    raise InputError(f"mode={mode!r} is not allowed; choose one of {MODES}")


def _members_value_and_grad(objective, param, mode: str):
    """``jax.vmap(_value_and_grad_fn(...))`` over a member axis: (theta (K, n), w (K, ...),
    *margins (K, ...)) -> (values (K,), gradients (K, n)). In reverse mode an ``Objective``
    runs its members' rollouts on one lane axis (``Objective.batched``): the gradient of the
    sum of the members' values is each member's own gradient, since no member depends on
    another's coordinates."""
    if mode != "reverse" or not isinstance(objective, Objective):
        return jax.vmap(_value_and_grad_fn(objective, param, mode))

    def vg(theta, w, *margins):
        def total(th):
            gains = jax.vmap(param.to_gains)(th)
            slack = jax.vmap(frozen_slack)(gains, *margins) if margins else None
            v = (objective.batched(gains, w, remat=True) if slack is None
                 else objective.batched(gains, w, remat=True, slack=slack))
            return jnp.sum(v), v

        (_, v), g = jax.value_and_grad(total, has_aux=True)(theta)
        return v, g
    return vg


def _radius_fn(param: Parameterization, limit: StabilityLimit | None):
    def radius(theta):
        if not limit_applies(param, limit):
            return jnp.zeros((), theta.dtype)
        return jnp.max(limit.radius(param.to_gains(theta))).astype(theta.dtype)
    return radius


def _compile_eval(objective, param, mode, limit):
    """jit of (theta, w -> (value, grad, radius)) over a member axis (the members' values
    and gradients as the iteration computes them, ``_members_value_and_grad``)."""
    def build():
        vg = _members_value_and_grad(objective, param, mode)
        radius = jax.vmap(_radius_fn(param, limit))

        def members(theta, w):
            v, g = vg(theta, w)
            return v, g, radius(theta)
        return jax.jit(members)
    return memoised("fit eval", (objective, param, mode, limit), build)


class _Step(NamedTuple):
    """Output of one compiled iteration (K members): the new state, whether the trial was
    accepted, and the raw trial values (the start check reports them)."""

    theta: Any
    value: Any
    grad: Any
    radius: Any
    opt_state: Any
    scale: Any
    ok: Any
    grad_norm: Any
    trial_value: Any
    trial_radius: Any


def compile_step(objective, param, mode, limit, optimizer, shards: int = 1):
    """One iteration of the loop (module docstring, steps 1-3):
    ``step(theta, value, grad, radius, opt_state, scale, w) -> _Step``.

    ``shards`` devices each run the iteration of their block of the members
    (``tuning.cache.row_shards``; the members are independent, so each computes what it
    would on one device with that block's size).

    With ``scale = 0`` and a zero gradient the trial point is ``theta`` itself (``clip`` of a
    point in the box), which is how the start is evaluated by the same program. With a
    ``default_optimizer`` the traced programs are kept on disk (``ladrc_jax.program_cache``),
    so a later process with the same objective skips the tracing.

    An objective with loop constraints (its ``constraint``, a
    ``tuning.constraints.MarginLimit``) is iterated in three programs: the trial point, its
    margins (``MarginLimit.margins_program``, the program the margin report and the
    feasibility restoration use, so a process compiles the margins once) and the rest of
    the iteration, whose barrier and feasibility index read those margins (``frozen_slack``);
    ``step.prefetch(*args)`` (arguments as the step's) then loads the three side by side
    (``ladrc_jax.program_cache.load_ahead``) before a first call. Otherwise the iteration is
    one program.
    """
    margins = _margins_limit(objective)
    inputs = (objective, param, mode, limit, _optimizer_value(optimizer))
    if margins is None:
        return memoised_program("fit step", inputs,
                                lambda: _iteration(objective, param, mode, limit, optimizer),
                                _step_tree, shards=shards)
    propose = memoised_program("fit trial", (param, _optimizer_value(optimizer)),
                               lambda: _proposal(param, optimizer), _trial_tree(param),
                               shards=shards)
    at = margins.margins_program(shards)
    rest = memoised_program("fit evaluate", inputs,
                            lambda: _evaluation(objective, param, mode, limit, margins),
                            _step_tree, shards=shards)

    def step(theta, value, grad, radius, opt_state, scale, w):
        theta_try, state_try, gains_try = propose(grad, opt_state, theta, value, scale)
        return rest(theta, value, grad, radius, opt_state, scale, w, theta_try, state_try,
                    at(gains_try))

    def prefetch(theta, value, grad, radius, opt_state, scale, w):
        trial = (grad, opt_state, theta, value, scale)
        theta_try, state_try, gains_try = jax.eval_shape(propose, *trial)
        m = jax.eval_shape(at, gains_try)
        load_ahead([(rest, (theta, value, grad, radius, opt_state, scale, w, theta_try,
                            state_try, m)), (at, (gains_try,)), (propose, trial)])

    step.prefetch = prefetch  # the three programs loaded side by side before the first call
    return step


def _margins_limit(objective):
    """The ``MarginLimit`` whose margins ``objective``'s value reads (its ``constraint``,
    with at least one constraint set), else None."""
    c = getattr(objective, "constraint", None)
    return c if isinstance(c, MarginLimit) and c.active else None


def _update_fn(optimizer):
    def update(grad, opt_state, theta, value):  # value: for schedules that read it
        # lr and patience: the program's arguments
        tx = optax.with_extra_args_support(_traced_optimizer(optimizer))
        return tx.update(grad, opt_state, theta, value=value)
    return update


def _proposal(param, optimizer, gains: bool = True):
    """(grad, opt_state, theta, value, scale) -> the trial point, its optimiser state and
    (``gains``) its gains (K members)."""
    update = _update_fn(optimizer)

    def propose(grad, opt_state, theta, value, scale):
        upd, state_try = jax.vmap(update)(grad, opt_state, theta, value)
        theta_try = param.clip(theta + scale[:, None] * upd)
        if not gains:
            return theta_try, state_try
        return theta_try, state_try, jax.vmap(param.to_gains)(theta_try)
    return propose


def _trial_tree(param):
    """The output tree of ``_proposal``'s program for its arguments (the opt_state's)."""
    gains = jax.tree_util.tree_map(lambda x: 0, param.template)
    return lambda args: jax.tree_util.tree_structure((0, args[1], gains))


def _accept(theta, value, grad, radius, opt_state, scale, theta_try, state_try, v, g, r,
            rho_max):
    """``_Step`` of a trial (value v, gradient g, feasibility index r): accepted where all
    are finite and r < rho_max."""
    ok = (jnp.isfinite(v) & jnp.all(jnp.isfinite(g), axis=-1)
          & jnp.all(jnp.isfinite(theta_try), axis=-1) & (r < rho_max))
    pick = partial(_pick, ok)
    g_new = pick(g, grad)
    return _Step(pick(theta_try, theta), pick(v, value), g_new, pick(r, radius),
                 jax.tree_util.tree_map(pick, state_try, opt_state),
                 jnp.where(ok, jnp.minimum(2.0 * scale, 1.0), 0.5 * scale), ok,
                 jnp.linalg.norm(g_new, axis=-1), v, r)


def _rho_max(param, limit) -> float:
    return limit.rho_max if limit_applies(param, limit) else np.inf


def _iteration(objective, param, mode, limit, optimizer):
    """The whole iteration as one function (an objective without loop constraints)."""
    vg = _members_value_and_grad(objective, param, mode)
    radius_fn = _radius_fn(param, limit)
    propose = _proposal(param, optimizer, gains=False)
    rho_max = _rho_max(param, limit)

    def step(theta, value, grad, radius, opt_state, scale, w):
        theta_try, state_try = propose(grad, opt_state, theta, value, scale)
        v, g = vg(theta_try, w)
        r = jax.vmap(radius_fn)(theta_try)
        return _accept(theta, value, grad, radius, opt_state, scale, theta_try, state_try,
                       v, g, r, rho_max)
    return step


def _evaluation(objective, param, mode, limit, margins):
    """The iteration after its trial point, given the trial's ``LoopSlacks`` (K members):
    value and gradient (the barrier from the given margins), feasibility index (from them
    too when ``limit`` is the objective's constraint) and the accept rule."""
    vg = _members_value_and_grad(objective, param, mode)
    rho_max = _rho_max(param, limit)
    if limit is margins and limit_applies(param, limit):
        def radii(theta_try, m):
            r = jax.vmap(lambda mk: jnp.max(margins.radius_of(mk)))(m)
            return r.astype(theta_try.dtype)
    else:
        radius_fn = jax.vmap(_radius_fn(param, limit))

        def radii(theta_try, m):
            return radius_fn(theta_try)

    def rest(theta, value, grad, radius, opt_state, scale, w, theta_try, state_try, m):
        v, g = vg(theta_try, w, m.slack, m.jac)
        return _accept(theta, value, grad, radius, opt_state, scale, theta_try, state_try,
                       v, g, radii(theta_try, m), rho_max)
    return rest


def _step_tree(args):
    """The tree of ``_Step`` for the arguments of the compiled step (its opt_state's)."""
    return jax.tree_util.tree_structure(_Step(0, 0, 0, 0, args[4], 0, 0, 0, 0, 0))


def _compile_value(objective, param):
    def build():
        if isinstance(objective, Objective):  # the members' rollouts on one lane axis
            return jax.jit(lambda th, w: objective.batched(jax.vmap(param.to_gains)(th), w))
        return jax.jit(jax.vmap(_value_fn(objective, param, remat=False)))
    return memoised("fit value", (objective, param), build)


def _time(fn, *args, repeats: int = 2, stage=None, name="") -> tuple[float, float]:
    """(first-call seconds incl. compile, best of ``repeats`` later calls); ``stage(text)``
    is told of the compilation and of the timing."""
    stage = stage or (lambda text: None)
    stage(f"compiling the {name}")
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    stage(f"timing the {name}")
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def batch_tree(tree, k: int, dtype):
    """Repeat every leaf of a pytree (e.g. ``Weights``) k times along a new leading axis
    (numpy arrays: on the host, no operation of JAX to trace)."""
    return jax.tree_util.tree_map(
        lambda w: np.broadcast_to(np.asarray(w, dtype), (k,) + np.shape(w)), tree)


def measure_costs(objective: Objective, param: Parameterization, theta, weights=None,
                  modes=("forward", "reverse"), limit=None, stage=None) -> dict:
    """Measured seconds of one value and one gradient evaluation per mode (``stage(text)``,
    if given, is told what is compiled and timed).

    Returns
    -------
    {"value": s, "forward": s, "reverse": s, "compile": {name: s}, "rollouts_per_value": S,
    "rollouts_per_grad": {mode: S * t_mode / t_value}}.
    """
    theta = jnp.atleast_2d(jnp.asarray(theta))
    w = batch_tree(objective.weights if weights is None else weights, theta.shape[0],
                   theta.dtype)
    out = {"compile": {}}
    out["compile"]["value"], out["value"] = _time(_compile_value(objective, param), theta, w,
                                                  repeats=5, stage=stage, name="objective")
    for m in modes:
        out["compile"][m], out[m] = _time(_compile_eval(objective, param, m, limit), theta, w,
                                          repeats=3, stage=stage, name=f"{m} gradient")
    s = objective.n_scenarios
    out["rollouts_per_value"] = float(s)
    out["rollouts_per_grad"] = {m: s * out[m] / out["value"] for m in modes}
    return out


REVERSE_COST = 4.0  # rollouts per scenario of one reverse-mode gradient


def gradient_cost(mode: str, n_free: int, n_scenarios: int) -> float:
    """Rollouts charged for one gradient (module docstring): S (1 + n) forward, 4 S reverse."""
    if mode == "forward":
        return float(n_scenarios * (1 + n_free))
    if mode == "reverse":
        return float(n_scenarios * REVERSE_COST)
    raise InputError(f"mode={mode!r} is not allowed; choose 'forward' or 'reverse'")


def choose_mode(costs: dict) -> str:
    """The auto choice from ``measure_costs``: forward unless reverse is clearly faster."""
    return "reverse" if costs["reverse"] * AUTO_REVERSE_MARGIN < costs["forward"] else "forward"


# ------------------------------------------------------------------------------------------
# the loop (members batched: K = 1 for fit, K weights for a Pareto front)


def run_members(objective: Objective, param: Parameterization, theta0, weights_batched, optimizer,
         steps: int, *, mode: str, limit, rollouts_per_grad, checkpoint, checkpoint_every,
         resume, callback, min_scale, meta, stage=None, evaluated=None):
    """The tuning loop of ``fit`` over K members at once (``weights_batched``: leaves with
    leading axis K, ``theta0`` (K, n)); ``pareto_front`` runs it with K effort weights.

    Returns
    -------
    (records: {key: (iterations + 1, K, ...) array}, mode, rollouts per gradient,
    stop reason); ``history_of`` turns them into a ``History``. ``stage(text)``, if given, is
    told when compiling, timing and iterating begin. ``evaluated``: the compiled step's output
    at ``theta0`` with a zero step (``tuning.multistart.finite_starts`` has it), used instead
    of evaluating the start again.
    """
    stage = stage or (lambda text: None)
    # on the host: each operation of JAX would be a program to trace and look up
    theta0 = np.atleast_2d(np.asarray(theta0, jnp.result_type(float)))
    k, dtype = theta0.shape[0], theta0.dtype
    w = jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), weights_batched)
    fingerprint = run_fingerprint(objective, param, k, meta)
    opt_template = batched_init(optimizer)(theta0)
    saved = None
    if checkpoint is not None:
        remove_stale_temporaries(checkpoint)
    if resume:
        if checkpoint is None:
            raise InputError("resume=True needs checkpoint=PATH")
        saved, saved_meta = load_state(checkpoint, fingerprint, opt_template, dtype, steps, mode)
        mode = saved_meta["mode"]
        rollouts_per_grad = float(saved_meta["rollouts_per_grad"])
    if mode not in MODES:
        raise InputError(f"mode={mode!r} is not allowed; choose one of {MODES}")
    if mode == "auto":
        first = jax.tree_util.tree_map(lambda x: x[0], w)
        mode = choose_mode(measure_costs(objective, param, theta0[:1], first,
                                         ("forward", "reverse"), limit, stage))
    if rollouts_per_grad is None:
        rollouts_per_grad = gradient_cost(mode, param.n, objective.n_scenarios)
    rollouts_per_grad = float(rollouts_per_grad)
    shards = row_shards(k)
    step = compile_step(objective, param, mode, limit, optimizer, shards)

    t_start = time.perf_counter()
    if saved is not None:
        st = saved
        t_start -= st.elapsed
    else:
        stage(f"compiling the {mode} gradient" + (f" ({shards} devices)" if shards > 1 else ""))
        zero = np.zeros(k, dtype)
        start = (theta0, zero, np.zeros_like(theta0), zero, opt_template, zero, w)
        if evaluated is None and hasattr(step, "prefetch"):
            step.prefetch(*start)
        s0 = evaluated if evaluated is not None else step(*start)
        if not bool(np.all(np.asarray(s0.ok))):
            raise InputError(
                f"the objective or its gradient is not finite at the start (objective"
                f" {np.asarray(s0.trial_value).tolist()}, spectral radius"
                f" {np.asarray(s0.trial_radius).tolist()}): the start rollout diverges;"
                " choose other start gains")
        rec = {key: [] for key in REC_KEYS}
        st = LoopState(0, s0.theta, s0.value, s0.grad, s0.radius, opt_template,
                        np.ones(k, dtype), k * rollouts_per_grad, time.perf_counter() - t_start,
                        rec)
        record(rec, st, np.ones(k, bool), np.ones(k), s0.grad_norm)
    stop_reason = "steps"
    stage("iterating")
    try:
        while st.iteration < steps:
            if bool(np.all(np.asarray(st.scale) < min_scale)):
                stop_reason = "min_scale"
                break
            out = step(st.theta, st.value, st.grad, st.radius, st.opt_state, st.scale, w)
            ok = np.asarray(out.ok)
            new = LoopState(st.iteration + 1, out.theta, out.value, out.grad, out.radius,
                             out.opt_state, out.scale, st.rollouts + k * rollouts_per_grad,
                             time.perf_counter() - t_start, st.rec)
            record(st.rec, new, ok, np.asarray(st.scale), out.grad_norm)
            st = new  # one assignment: an interrupt sees either the old or the new state
            if checkpoint is not None and checkpoint_every and st.iteration % checkpoint_every == 0:
                save_state(checkpoint, st, fingerprint, mode, rollouts_per_grad, "running")
            if callback is not None:
                callback(st.iteration, {"objective": np.asarray(st.value),
                                        "theta": np.asarray(st.theta), "accepted": ok})
    except KeyboardInterrupt:
        _trim(st)
        if checkpoint is not None:
            save_state(checkpoint, st, fingerprint, mode, rollouts_per_grad, "interrupted")
        raise
    if checkpoint is not None:
        save_state(checkpoint, st, fingerprint, mode, rollouts_per_grad, stop_reason)
    recs = {key: np.stack(st.rec[key]) for key in REC_KEYS}
    return recs, mode, rollouts_per_grad, stop_reason


def batched_init(optimizer) -> Callable:
    """``optimizer.init`` of every member (the leading axis of theta) as one jitted program
    (op by op, each field of the state would be a program of its own), kept per optimiser
    for the process: the multi-start check of the starts and the run share it."""
    try:
        return _batched_init(optimizer)
    except TypeError:  # an optimiser that cannot be hashed: a program of its own
        return jax.jit(jax.vmap(optimizer.init))


@lru_cache(maxsize=16)
def _batched_init(optimizer) -> Callable:
    return jax.jit(jax.vmap(optimizer.init))


def _pick(ok, new, old):
    """Per member (leading axis): new where ok else old."""
    m = ok.reshape(ok.shape + (1,) * (jnp.ndim(new) - 1))
    return jnp.where(m, new, old)


def _trim(st: LoopState) -> None:
    """Drop records past st.iteration (an interrupt between record and state update)."""
    for key in REC_KEYS:
        del st.rec[key][st.iteration + 1:]


def history_of(param: Parameterization, recs: dict, mode, rpg, stop_reason,
               squeeze: bool) -> History:
    """The ``History`` of ``run_members``' records; ``squeeze`` drops the member axis (K = 1)."""
    theta = recs["theta"]
    gains = jax.vmap(jax.vmap(param.to_gains))(jnp.asarray(theta))
    gains = type(gains)(*(np.asarray(f) for f in gains))
    h = {k: recs[k] for k in REC_KEYS}
    if squeeze:
        h = {k: (v[:, 0] if v.ndim >= 2 else v) for k, v in h.items()}
        gains = type(gains)(*(f[:, 0] for f in gains))
    return History(h["objective"], gains, h["grad_norm"], h["theta"], h["accepted"],
                   h["step_scale"], h["radius"], h["rollouts"], h["wall_time_s"], mode,
                   float(rpg), stop_reason, param.names)


def fit(objective: Objective, init, optimizer=None, steps: int = 200, *,
        param: Parameterization | None = None, freeze=(), bounds: dict | None = None,
        mode: str = "auto", weights: Weights | None = None, limit: Any = "auto",
        on_unstable: str = "refuse", rollouts_per_grad: float | None = None,
        checkpoint=None, checkpoint_every: int = 10, resume: bool = False,
        callback: Callable | None = None, min_scale: float = MIN_SCALE,
        meta: dict | None = None, stage: Callable | None = None) -> History:
    """Tune gains by gradient descent on ``objective`` (module docstring for the loop).

    Parameters
    ----------
    objective : ``Objective`` (``make_objective``), ``CustomObjective`` or any object with
        ``__call__(gains, weights, remat)``, ``weights``, ``n_scenarios``, ``names``,
        ``n_steps``.
    init : start gains (LADRCGains or PIDGains, (2,) fields).
    optimizer : optax ``GradientTransformation``; default ``default_optimizer()``.
    steps : number of iterations (each one gradient evaluation).
    param : a ``Parameterization``; default ``parameterization(init, freeze, bounds)``.
    mode : "auto", "forward" or "reverse".
    weights : ``Weights`` overriding the objective's.
    limit : ``StabilityLimit``, "auto" (``parameterization.default_limit``: the objective's
        loop constraints if it has them, else ``stability_limit(objective)`` for LADRC on an
        ``Objective``; none for PID or a custom objective) or None.
    on_unstable : a start outside the stability region is "refuse"d (ValueError) or
        "project"ed back (``parameterization.project_stable``); "checked": ``init`` has
        already been through ``parameterization.check_start`` with this ``param`` and
        ``limit``, which then checks only the box (a start that is not feasible after all
        still fails: its objective or gradient is not finite).
    rollouts_per_grad : cost of a gradient in rollouts; ``gradient_cost`` when None.
    checkpoint : path of the checkpoint file (None: no checkpoints).
    checkpoint_every : save every this many iterations.
    resume : continue from ``checkpoint``.
    callback : ``callback(iteration, info)`` after each iteration (progress bars).
    min_scale : stop when the step scale falls below this.
    meta : JSON-able dict that must match on resume (e.g. the command-line settings).
    stage : ``stage(text)`` when compiling, timing and iterating begin (progress displays).

    Returns
    -------
    History
    """
    if not (isinstance(steps, (int, np.integer)) and steps >= 0):
        raise InputError(f"steps={steps!r} is out of range; allowed integers >= 0")
    if not (isinstance(checkpoint_every, (int, np.integer)) and checkpoint_every >= 0):
        raise InputError(f"checkpoint_every={checkpoint_every!r} is out of range; allowed"
                         " integers >= 0")
    optimizer = default_optimizer() if optimizer is None else optimizer
    param = parameterization(init, freeze, bounds) if param is None else param
    if isinstance(limit, str):
        if limit != "auto":
            raise InputError(f"limit={limit!r} is not allowed; give 'auto', None or a"
                             " StabilityLimit")
        limit = default_limit(objective, param.kind)
    init = check_start(param, limit, init, on_unstable)
    weights = objective.weights if weights is None else weights
    theta0 = param.from_gains(init)[None]
    wb = batch_tree(weights, 1, jnp.result_type(float))
    recs, mode, rpg, stop = run_members(
        objective, param, theta0, wb, optimizer, int(steps), mode=mode, limit=limit,
        rollouts_per_grad=rollouts_per_grad, checkpoint=checkpoint,
        checkpoint_every=int(checkpoint_every), resume=resume, callback=callback,
        min_scale=min_scale, meta=meta, stage=stage)
    return history_of(param, recs, mode, rpg, stop, squeeze=True)


def rollouts_to_reach(history: History, target: float):
    """Cumulative rollouts at the first iterate with objective <= target (None if never)."""
    hit = np.nonzero(np.asarray(history.objective) <= target)[0]
    return None if hit.size == 0 else float(np.asarray(history.rollouts)[hit[0]])
