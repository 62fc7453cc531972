"""The closed-loop engine: one guarded ``lax.scan`` whose output is chosen by a reducer.

Every rollout in the package (``simulate``, ``rollout_loss``, the tuning objective, the sweep
statistics) is ``run_loop(arm, gains, reference, scenario, reducer, options=...)``: the same
sensor -> controller -> actuator -> dynamics -> integrator step (``closed_loop``), the same
divergence guard, and a ``Reducer`` that turns the per-step ``StepRecord`` into a result.

Timing convention (one control period T = dt, time-first arrays): at t_k = k T the sensor
reads y_k from q(t_k); the controller returns u_k; the plant is integrated over
[t_k, t_k + T) with u_k + d(t_k) held (zero-order hold). Record k holds the state at t_k and
the torque applied after it. The period T is the reference's sampling (``reference_dt``).

A run *diverges* when the state stops being finite or a joint error |q - q_r| exceeds
``LoopOptions.diverge_threshold`` (rad). From that step on the state is frozen (arrays stay
finite, no NaN enters a gradient), the record's torque, observer state and f_true are zero
and ``StepRecord.diverged`` is true.

A reducer is ``Reducer(init, update, finish)``, three pure functions of pytrees:
``init(carry0) -> acc``, ``update(acc, rec) -> (acc, out)`` (each step's ``out`` stacked
time-first; ``None`` stores nothing) and ``finish(acc, outs, carry) -> result``. A controller
is an ``(init, step)`` pair (``ladrc_jax.controllers``). docs/engine.md shows a new reducer
and a new controller (one that replays logged torques) in a few lines each.

One module past 400 lines: the options, the record, the reducer and the guarded scan are one
contract, and half of the module is their documentation.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from ladrc_jax import scenarios as sc
from ladrc_jax.controllers import make_controller
from ladrc_jax.dynamics import accelerations, arm_coefficients
from ladrc_jax.errors import InputError
from ladrc_jax.kinematics import forward_kinematics
from ladrc_jax.observer import ESO_METHODS
from ladrc_jax.params import ArmParams, LADRCGains, check_range, is_concrete
from ladrc_jax.reference import Reference
from ladrc_jax.rk4_adjoint import rk4_step

__all__ = [
    "INTEGRATORS",
    "PLANT_OF_INTEGRATOR",
    "LoopOptions",
    "PlantState",
    "StepInput",
    "StepRecord",
    "LoopCarry",
    "Reducer",
    "ReducerLike",
    "plant_arm",
    "integrate",
    "step_inputs",
    "reference_dt",
    "check_loop",
    "closed_loop",
    "run_loop",
]

INTEGRATORS = ("rk4", "euler", "semi_implicit")
# the plant discretisation of ``ladrc_jax.theory.linear_closed_loop`` each integrator is
PLANT_OF_INTEGRATOR = {"rk4": "exact", "euler": "euler", "semi_implicit": "semi_implicit"}


@dataclasses.dataclass(frozen=True)
class LoopOptions:
    """Static settings of the closed loop (hashable: a ``jit`` static argument).

    Validated once, on construction.

    Attributes
    ----------
    integrator : "rk4" (default), "euler" (explicit, the paper's ode1) or "semi_implicit".
    substeps : int in [1, 1000], plant integration steps per control period.
    eso : "zoh" (default), "euler" or "euler_delayed" (``ladrc_jax.observer``).
    diverge_threshold : joint error (rad) beyond which a run counts as diverged, (0, 1000].

    Examples
    --------
    >>> LoopOptions(integrator="euler").plant
    'euler'
    """

    integrator: str = "rk4"
    substeps: int = 1
    eso: str = "zoh"
    diverge_threshold: float = float(np.pi)

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise InputError(
                f"integrator={self.integrator!r} is not allowed; choose one of {INTEGRATORS}"
            )
        if self.eso not in ESO_METHODS:
            raise InputError(f"eso={self.eso!r} is not allowed; choose one of {ESO_METHODS}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 1000):
            raise InputError(
                f"substeps={self.substeps!r} is out of range; allowed integers [1, 1000]"
            )
        check_range("diverge_threshold", self.diverge_threshold, 0.0, 1e3)  # rad
        object.__setattr__(self, "diverge_threshold", float(self.diverge_threshold))

    @property
    def plant(self) -> str:
        """The plant discretisation of the theory's linear loop ("exact", "euler", ...)."""
        return PLANT_OF_INTEGRATOR[self.integrator]


class PlantState(NamedTuple):
    q: jax.Array  # (2,) rad
    qd: jax.Array  # (2,) rad/s


class StepInput(NamedTuple):
    """Per-step scan input: step index, time (s), reference (rad, rad/s, rad/s^2), noise (rad)
    and the Cartesian reference (m; None where no reducer needs it)."""

    k: jax.Array
    t: jax.Array
    q_r: jax.Array
    qd_r: jax.Array
    qdd_r: jax.Array
    noise: jax.Array
    x_r: Any = None


class StepRecord(NamedTuple):
    """What one control period hands to a reducer; every field at t_k.

    Attributes
    ----------
    k : () step index.  t : () time (s).
    q, qd : (2,) plant angles (rad) and velocities (rad/s).  y : (2,) measured angles (rad).
    u : (2,) applied torque (N m); zero once the run has diverged.  d : (2,) disturbance.
    eso : (2, 3) observer state the law used (zeros for PID; zero once diverged).
    f_true : (2,) exact total disturbance of eq. (18), qdd - b0 u (rad/s^2); zero once
        diverged.
    x, x_r : (2,) end-effector position and its reference (m).
    q_r, qd_r : (2,) joint reference (rad, rad/s).
    diverged : () bool, the run has diverged at or before this step.
    """

    k: jax.Array
    t: jax.Array
    q: jax.Array
    qd: jax.Array
    y: jax.Array
    u: jax.Array
    d: jax.Array
    eso: jax.Array
    f_true: jax.Array
    x: jax.Array
    x_r: Any
    q_r: jax.Array
    qd_r: jax.Array
    diverged: jax.Array


class LoopCarry(NamedTuple):
    """The engine's own scan carry: plant and controller state, the divergence flag and the
    first diverged step (-1 if none)."""

    plant: PlantState
    ctrl: Any
    diverged: jax.Array
    first: jax.Array


class ReducerLike(Protocol):
    """What ``run_loop`` needs of a reducer (``Reducer`` is the usual implementation)."""

    init: Callable[[LoopCarry], Any]
    update: Callable[[Any, StepRecord], tuple[Any, Any]]
    finish: Callable[[Any, Any, LoopCarry], Any]


class Reducer(NamedTuple):
    """A rollout's output as three pure functions (optax's ``(init, update)`` shape).

    Attributes
    ----------
    init : ``init(carry0: LoopCarry) -> acc``, the accumulator before the first step.
    update : ``update(acc, rec: StepRecord) -> (acc, out)``; the ``out`` of every step is
        stacked time-first (``None``: nothing stored).
    finish : ``finish(acc, outs, carry: LoopCarry) -> result`` after the last step.

    See Also
    --------
    run_loop : scans a reducer.
    ladrc_jax.rollout.trajectory_reducer, ladrc_jax.rollout.loss_reducer : two examples.
    """

    init: Callable
    update: Callable
    finish: Callable


def plant_arm(arm: ArmParams, s: sc.Scenario) -> ArmParams:
    """The arm the scenario's plant actually is (payload, mass and armature changes)."""
    return arm._replace(
        m1=arm.m1 * s.mass_scale[0],
        m2=arm.m2 * s.mass_scale[1],
        payload=arm.payload + s.payload,
        armature=jnp.asarray(arm.armature) * s.armature_scale,
    )


def integrate(accel, state: PlantState, dt: float, method: str, substeps: int) -> PlantState:
    """Advance (q, qd) by dt under ``accel(q, qd)`` with torque held constant."""
    h = dt / substeps

    def rk4(s, _):
        def f(q, qd):
            return qd, accel(q, qd)

        k1 = f(s.q, s.qd)
        k2 = f(s.q + h / 2 * k1[0], s.qd + h / 2 * k1[1])
        k3 = f(s.q + h / 2 * k2[0], s.qd + h / 2 * k2[1])
        k4 = f(s.q + h * k3[0], s.qd + h * k3[1])
        q = s.q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qd = s.qd + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return PlantState(q, qd), None

    def euler(s, _):
        return PlantState(s.q + h * s.qd, s.qd + h * accel(s.q, s.qd)), None

    def semi_implicit(s, _):
        qd = s.qd + h * accel(s.q, s.qd)
        return PlantState(s.q + h * qd, qd), None

    body = {"rk4": rk4, "euler": euler, "semi_implicit": semi_implicit}[method]
    if substeps == 1:
        return body(state, None)[0]
    return jax.lax.scan(body, state, None, length=substeps)[0]


def step_inputs(ref: Reference, s: sc.Scenario) -> StepInput:
    """The time-first scan inputs of a rollout, measurement noise drawn from the scenario key.

    The Gaussian draw is skipped (it costs as much as a short rollout) when ``noise_std`` is
    zero; the noise is then exactly zero either way.
    """
    n = ref.t.shape[0]

    def draw(std):
        return std * jax.random.normal(s.noise_key, (n, 2), ref.q.dtype)

    std = jnp.asarray(s.noise_std, ref.q.dtype)
    noise = jax.lax.cond(jnp.any(std != 0), draw, lambda std: jnp.zeros((n, 2), std.dtype), std)
    return StepInput(jnp.arange(n), ref.t, ref.q, ref.qd, ref.qdd, noise, ref.x)


def reference_dt(ref: Reference, dt: float | None = None) -> float:
    """The control period (s) a reference is sampled at, as a Python float.

    The spacing ``t[1] - t[0]`` is read at the reference's precision and given as the
    shortest decimal that rounds to it (a float32 reference built with ``dt=1e-3`` gives
    0.001, not 0.0010000000475). ``dt``, when given, must agree with it (relative 1e-6); it
    is the only source when the reference is traced (inside ``jit`` or ``vmap``).

    Examples
    --------
    >>> import ladrc_jax as lj
    >>> reference_dt(lj.octagon_reference(dt=2e-3))
    0.002
    """
    if dt is not None:
        check_range("dt", dt, 0.0, 0.05)
    t = ref.t
    if not is_concrete(t) or np.shape(t)[-1] < 2:
        if dt is None:
            raise InputError(
                "dt=None is not allowed when the reference is traced or has one sample; give dt (s)"
            )
        return float(dt)
    t = np.asarray(t).reshape(-1, np.shape(t)[-1])[0]
    ref_dt = float(np.format_float_positional(t[1] - t[0], unique=True))
    check_range("reference dt", ref_dt, 0.0, 0.05)
    if dt is not None and not np.isclose(ref_dt, dt, rtol=1e-6):
        raise InputError(f"dt={dt} is not allowed; the reference is sampled every {ref_dt}")
    return ref_dt if dt is None else float(dt)


def check_loop(options: LoopOptions, gains) -> None:
    """Raise ``ValueError`` if ``gains`` cannot run under ``options`` (concrete gains only):
    the exact ZOH observer is derived for alpha = (3, 3, 1)."""
    if isinstance(gains, LADRCGains) and options.eso == "zoh" and is_concrete(gains.alpha):
        if not np.allclose(np.asarray(gains.alpha, float), (3.0, 3.0, 1.0)):
            raise InputError(
                f"LADRCGains.alpha={np.asarray(gains.alpha).tolist()} is not allowed"
                " with eso='zoh'; allowed (3, 3, 1) (use eso='euler')"
            )


def closed_loop(arm, gains, s: sc.Scenario, *, dt: float, options: LoopOptions = LoopOptions(),
                adjoint: bool = False):
    """The closed loop as a pair (init, step) of pure functions.

    ``init(q0, noise0, qd0=None) -> (params, plant, ctrl)`` starts the plant at ``q0`` with
    velocity ``qd0`` (at rest when None; ``params``: the controller's precomputed constants);
    ``step(params, plant, ctrl, inp: StepInput) -> (plant, ctrl, record: StepRecord)`` runs
    one period (sensor -> controller -> actuator -> dynamics -> integrator); the record's
    ``x`` is None and ``diverged`` False (the guard of ``run_loop`` fills them in).
    ``jax.jacobian`` of ``step`` with respect to (plant, ctrl) is the local linearisation of
    the discrete loop.

    ``adjoint=True`` takes the reverse-mode derivatives of the RK4 plant step (one substep)
    and of the LADRC observer update and control law from their hand-written adjoints
    (``ladrc_jax.rk4_adjoint``, ``ladrc_jax.ladrc_adjoint``): the same values and
    derivatives, computed with less work; forward mode (``jax.jvp``, ``jacfwd``) is then
    refused, so it is for reverse mode only (``run_loop(remat=True)``).
    """
    controller = make_controller(gains, dt, options.eso, adjoint)
    coef = arm_coefficients(plant_arm(arm, s))  # constants of the plant, computed once
    sense, act = sc.sensor(s), sc.actuator(s)
    friction, fparams = sc.friction_parts(s, arm)
    fric = partial(friction, fparams)
    b0 = gains.b0 if isinstance(gains, LADRCGains) else jnp.zeros(2, jnp.result_type(float))

    def init(q0, noise0, qd0=None):
        params, ctrl0 = controller.init(gains, sense(q0, noise0))
        return params, PlantState(q0, jnp.zeros_like(q0) if qd0 is None else qd0), ctrl0

    def step(params, plant, ctrl, inp: StepInput):
        y = sense(plant.q, inp.noise)
        ctrl_new, u, z = controller.step(params, ctrl, y, (inp.q_r, inp.qd_r, inp.qdd_r), act)
        d = sc.disturbance(s, inp.t)
        tau = u + d

        def accel(q, qd):
            return accelerations(coef, q, qd, tau - fric(qd))

        qdd = accel(plant.q, plant.qd)
        if adjoint and options.integrator == "rk4" and options.substeps == 1:
            plant_new = PlantState(*rk4_step(friction, coef, fparams, plant.q, plant.qd, tau, dt))
        else:
            plant_new = integrate(accel, plant, dt, options.integrator, options.substeps)
        rec = StepRecord(
            inp.k,
            inp.t,
            plant.q,
            plant.qd,
            y,
            u,
            d,
            z,
            qdd - b0 * u,
            None,
            inp.x_r,
            inp.q_r,
            inp.qd_r,
            jnp.array(False),
        )
        return plant_new, ctrl_new, rec

    return init, step


def _all_finite(tree) -> jax.Array:
    return jnp.all(
        jnp.stack(
            [
                jnp.all(jnp.isfinite(x))
                for x in jax.tree_util.tree_leaves(tree)
                if jnp.issubdtype(x.dtype, jnp.floating)
            ]
        )
    )


def _guarded(arm, loop_step, params, update, diverge_threshold: float):
    """Scan body over (LoopCarry, acc): one ``closed_loop`` step that freezes the state once
    the run diverges, then the reducer's ``update``."""

    def body(carry, inp: StepInput):
        loop, acc = carry
        plant_new, ctrl_new, rec = loop_step(params, loop.plant, loop.ctrl, inp)
        ok = _all_finite((plant_new, ctrl_new)) & jnp.all(
            jnp.abs(plant_new.q - inp.q_r) < diverge_threshold
        )
        # named, so that reverse mode keeps it (``_SAVED``) instead of recomputing the plant
        # step's new state only to test it again
        now = checkpoint_name(loop.diverged | ~ok, "diverged")
        keep = partial(jnp.where, now)
        plant_next = jax.tree_util.tree_map(keep, loop.plant, plant_new)
        ctrl_next = jax.tree_util.tree_map(keep, loop.ctrl, ctrl_new)
        first = jnp.where(~loop.diverged & now, inp.k, loop.first)
        zero = partial(jnp.where, now, 0.0)  # what the diverged step computed may be inf
        rec = rec._replace(u=zero(rec.u), eso=zero(rec.eso), f_true=zero(rec.f_true),
                           x=forward_kinematics(arm, rec.q), diverged=now)
        acc, out = update(acc, rec)
        return (LoopCarry(plant_next, ctrl_next, now, first), acc), out

    return body


def _length(xs) -> int:
    return jax.tree_util.tree_leaves(xs)[0].shape[0]


PARAM_BLOCK = 8  # steps per block of ``_params_by_block``
# what a checkpointed step keeps for the backward pass besides its inputs: the divergence
# flag (one bool per lane and step), without which the backward pass computes the plant's new
# state (four RK4 stages) again just to test it
_SAVED = jax.checkpoint_policies.save_only_these_names("diverged")


def _params_by_block(body_of, carry, xs, params, block: int = PARAM_BLOCK):
    """``lax.scan`` of the ``jax.checkpoint`` ed body ``body_of(params)`` over ``xs``, with
    the loop parameters passed in once per block of ``block`` steps (``_tile``).

    Reverse mode then adds a block's parameter cotangents in one running sum of ``block``
    terms and sums the blocks' totals pairwise, instead of one running float32 sum over all
    the steps (which loses digits) or a cotangent stored per step (which costs memory
    traffic). The steps are padded to whole blocks with copies of the last input; a padded
    step leaves the carry as it was and its outputs are dropped. Returns (carry, outs)."""
    n = _length(xs)
    m = -(-n // block)
    pad = m * block - n
    step = jax.checkpoint(lambda p, c, x: body_of(p)(c, x), policy=_SAVED)
    if pad:
        xs = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, _repeat_last(a, pad)]), xs)
        xs, step = (xs, jnp.arange(m * block) < n), _skip_padded(step)

    def run(c, inp):
        x, p = inp
        return jax.lax.scan(partial(step, p), c, x)

    blocks = jax.tree_util.tree_map(lambda a: a.reshape((m, block) + a.shape[1:]), xs)
    carry, outs = jax.lax.scan(run, carry, (blocks, _tile(params, m)))
    return carry, jax.tree_util.tree_map(lambda a: a.reshape((m * block,) + a.shape[2:])[:n], outs)


def _repeat_last(a, k: int):
    return jnp.broadcast_to(a[-1:], (k,) + a.shape[1:])


def _skip_padded(step):
    """``step(p, c, x)`` over inputs (x, valid): a step that is not valid keeps ``c``."""
    def masked(p, c, inp):
        x, valid = inp
        new, out = step(p, c, x)
        return jax.tree_util.tree_map(partial(jnp.where, valid), new, c), out
    return masked


def _tile(tree, n: int):
    """``tree``'s leaves repeated along a new leading axis of length ``n``; the cotangent of
    the copies is summed pairwise (error growing with log2 n, not n)."""
    return jax.tree_util.tree_map(lambda a: _tile_leaf(a, n), tree)


@partial(jax.custom_vjp, nondiff_argnums=(1,))
def _tile_leaf(a, n: int):
    return jnp.broadcast_to(a, (n, *jnp.shape(a)))


def _tile_fwd(a, n):
    return _tile_leaf(a, n), None


def _tile_bwd(n, _, ct):
    return (_pairwise_sum(ct),)


def _pairwise_sum(x):
    """Sum over the leading axis as a binary tree of halves."""
    while x.shape[0] > 1:
        if x.shape[0] % 2:
            x = jnp.concatenate([x, jnp.zeros_like(x[:1])])
        x = x[0::2] + x[1::2]
    return x[0]


_tile_leaf.defvjp(_tile_fwd, _tile_bwd)


def _segmented_scan(body, carry, xs, segment: int):
    """Final carry of ``lax.scan(body, carry, xs)`` run as ``jax.checkpoint`` ed segments of
    ``segment`` steps (an outer scan over segments, then the remainder): reverse mode stores
    the carry once per segment and recomputes the segment's steps during the backward pass,
    so its memory grows with n / segment + segment instead of n. Per-step outputs are not
    kept."""
    n = _length(xs)
    m = n // segment

    step = jax.checkpoint(lambda c, x: (body(c, x)[0], None), prevent_cse=False, policy=_SAVED)

    def run(c, x):
        return jax.lax.scan(step, c, x)[0], None

    head = jax.tree_util.tree_map(
        lambda a: a[: m * segment].reshape((m, segment) + a.shape[1:]), xs
    )
    tail = jax.tree_util.tree_map(lambda a: a[m * segment :], xs)
    carry, _ = jax.lax.scan(jax.checkpoint(run, prevent_cse=False), carry, head)
    return run(carry, tail)[0]


def run_loop(
    arm,
    gains,
    reference: Reference,
    scenario: sc.Scenario,
    reducer: ReducerLike,
    *,
    dt: float | None = None,
    options: LoopOptions = LoopOptions(),
    remat: bool = False,
    segment: int | None = None,
    start: PlantState | None = None,
    adjoint: bool | None = None,
):
    """Roll the guarded closed loop over the whole reference and reduce it.

    Pure and traceable: call it inside ``jit`` (``dt`` and ``options`` static), ``vmap`` or
    ``grad``; ``simulate`` and ``rollout_loss`` are jitted public wrappers that validate
    first.

    Parameters
    ----------
    arm : ArmParams
        Nominal arm; the plant is this arm modified by the scenario (``plant_arm``).
    gains : LADRCGains or PIDGains
        Selects the controller.
    reference : Reference
        Planned trajectory; its sampling is the control period.
    scenario : Scenario
    reducer : Reducer
        What the rollout returns (module docstring).
    dt : float, optional
        Control period (s); default ``reference_dt(reference)`` (needs a concrete reference).
    options : LoopOptions
    remat : bool
        ``jax.checkpoint`` every step (reverse mode recomputes the step instead of storing
        its intermediates). Without ``segment``, the loop parameters are also passed in once
        per block of ``PARAM_BLOCK`` steps (``_params_by_block``), so their cotangent is
        summed in a running sum within a block and pairwise over the blocks rather than in
        one running sum over the run: in float32 the tuning objective's reverse-mode
        gradient then errs by 2.2 % of its norm at the tuner's feasible start instead of
        27 % (forward mode: 1.6 %; ``benchmarks/bench_gradient_accuracy.py``), for 39 more
        numbers stored per block (LADRC). The RK4 plant step, the observer and the law then
        take their reverse-mode derivatives from hand-written adjoints unless
        ``adjoint=False``. A checkpointed step (here and with ``segment``) keeps its
        divergence flag for the backward pass (one bool per step), which then need not
        integrate the plant again to test it.
    segment : int, optional
        Run as checkpointed segments of this many steps (``_segmented_scan``); the reducer's
        per-step outputs are then dropped.
    start : PlantState, optional
        Initial plant state (q (2,) rad, qd (2,) rad/s); default at rest on the reference,
        ``PlantState(reference.q[0], 0)``. The controller is initialised from the sensor's
        reading of ``start.q``.
    adjoint : bool, optional
        The reverse-mode derivatives of the RK4 plant step and of the LADRC observer and
        law from their hand-written adjoints (``closed_loop(adjoint=True)``; default:
        ``remat``). The values and derivatives are
        the same, with less work (``benchmarks/bench_throughput.py`` measures both). Like
        ``remat=True`` itself (the parameters' pairwise sum has a custom VJP), it is for
        reverse mode only: ``jax.jvp`` / ``jacfwd`` raise JAX's TypeError.

    Returns
    -------
    ``reducer.finish(acc, outs, final LoopCarry)``.

    See Also
    --------
    ladrc_jax.simulate, ladrc_jax.rollout_loss

    Examples
    --------
    >>> import jax.numpy as jnp, ladrc_jax as lj
    >>> arm, (gains, _) = lj.ArmParams(), lj.paper_gains()
    >>> ref = lj.octagon_reference(arm, plan=lj.OctagonPlan(approach_time=0.2, segment_time=0.1,
    ...                                                     hold_time=0.0))
    >>> steps = lj.Reducer(lambda c: 0, lambda acc, rec: (acc + 1, None),
    ...                    lambda acc, outs, c: acc)
    >>> int(lj.run_loop(arm, gains, ref, lj.scenario("nominal"), steps)) == ref.t.shape[0]
    True
    """
    dt = reference_dt(reference) if dt is None else float(dt)
    adjoint = remat if adjoint is None else bool(adjoint)
    init, loop_step = closed_loop(arm, gains, scenario, dt=dt, options=options, adjoint=adjoint)
    xs = step_inputs(reference, scenario)
    if start is None:
        params, plant0, ctrl0 = init(reference.q[0], xs.noise[0])
    else:
        params, plant0, ctrl0 = init(start.q, xs.noise[0], start.qd)
    carry0 = LoopCarry(plant0, ctrl0, jnp.array(False), jnp.array(-1))
    start = (carry0, reducer.init(carry0))

    def body_of(p):
        return _guarded(arm, loop_step, p, reducer.update, options.diverge_threshold)

    if remat and segment is None:  # the parameters come once per block of steps
        (carry, acc), outs = _params_by_block(body_of, start, xs, params)
        return reducer.finish(acc, outs, carry)
    body = body_of(params)  # with ``segment``, _segmented_scan checkpoints every step
    if segment is None:
        (carry, acc), outs = jax.lax.scan(body, start, xs)
    else:
        (carry, acc), outs = _segmented_scan(body, start, xs, segment), None
    return reducer.finish(acc, outs, carry)
