"""Controllers as (init, step) pairs of pure functions, optax-style.

``init(gains, y0) -> (params, state)`` precomputes whatever is constant during a rollout;
``step(params, state, y, ref, actuator) -> (state, u, estimate)`` runs one control period:

- ``y`` (J,) measured joint angles at t_k (rad),
- ``ref`` = (q_r, qd_r, qdd_r), each (J,), the reference at t_k,
- ``actuator(u_cmd) -> (u_applied, saturated)`` the torque limiter of the scenario,
- ``u`` (J,) the applied torque held over [t_k, t_k + T) (N m),
- ``estimate`` (J, 3) the observer state the law used (zeros for PID).

A new controller is one new pair; ``make_controller`` picks one from the gains' type
(docs/engine.md shows a controller that replays logged torques).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol

import jax.numpy as jnp

from ladrc_jax.errors import InputTypeError
from ladrc_jax.observer import discrete_eso, eso_update
from ladrc_jax.params import LADRCGains, PIDGains

__all__ = ["ControllerLike", "Controller", "LADRCState", "PIDState", "ReplayTorques",
           "ladrc_law", "ladrc", "pid", "replay", "make_controller"]


class ControllerLike(Protocol):
    """What the loop engine needs of a controller (``Controller`` is the usual one).

    ``init(gains, y0) -> (params, state)``;
    ``step(params, state, y, ref, actuator) -> (state, u, estimate)`` (module docstring).
    """

    init: Callable[[Any, Any], tuple[Any, Any]]
    step: Callable[[Any, Any, Any, tuple, Callable], tuple[Any, Any, Any]]


class Controller(NamedTuple):
    """A controller as its (init, step) pair of pure functions (``ControllerLike``)."""

    init: Callable
    step: Callable


class LADRCState(NamedTuple):
    z: jnp.ndarray  # (J, 3) observer state: for "euler_delayed" the estimate for this step
    u: jnp.ndarray  # (J,) applied torque of the previous step (N m)


class PIDState(NamedTuple):
    integral: jnp.ndarray  # (J,) integral of the angle error (rad s)
    y_prev: jnp.ndarray  # (J,) previous measurement (rad)
    deriv: jnp.ndarray  # (J,) filtered derivative of the measurement (rad/s)


def ladrc_law(gains: LADRCGains, z, ref):
    """Control law (23): u = (qdd_r + wc^2 (q_r - z1) + 2 wc (qd_r - z2) - z3) / b0."""
    return _law(gains.wc, gains.b0, z, ref)


def _law(wc, b0, z, ref):
    q_r, qd_r, qdd_r = ref
    return (qdd_r + wc**2 * (q_r - z[..., 0]) + 2 * wc * (qd_r - z[..., 1]) - z[..., 2]) / b0


def ladrc(dt: float, eso: str = "zoh", adjoint: bool = False) -> Controller:
    """LADRC of eq. (22)-(23) with the observer discretised by ``eso`` (see ``observer``).

    ``adjoint=True``: the observer update and the law take their reverse-mode derivatives
    from hand-written adjoints (``ladrc_jax.ladrc_adjoint``; the same values and
    derivatives, for reverse mode only)."""
    if adjoint:
        from ladrc_jax import ladrc_adjoint  # (here: that module builds on this one)

        update, law = ladrc_adjoint.eso_update, ladrc_adjoint.ladrc_law
    else:
        update, law = eso_update, _law

    def init(gains: LADRCGains, y0):
        mats = discrete_eso(gains.wo, gains.b0, dt, eso, gains.alpha)
        z0 = jnp.stack([y0, jnp.zeros_like(y0), jnp.zeros_like(y0)], axis=-1)
        return (gains, mats), LADRCState(z0, jnp.zeros_like(y0))

    def step(params, state: LADRCState, y, ref, actuator):
        gains, mats = params
        if eso == "euler_delayed":
            z = state.z
            u, _ = actuator(law(gains.wc, gains.b0, z, ref))
            return LADRCState(update(mats, z, u, y), u), u, z
        z = update(mats, state.z, state.u, y)
        u, _ = actuator(law(gains.wc, gains.b0, z, ref))
        return LADRCState(z, u), u, z

    return Controller(init, step)


def pid(dt: float) -> Controller:
    """PID on the joint-angle error; derivative on measurement through a first-order filter
    (time constant ``tf``, backward Euler); integrator clamped while the actuator saturates
    and the error pushes further into saturation (conditional integration)."""

    def init(gains: PIDGains, y0):
        zero = jnp.zeros_like(y0)
        return gains, PIDState(zero, y0, zero)

    def step(gains: PIDGains, state: PIDState, y, ref, actuator):
        e = ref[0] - y
        a = dt / (gains.tf + dt)
        deriv = state.deriv + a * ((y - state.y_prev) / dt - state.deriv)
        trial = state.integral + e * dt
        u_cmd = gains.kp * e + gains.ki * trial - gains.kd * deriv
        u, saturated = actuator(u_cmd)
        clamp = saturated & (jnp.sign(e) == jnp.sign(u_cmd))
        integral = jnp.where(clamp, state.integral, trial)
        estimate = jnp.zeros(y.shape + (3,), y.dtype)
        return PIDState(integral, y, deriv), u, estimate

    return Controller(init, step)


class ReplayTorques(NamedTuple):
    """The "gains" of the replay controller: logged torques played open loop.

    Attributes
    ----------
    u : (n, J) commanded torque (N m); row k is the command at t_k, held over [t_k, t_k + T).
    """

    u: Any


def replay() -> Controller:
    """Open-loop controller that plays ``ReplayTorques.u`` row by row through the actuator.

    Its state is the step index; the measurement and the reference are ignored and the
    estimate is zero. The loop engine runs it like any controller (identification replays
    logged torques through it, ``ladrc_jax.identify``).
    """

    def init(gains: ReplayTorques, y0):
        return gains.u, jnp.zeros((), jnp.int32)

    def step(u_log, k, y, ref, actuator):
        u, _ = actuator(u_log[k])
        return k + 1, u, jnp.zeros(y.shape + (3,), y.dtype)

    return Controller(init, step)


def make_controller(gains, dt: float, eso: str = "zoh", adjoint: bool = False) -> Controller:
    """The controller matching the type of ``gains`` (LADRCGains, PIDGains or
    ReplayTorques); ``adjoint`` as for ``ladrc`` (the other two have none)."""
    if isinstance(gains, LADRCGains):
        return ladrc(dt, eso, adjoint)
    if isinstance(gains, PIDGains):
        return pid(dt)
    if isinstance(gains, ReplayTorques):
        return replay()
    raise InputTypeError(
        f"gains must be LADRCGains, PIDGains or ReplayTorques, got {type(gains).__name__}"
    )
