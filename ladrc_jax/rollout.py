"""Closed-loop rollout: sensor -> controller -> actuator -> dynamics -> integrator, by lax.scan.

Timing convention (one control period T = dt, time-first arrays):
at t_k = k T the sensor reads y_k from q(t_k); the controller returns u_k; the plant is
integrated over [t_k, t_k + T) with u_k + d(t_k) held (zero-order hold). Recorded sample k
holds the state at t_k and the torque applied after it.

A run *diverges* when the state stops being finite or a joint error |q - q_r| exceeds
``diverge_threshold`` (rad). From then on the state is frozen, so arrays stay finite, and
``diverged`` / ``diverged_step`` report it; metrics of such a run are ``inf``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax import scenarios as sc
from ladrc_jax.controllers import make_controller
from ladrc_jax.dynamics import accelerations, arm_coefficients
from ladrc_jax.kinematics import forward_kinematics
from ladrc_jax.observer import ESO_METHODS
from ladrc_jax.params import (
    ArmParams,
    LADRCGains,
    as_arrays,
    check_arm,
    check_gains,
    check_range,
    is_concrete,
)
from ladrc_jax.planner import Reference

INTEGRATORS = ("rk4", "euler", "semi_implicit")

class PlantState(NamedTuple):
    q: jax.Array  # (2,) rad
    qd: jax.Array  # (2,) rad/s


class Trajectory(NamedTuple):
    """Result of ``simulate``; arrays time-first, n = number of reference samples.

    Attributes
    ----------
    t : (n,) s.  q, qd : (n, 2) plant angles (rad) and velocities (rad/s) at t_k.
    y : (n, 2) measured angles (rad).  u : (n, 2) applied torque (N m).  d : (n, 2) disturbance.
    x, x_ref : (n, 2) end-effector position and its reference (m).  q_ref : (n, 2) rad.
    eso : (n, 2, 3) observer state the law used (z1 rad, z2 rad/s, z3 rad/s^2); zeros for PID.
    f_true : (n, 2) exact total disturbance of eq. (18), qdd(t_k) - b0 u_k (rad/s^2);
        for PID (no b0) it is qdd.
    diverged : () bool.  diverged_step : () int, first diverged step or -1.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    y: jax.Array
    u: jax.Array
    d: jax.Array
    x: jax.Array
    x_ref: jax.Array
    q_ref: jax.Array
    eso: jax.Array
    f_true: jax.Array
    diverged: jax.Array
    diverged_step: jax.Array


def plant_arm(arm: ArmParams, s: sc.Scenario) -> ArmParams:
    """The arm the scenario's plant actually is (payload, mass and armature changes)."""
    return arm._replace(m1=arm.m1 * s.mass_scale[0], m2=arm.m2 * s.mass_scale[1],
                        payload=arm.payload + s.payload,
                        armature=jnp.asarray(arm.armature) * s.armature_scale)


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


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
                              if jnp.issubdtype(x.dtype, jnp.floating)]))


class StepInput(NamedTuple):
    """Per-step scan input: step index, time (s), reference (rad, rad/s, rad/s^2), noise (rad)."""

    k: jax.Array
    t: jax.Array
    q_r: jax.Array
    qd_r: jax.Array
    qdd_r: jax.Array
    noise: jax.Array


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
    return StepInput(jnp.arange(n), ref.t, ref.q, ref.qd, ref.qdd, noise)


def closed_loop(arm, gains, s: sc.Scenario, *, dt, integrator="rk4", substeps=1, eso="zoh"):
    """The closed loop as a pair (init, step) of pure functions.

    ``init(q0, noise0) -> (params, plant, ctrl)`` starts the plant at rest at ``q0``
    (``params``: the controller's precomputed constants);
    ``step(params, plant, ctrl, inp: StepInput) -> (plant, ctrl, record)`` runs one period
    (sensor -> controller -> actuator -> dynamics -> integrator), where ``record`` is
    (q, qd, y, u, d, eso, f_true) at t_k. ``jax.jacobian`` of ``step`` with respect to
    (plant, ctrl) is the local linearisation of the discrete loop.
    """
    controller = make_controller(gains, dt, eso)
    coef = arm_coefficients(plant_arm(arm, s))  # constants of the plant, computed once
    sense, act, fric = sc.sensor(s), sc.actuator(s), sc.friction_model(s, arm)
    b0 = gains.b0 if isinstance(gains, LADRCGains) else jnp.zeros(2, jnp.result_type(float))

    def init(q0, noise0):
        params, ctrl0 = controller.init(gains, sense(q0, noise0))
        return params, PlantState(q0, jnp.zeros_like(q0)), ctrl0

    def step(params, plant, ctrl, inp: StepInput):
        y = sense(plant.q, inp.noise)
        ctrl_new, u, z = controller.step(params, ctrl, y, (inp.q_r, inp.qd_r, inp.qdd_r), act)
        d = sc.disturbance(s, inp.t)
        tau = u + d

        def accel(q, qd):
            return accelerations(coef, q, qd, tau - fric(qd))

        qdd = accel(plant.q, plant.qd)
        plant_new = integrate(accel, plant, dt, integrator, substeps)
        return plant_new, ctrl_new, (plant.q, plant.qd, y, u, d, z, qdd - b0 * u)

    return init, step


def _guarded(loop_step, params, diverge_threshold):
    """Scan body: one ``closed_loop`` step that freezes the state once the run diverges.

    Carry (plant, ctrl, diverged, first diverged step); output (record, diverged now).
    """

    def body(carry, inp: StepInput):
        plant, ctrl, diverged, first = carry
        plant_new, ctrl_new, rec = loop_step(params, plant, ctrl, inp)
        ok = _all_finite((plant_new, ctrl_new)) & jnp.all(
            jnp.abs(plant_new.q - inp.q_r) < diverge_threshold)
        now = diverged | ~ok
        keep = partial(jnp.where, now)
        plant_next = jax.tree_util.tree_map(keep, plant, plant_new)
        ctrl_next = jax.tree_util.tree_map(keep, ctrl, ctrl_new)
        first = jnp.where(~diverged & now, inp.k, first)
        return (plant_next, ctrl_next, now, first), (rec, now)

    return body


def guarded_loop(arm, gains, ref: Reference, s: sc.Scenario, *, dt, integrator, substeps,
                  eso, diverge_threshold):
    """(scan body, scan inputs, initial carry) of one rollout that freezes once it diverges.

    The body maps carry (plant, ctrl, diverged, first diverged step) and a ``StepInput`` to
    the next carry and (``closed_loop`` record, diverged now); ``simulate``, ``rollout_loss``
    and ``tuning.sweep`` scan it with their own outputs."""
    init, loop_step = closed_loop(arm, gains, s, dt=dt, integrator=integrator,
                                  substeps=substeps, eso=eso)
    xs = step_inputs(ref, s)
    params, plant0, ctrl0 = init(ref.q[0], xs.noise[0])
    carry0 = (plant0, ctrl0, jnp.array(False), jnp.array(-1))
    return _guarded(loop_step, params, diverge_threshold), xs, carry0


@partial(jax.jit, static_argnames=("dt", "integrator", "substeps", "eso", "diverge_threshold"))
def _rollout(arm, gains, ref: Reference, s: sc.Scenario, *, dt, integrator, substeps, eso,
             diverge_threshold):
    guarded, xs, carry0 = guarded_loop(arm, gains, ref, s, dt=dt, integrator=integrator,
                                        substeps=substeps, eso=eso,
                                        diverge_threshold=diverge_threshold)

    def step(carry, inp):
        carry, ((q, qd, y, u, d, z, f_true), now) = guarded(carry, inp)
        return carry, (q, qd, y, jnp.where(now, 0.0, u), d, forward_kinematics(arm, q), z, f_true)

    (_, _, diverged, first), outs = jax.lax.scan(step, carry0, xs)
    q, qd, y, u, d, x, z, f_true = outs
    return Trajectory(ref.t, q, qd, y, u, d, x, ref.x, ref.q, z, f_true, diverged, first)


def _check_static(dt, integrator, eso, substeps, gains, ref):
    check_range("dt", dt, 0.0, 0.05)
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} is not allowed; choose one of {INTEGRATORS}")
    if eso not in ESO_METHODS:
        raise ValueError(f"eso={eso!r} is not allowed; choose one of {ESO_METHODS}")
    if not (isinstance(substeps, int) and 1 <= substeps <= 1000):
        raise ValueError(f"substeps={substeps!r} is out of range; allowed integers [1, 1000]")
    if isinstance(gains, LADRCGains) and eso == "zoh" and is_concrete(gains.alpha):
        if not np.allclose(np.asarray(gains.alpha, float), (3.0, 3.0, 1.0)):
            raise ValueError(f"LADRCGains.alpha={np.asarray(gains.alpha).tolist()} is not allowed"
                             " with eso='zoh'; allowed (3, 3, 1) (use eso='euler')")
    if is_concrete(ref.t) and np.shape(ref.t)[-1] > 1:
        ref_dt = float(np.asarray(ref.t).reshape(-1, np.shape(ref.t)[-1])[0, 1]
                       - np.asarray(ref.t).reshape(-1, np.shape(ref.t)[-1])[0, 0])
        if not np.isclose(ref_dt, dt, rtol=1e-6):
            raise ValueError(f"dt={dt} is not allowed; the reference is sampled every {ref_dt}")


def simulate(arm: ArmParams, gains, reference: Reference, scenario: sc.Scenario | None = None, *,
             dt: float = 1e-3, integrator: str = "rk4", substeps: int = 1, eso: str = "zoh",
             diverge_threshold: float = float(np.pi)) -> Trajectory:
    """Roll the closed loop out over the whole reference (one jitted ``lax.scan``).

    Pure in its array arguments: ``jit``, ``vmap`` and ``grad`` go through ``arm``, ``gains``,
    ``reference`` and ``scenario``. Changing only their values never recompiles.

    Parameters
    ----------
    arm : ArmParams
        Nominal arm; the plant is this arm modified by the scenario (``plant_arm``).
    gains : LADRCGains or PIDGains
        Selects the controller. Fields (2,) per joint.
    reference : Reference
        Planned trajectory sampled every ``dt`` (``octagon_reference``).
    scenario : Scenario, optional
        Defaults to ``scenario("nominal")``.
    dt : float
        Control period T (s); must match the reference's sampling.
    integrator : "rk4" (default), "euler" (explicit, the paper's ode1) or "semi_implicit".
    substeps : int
        Plant integration steps per control period.
    eso : "zoh" (default), "euler" or "euler_delayed" (see ``ladrc_jax.observer``).
    diverge_threshold : float
        Joint error (rad) beyond which the run counts as diverged.

    Returns
    -------
    Trajectory
    """
    scenario = sc.scenario("nominal") if scenario is None else scenario
    check_arm(arm)
    check_gains(gains)
    sc.check_scenario(scenario)
    _check_static(dt, integrator, eso, substeps, gains, reference)
    return _rollout(as_arrays(arm), as_arrays(gains), reference, scenario, dt=float(dt),
                    integrator=integrator, substeps=substeps, eso=eso,
                    diverge_threshold=float(diverge_threshold))


def _segmented_scan(body, carry, xs, zero, segment: int, remat: bool):
    """Final carry of ``lax.scan(body, (carry, zero), xs)`` whose carry is (state, sum).

    The steps run as an outer scan over segments of ``segment`` steps plus a scan over the
    remainder; each segment sums from zero (partial sums keep float32 round-off near
    sqrt(n) eps). With ``remat`` the segment is ``jax.checkpoint`` ed: reverse mode stores
    the carry once per segment and recomputes the segment's steps during the backward pass,
    so its memory grows with n / segment + segment instead of n.
    """
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    m = n // segment

    def run(c, x):
        state, total = c
        (state, part), _ = jax.lax.scan(body, (state, zero), x)
        return (state, total + part), None

    if remat:
        body = jax.checkpoint(body, prevent_cse=False)
    seg = jax.checkpoint(run, prevent_cse=False) if remat else run
    head = jax.tree_util.tree_map(lambda a: a[:m * segment].reshape((m, segment) + a.shape[1:]),
                                  xs)
    tail = jax.tree_util.tree_map(lambda a: a[m * segment:], xs)
    carry, _ = jax.lax.scan(seg, (carry, zero), head)
    carry, _ = run(carry, tail)
    return carry


@partial(jax.jit, static_argnames=("dt", "integrator", "substeps", "eso", "diverge_threshold",
                                   "checkpoint", "segment"))
def _loss_rollout(arm, gains, ref: Reference, s: sc.Scenario, *, dt, integrator, substeps, eso,
                  diverge_threshold, checkpoint, segment):
    guarded, xs, carry0 = guarded_loop(arm, gains, ref, s, dt=dt, integrator=integrator,
                                        substeps=substeps, eso=eso,
                                        diverge_threshold=diverge_threshold)

    def step(carry, inp):
        state, total = carry
        k_inp, x_ref = inp
        state, ((q, *_), _) = guarded(state, k_inp)
        e = forward_kinematics(arm, q) - x_ref
        return (state, total + jnp.sum(e**2)), None

    n = ref.t.shape[0]
    segment = segment or max(1, int(np.ceil(np.sqrt(n))))
    zero = jnp.zeros((), ref.x.dtype)
    (_, _, diverged, _), total = _segmented_scan(step, carry0, (xs, ref.x), zero, segment,
                                                 checkpoint)
    return jnp.where(diverged, jnp.inf, total / n)


def rollout_loss(arm: ArmParams, gains, reference: Reference,
                 scenario: sc.Scenario | None = None, *, dt: float = 1e-3,
                 integrator: str = "rk4", substeps: int = 1, eso: str = "zoh",
                 diverge_threshold: float = float(np.pi), checkpoint: bool = True,
                 segment: int | None = None) -> jax.Array:
    """``tracking_loss(simulate(...))`` without storing the trajectory (for gradients).

    The squared Cartesian error accumulates in the scan carry, so memory does not grow with
    the trajectory's outputs, and with ``checkpoint`` (default) reverse mode keeps one carry
    per segment of ``segment`` steps (default ceil(sqrt(n))) and recomputes inside it: a
    ``jax.grad`` of 100k steps for 1024 gain sets fits in tens of MB. The value equals
    ``tracking_loss(simulate(...))`` up to summation round-off (about 1e-6 relative in
    float32); ``inf`` with zero gradient when the run diverges.

    Parameters
    ----------
    arm, gains, reference, scenario, dt, integrator, substeps, eso, diverge_threshold
        As in ``simulate``.
    checkpoint : bool
        Recompute each segment in the backward pass instead of storing every step.
    segment : int, optional
        Steps per checkpointed segment.

    Returns
    -------
    () mean squared Cartesian tracking error (m^2).
    """
    scenario = sc.scenario("nominal") if scenario is None else scenario
    check_arm(arm)
    check_gains(gains)
    sc.check_scenario(scenario)
    _check_static(dt, integrator, eso, substeps, gains, reference)
    if segment is not None and not (isinstance(segment, int) and segment >= 1):
        raise ValueError(f"segment={segment!r} is out of range; allowed integers >= 1")
    return _loss_rollout(as_arrays(arm), as_arrays(gains), reference, scenario, dt=float(dt),
                         integrator=integrator, substeps=substeps, eso=eso,
                         diverge_threshold=float(diverge_threshold), checkpoint=bool(checkpoint),
                         segment=segment)
