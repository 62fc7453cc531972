"""The discrete loop of one joint as state spaces and transfer functions in w = z - 1.

State spaces (``SISO``) of the sampled plant y'' = b u (``plant_ss``: zero-order hold
"exact", or the "euler" / "semi_implicit" discretisations the rollout's integrators
give), of the LADRC (``ladrc_ss``, each observer of ``ladrc_jax.observer``) and of the PID
(``pid_ss``) from the measured angle y to the torque u, and their closed loop
(``closed_loop_ss``); the loop as polynomials in the delta operator w = z - 1 (``Loop``,
``make_loop`` / ``joint_loop``), which keep their digits where fast sampling clusters the poles
at z = 1, and its frequency response (``frequency_response``: L, S, T, C, P and the noise to
torque map N). ``ladrc_jax.margins`` derives the stability margins from them; the equations of
each state space are written in its docstring.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ladrc_jax.errors import InputError, InputTypeError
from ladrc_jax.linear_loop import PLANTS
from ladrc_jax.observer import ESO_METHODS, discrete_eso
from ladrc_jax.params import LADRCGains, PIDGains

__all__ = [
    "SISO",
    "Loop",
    "plant_ss",
    "ladrc_ss",
    "pid_ss",
    "controller_ss",
    "closed_loop_ss",
    "charpoly",
    "tf_delta",
    "make_loop",
    "joint_loop",
    "polyval",
    "delta_point",
    "frequency_response",
    "loop_value",
]


class SISO(NamedTuple):
    """Discrete single-input single-output state space x+ = A x + B u, y = C x + D u.

    Attributes
    ----------
    A : (n, n).  B : (n,).  C : (n,).  D : ().
    """

    A: Any
    B: Any
    C: Any
    D: Any


class Loop(NamedTuple):
    """One joint's loop as transfer-function polynomials in w = z - 1 (highest power first).

    Attributes
    ----------
    num_c, den_c : (4,) controller C(z) from y to u.
    num_p, den_p : (3,) plant P(z) from u to y.
    dt : () sample period (s).
    """

    num_c: Any
    den_c: Any
    num_p: Any
    den_p: Any
    dt: Any



# ------------------------------------------------------------------------------------------
# state spaces


def _f(*xs):
    dtype = jnp.result_type(*[jnp.asarray(x) for x in xs], float)
    return [jnp.asarray(x, dtype) for x in xs]


def plant_ss(b, dt, plant: str = "exact") -> SISO:
    """The sampled double integrator y'' = b u, state (q, qd).

    ``plant="exact"`` is the zero-order hold (RK4 is exact on it), ``"euler"`` the explicit
    and ``"semi_implicit"`` the semi-implicit Euler step, as ``simulate``'s integrators.
    """
    if plant not in PLANTS:
        raise InputError(f"plant={plant!r} is not allowed; choose one of {PLANTS}")
    b, T = _f(b, dt)
    one, zero = jnp.ones_like(b), jnp.zeros_like(b)
    A = jnp.stack([jnp.stack([one, T + zero]), jnp.stack([zero, one])])
    Bq = {"exact": T * T / 2, "euler": 0.0 * T, "semi_implicit": T * T}[plant]
    B = jnp.stack([Bq * b, T * b])
    return SISO(A, B, jnp.stack([one, zero]), zero)


def ladrc_ss(wc, wo, b0, dt, eso: str = "zoh", alpha=(3.0, 3.0, 1.0)) -> SISO:
    """LADRC of one joint from y to u with r = 0 (module docstring), 3 states."""
    if eso not in ESO_METHODS:
        raise InputError(f"eso={eso!r} is not allowed; choose one of {ESO_METHODS}")
    wc, wo, b0, dt = _f(wc, wo, b0, dt)
    Phi, Gu, Gy = discrete_eso(wo, b0, dt, eso, alpha)
    K = -jnp.stack([wc**2, 2 * wc, jnp.ones_like(wc)]) / b0
    Ac = Phi + Gu[:, None] * K[None, :]
    # state scaled by diag(1, T, T^2) (entries O(1): z1, T z2, T^2 z3); same transfer function
    s = jnp.stack([jnp.ones_like(dt), dt, dt * dt])
    Ac, Gy, K = Ac * s[:, None] / s[None, :], Gy * s, K / s
    if eso == "euler_delayed":
        return SISO(Ac, Gy, K, jnp.zeros_like(wc))
    return SISO(Ac, Gy, K @ Ac, K @ Gy)


def pid_ss(kp, ki, kd, tf, dt) -> SISO:
    """PID of ``ladrc_jax.controllers.pid`` from y to u with r = 0 (no clamp), 3 states."""
    kp, ki, kd, tf, dt = _f(kp, ki, kd, tf, dt)
    a = dt / (tf + dt)
    one, zero = jnp.ones_like(a), jnp.zeros_like(a)
    A = jnp.stack([jnp.stack([one, zero, zero]), jnp.stack([zero, zero, zero]),
                   jnp.stack([zero, -a / dt, 1 - a])])
    B = jnp.stack([-dt + zero, one, a / dt])
    C = jnp.stack([ki, a * kd / dt, -kd * (1 - a)])
    return SISO(A, B, C, -kp - ki * dt - kd * a / dt)


def controller_ss(gains, joint: int, dt, eso: str = "zoh") -> SISO:
    """``ladrc_ss`` or ``pid_ss`` of joint ``joint`` (0 or 1) of ``gains``."""
    if isinstance(gains, LADRCGains):
        wc, wo, b0 = (jnp.broadcast_to(jnp.asarray(x), (2,))[joint] for x in gains[:3])
        return ladrc_ss(wc, wo, b0, dt, eso, gains.alpha)
    if isinstance(gains, PIDGains):
        kp, ki, kd, tf = (jnp.broadcast_to(jnp.asarray(x), (2,))[joint] for x in gains)
        return pid_ss(kp, ki, kd, tf, dt)
    raise InputTypeError(f"gains must be LADRCGains or PIDGains, got {type(gains).__name__}")


def closed_loop_ss(ctrl: SISO, plant: SISO) -> SISO:
    """Closed loop u = C y, y = P u from sensor noise n (y_measured = y + n) to u.

    State (plant, controller); A is the closed-loop state matrix.
    """
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    Ac, Bc, Cc, Dc = ctrl
    top = jnp.concatenate([Ap + Dc * jnp.outer(Bp, Cp), jnp.outer(Bp, Cc)], axis=1)
    bot = jnp.concatenate([jnp.outer(Bc, Cp), Ac], axis=1)
    A = jnp.concatenate([top, bot], axis=0)
    B = jnp.concatenate([Bp * Dc, Bc])
    C = jnp.concatenate([Dc * Cp, Cc])
    return SISO(A, B, C, Dc)


# ------------------------------------------------------------------------------------------
# polynomials in w = z - 1


def _faddeev(M):
    """Faddeev-LeVerrier: coefficients c (n + 1,) of det(s I - M) (highest power first) and
    the matrices M_1..M_n with adj(s I - M) = sum_k M_k s^(n - k)."""
    n = M.shape[-1]
    eye = jnp.eye(n, dtype=M.dtype)
    coeffs, mats = [jnp.ones((), M.dtype)], []
    Mk = jnp.zeros_like(M)
    for k in range(1, n + 1):
        Mk = M @ Mk + coeffs[-1] * eye
        mats.append(Mk)
        coeffs.append(-jnp.trace(M @ Mk) / k)
    return jnp.stack(coeffs), mats


def charpoly(M):
    """Characteristic polynomial det(s I - M), (n + 1,) highest power first."""
    return _faddeev(M)[0]


def tf_delta(sys: SISO):
    """(num, den) of G(z) = C (zI - A)^-1 B + D as polynomials in w = z - 1, each (n + 1,).

    den = det(w I - (A - I)); num = C adj(w I - (A - I)) B + D den, the adjugate from the
    Faddeev-LeVerrier matrices (no difference of two nearly equal polynomials).
    """
    A, B, C, D = sys
    Ad = A - jnp.eye(A.shape[-1], dtype=A.dtype)
    den, mats = _faddeev(Ad)
    cab = jnp.stack([jnp.zeros((), A.dtype)] + [C @ Mk @ B for Mk in mats])
    return cab + D * den, den


def make_loop(ctrl: SISO, plant: SISO, dt) -> Loop:
    """The ``Loop`` of a controller and a plant state space."""
    num_c, den_c = tf_delta(ctrl)
    num_p, den_p = tf_delta(plant)
    return Loop(num_c, den_c, num_p, den_p, jnp.asarray(dt, num_c.dtype))


def joint_loop(gains, joint: int, b, dt, eso: str = "zoh", plant: str = "exact") -> Loop:
    """The ``Loop`` of joint ``joint`` of ``gains`` around the plant y'' = b u."""
    return make_loop(controller_ss(gains, joint, dt, eso), plant_ss(b, dt, plant), dt)


def polyval(p, w):
    out = jnp.zeros_like(w) + p[0]
    for c in p[1:]:
        out = out * w + c
    return out


def delta_point(omega, dt):
    """w = e^{j omega T} - 1 without cancellation, complex (...)."""
    x = omega * dt
    return jax.lax.complex(-2.0 * jnp.sin(0.5 * x) ** 2, jnp.sin(x))


def frequency_response(loop: Loop, omega) -> dict:
    """L, S, T, C, P and noise -> torque N = C S at the frequencies ``omega`` (rad/s), complex.

    Returns
    -------
    {"L", "S", "T", "C", "P", "N"}: arrays shaped like ``omega``.
    """
    w = delta_point(jnp.asarray(omega, loop.num_c.dtype), loop.dt)
    C = polyval(loop.num_c, w) / polyval(loop.den_c, w)
    P = polyval(loop.num_p, w) / polyval(loop.den_p, w)
    L = -C * P
    S = 1.0 / (1.0 + L)
    return {"L": L, "S": S, "T": L * S, "C": C, "P": P, "N": C * S}


def loop_value(loop: Loop, log_omega):
    return frequency_response(loop, jnp.exp(log_omega))["L"]
