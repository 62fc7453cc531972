"""Operating conditions of a rollout: payload, disturbances, sensor and actuator realism.

A ``Scenario`` is a NamedTuple of arrays, so a batch of them can be ``vmap`` ped (use
``stack_scenarios``, which pads the disturbance tables to a common length). Everything is
off in ``"nominal"``; the paper's cases switch on one thing each.

Disturbances are torque pulses d(t) added to u (eq. 1): pulse k adds ``dist_amp[k]`` on
[``dist_t[k]``, ``dist_t[k] + dist_len[k]``). The paper's experiment steps the motor input
by 20 V at some corners / mid-edges without printing the torque; the defaults here are
0.5 N m on joint 1 and 0.2 N m on joint 2 for 0.3 s, large enough that both controllers
visibly deviate and recover, at the corners of vertices 1, 3, 5, 7 (t = 2, 4, 6, 8 s) or
the middles of edges 0, 2, 4, 6 (t = 1.5, 3.5, 5.5, 7.5 s) of the default octagon.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.params import as_float_array, check_finite, check_range, is_concrete, one_line
from ladrc_jax.planner import OctagonPlan
from ladrc_jax.sums import unrolled_sum


class Scenario(NamedTuple):
    """Conditions of one rollout (arrays; shapes for J = 2 joints, K pulses).

    Attributes
    ----------
    payload : () tip mass carried by the plant (kg).
    dist_t, dist_len : (K,) pulse start times and durations (s).
    dist_amp : (K, 2) pulse torques (N m).
    noise_std : (2,) std of Gaussian angle-measurement noise (rad).
    noise_key : (2,) uint32 PRNG key for that noise.
    quant : (2,) encoder resolution (rad per count); 0 = off.
    u_max : (2,) actuator torque limit (N m); inf = off.
    smooth_sat : () 1 for u_max tanh(u / u_max) (differentiable), 0 for a hard clip.
    viscous : (2,) viscous friction (N m s/rad).
    coulomb : (2,) Coulomb friction (N m), as coulomb * tanh(qd / friction_vel).
    friction_vel : () velocity scale of the smooth Coulomb term (rad/s).
    mass_scale : (2,) plant m1, m2 as multiples of the nominal arm's.
    armature_scale : (2,) plant armature as multiples of the nominal arm's.
    """

    payload: Any
    dist_t: Any
    dist_len: Any
    dist_amp: Any
    noise_std: Any
    noise_key: Any
    quant: Any
    u_max: Any
    smooth_sat: Any
    viscous: Any
    coulomb: Any
    friction_vel: Any
    mass_scale: Any
    armature_scale: Any


DEFAULT_PULSE = (0.5, 0.2)  # N m on joints 1, 2
DEFAULT_PULSE_LEN = 0.3  # s


def _defaults() -> dict:
    """Every field off (``noise_key`` aside: ``_base`` puts a real key there)."""
    return dict(payload=0.0, dist_t=np.zeros(0), dist_len=np.zeros(0),
                dist_amp=np.zeros((0, 2)), noise_std=(0.0, 0.0), noise_key=None,
                quant=(0.0, 0.0), u_max=(np.inf, np.inf), smooth_sat=0.0, viscous=(0.0, 0.0),
                coulomb=(0.0, 0.0), friction_vel=0.01, mass_scale=(1.0, 1.0),
                armature_scale=(1.0, 1.0))


def _base(**kw) -> dict:
    f = jnp.result_type(float)
    d = {**_defaults(), **kw}
    if "noise_key" not in kw:
        d["noise_key"] = prng_key(0)
    # converted on the host and transferred (jax.device_put): outside a traced function, a
    # conversion by jnp.asarray is a small program to compile or load, one per shape
    return {k: (_key(v) if k == "noise_key"
                else jax.device_put(as_float_array(f"Scenario.{k}", v).astype(f)))
            for k, v in d.items()}


def prng_key(seed: int) -> jax.Array:
    """``jax.random.PRNGKey(seed)``, the same (2,) uint32 key, made on the host.

    The default threefry key of an integer seed is its two 32-bit words (the high one 0
    without 64-bit mode, where the seed is taken modulo 2**32); ``jax.random.PRNGKey`` makes
    it with a compiled program, one more to trace and load in every process. Another PRNG
    implementation or a seed that is not an integer goes to ``jax.random.PRNGKey``."""
    if (jax.config.jax_default_prng_impl != "threefry2x32" or isinstance(seed, bool)
            or not isinstance(seed, (int, np.integer))):
        return jax.random.PRNGKey(seed)
    s = int(seed)
    high = (s >> 32) & 0xFFFFFFFF if jax.config.jax_enable_x64 else 0
    return jax.device_put(np.array([high, s & 0xFFFFFFFF], np.uint32))


def _key(value) -> jax.Array:
    """A raw uint32 PRNG key; ``InputError`` for anything else (tracers pass unchecked)."""
    if not is_concrete(value):
        return jnp.asarray(value, jnp.uint32)
    try:
        arr = np.asarray(value)
        ok = np.issubdtype(arr.dtype, np.integer) and not np.any(arr < 0)
    except TypeError:  # a typed key array, for one
        ok = False
    if not ok:
        raise InputError(f"Scenario.noise_key={one_line(value)} is not allowed; expected a"
                         " uint32 key (jax.random.PRNGKey(seed))")
    return jax.device_put(arr.astype(np.uint32))


def pulses(times, amplitude=DEFAULT_PULSE, duration=DEFAULT_PULSE_LEN) -> dict:
    """Disturbance table fields for equal pulses starting at ``times`` (s)."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (len(times), 2))
    return dict(dist_t=times, dist_len=np.full(len(times), float(duration)), dist_amp=amp)


def _named(plan: OctagonPlan) -> dict:
    corners = plan.corner_times()[[1, 3, 5, 7]]
    edges = plan.edge_times()[[0, 2, 4, 6]]
    return {
        "nominal": {},
        "payload": {"payload": 1.5},
        "corner_steps": pulses(corners),
        "edge_steps": pulses(edges),
        "noisy": {"noise_std": (2e-4, 2e-4)},
        "saturated": {"u_max": (3.0, 1.0)},
        "friction": {"viscous": (0.02, 0.01), "coulomb": (0.05, 0.02)},
        "mismatch": {"mass_scale": (1.2, 1.3), "armature_scale": (0.8, 0.8)},
    }


SCENARIOS = tuple(_named(OctagonPlan()))


def scenario(name: str = "nominal", *, plan: OctagonPlan = OctagonPlan(), seed: int | None = None,
             **overrides) -> Scenario:
    """A named scenario with any field overridden.

    Parameters
    ----------
    name : one of ``SCENARIOS``: "nominal", "payload" (1.5 kg), "corner_steps",
        "edge_steps", "noisy" (0.2 mrad noise), "saturated" (3 / 1 N m), "friction",
        "mismatch" (plant masses +20 / +30 %, armature -20 %).
    plan : the octagon timing the pulse times refer to.
    seed : PRNG seed for the measurement noise (sets ``noise_key``).
    **overrides : any ``Scenario`` field, e.g. ``payload=0.75`` or ``noise_std=(1e-4, 1e-4)``.
    """
    table = _named(plan)
    if name not in table:
        raise InputError(f"scenario name={name!r} is not allowed; choose one of {sorted(table)}")
    unknown = set(overrides) - set(Scenario._fields)
    if unknown:
        raise InputError(
            f"scenario: unknown field(s) {sorted(unknown)}; allowed {Scenario._fields}")
    fields = {**table[name], **overrides}
    if seed is not None:
        fields["noise_key"] = prng_key(seed)
    return check_scenario(Scenario(**_base(**fields)), batch_shape=())


def _pair(v, scale: float = 1.0) -> str:
    """'a / b' of a per-joint pair (one number when both are equal), scaled for display."""
    a, b = (float(x) * scale for x in np.broadcast_to(np.asarray(v, float), (2,)))
    return f"{a:g}" if a == b else f"{a:g} / {b:g}"


def describe(s: Scenario) -> str:
    """One line naming what a concrete ``Scenario`` switches on, with its values and units.

    Used for ``--help`` texts and figure titles, e.g. ``"payload 1.5 kg"`` or ``"torque
    pulses 0.5 / 0.2 N m (joint 1 / 2) for 0.3 s at t = 2, 4, 6, 8 s"``; a scenario with
    everything off is ``"no payload, disturbance, noise, limit or friction"``.
    """
    parts = []
    if float(np.asarray(s.payload)) > 0:
        parts.append(f"payload {float(np.asarray(s.payload)):g} kg")
    on = np.asarray(s.dist_len, float) > 0
    if on.any():
        amp, length = np.asarray(s.dist_amp, float)[on], np.asarray(s.dist_len, float)[on]
        times = ", ".join(f"{t:g}" for t in np.asarray(s.dist_t, float)[on])
        same = np.all(amp == amp[0]) and np.all(length == length[0])
        what = (f"{_pair(amp[0])} N m (joint 1 / 2) for {length[0]:g} s" if same
                else "of different torques and lengths")
        parts.append(f"torque pulses {what} at t = {times} s")
    if np.any(np.asarray(s.noise_std, float) > 0):
        parts.append(f"sensor noise std {_pair(s.noise_std, 1e3)} mrad")
    if np.any(np.asarray(s.quant, float) > 0):
        parts.append(f"encoder resolution {_pair(s.quant, 1e3)} mrad")
    if np.any(np.isfinite(np.asarray(s.u_max, float))):
        kind = "smooth tanh" if float(np.asarray(s.smooth_sat)) > 0.5 else "hard clip"
        parts.append(f"torque limit {_pair(s.u_max)} N m ({kind})")
    if np.any(np.asarray(s.viscous, float) > 0):
        parts.append(f"viscous friction {_pair(s.viscous)} N m s/rad")
    if np.any(np.asarray(s.coulomb, float) > 0):
        parts.append(f"Coulomb friction {_pair(s.coulomb)} N m")
    if np.any(np.asarray(s.mass_scale, float) != 1):
        parts.append(f"plant masses x {_pair(s.mass_scale)} (m1 / m2)")
    if np.any(np.asarray(s.armature_scale, float) != 1):
        parts.append(f"plant armature x {_pair(s.armature_scale)}")
    return ", ".join(parts) or "no payload, disturbance, noise, limit or friction"


def descriptions(plan: OctagonPlan = OctagonPlan()) -> dict:
    """{name: ``describe(scenario(name, plan=plan))``} for every name in ``SCENARIOS``.

    Built from the plain values, without making JAX arrays (for ``--help`` texts: each JAX
    array made outside a traced function costs a small compiled program)."""
    return {name: describe(Scenario(**{**_defaults(), **fields}))
            for name, fields in _named(plan).items()}


# trailing shape of each field (K: the number of pulses, any)
FIELD_SHAPES = {"payload": (), "dist_t": ("K",), "dist_len": ("K",), "dist_amp": ("K", 2),
                "noise_std": (2,), "noise_key": (2,), "quant": (2,), "u_max": (2,),
                "smooth_sat": (), "viscous": (2,), "coulomb": (2,), "friction_vel": (),
                "mass_scale": (2,), "armature_scale": (2,)}


def _check_shapes(s: Scenario, batch: tuple) -> None:
    """Every field has its ``FIELD_SHAPES`` shape after the ``batch`` shape."""
    k = np.shape(s.dist_t)[-1] if np.ndim(s.dist_t) > len(batch) else None
    for f, trailing in FIELD_SHAPES.items():
        want = batch + tuple(k if d == "K" else d for d in trailing)
        got = np.shape(getattr(s, f))
        if got != want or (k is None and "K" in trailing):
            dims = [str(d) for d in batch + trailing]
            shown = want if k is not None else f"({', '.join(dims)}{',' * (len(dims) == 1)})"
            pulses = " (K pulses, as in dist_t)" if "K" in trailing else ""
            raise InputError(f"Scenario.{f}: shape {got} is not allowed; expected {shown}{pulses}")


def check_scenario(s: Scenario, batch_shape: tuple | None = None) -> Scenario:
    """Validate a concrete ``Scenario`` (shapes, finite values, ranges); returns it unchanged.

    ``batch_shape``: the leading shape of a batch of scenarios (``stack_scenarios``); by
    default that of ``payload``.
    """
    if not is_concrete(s):
        return s
    _check_shapes(s, np.shape(s.payload) if batch_shape is None else tuple(batch_shape))
    for f in Scenario._fields:
        if f != "noise_key":
            as_float_array(f"Scenario.{f}", getattr(s, f))
    if not np.issubdtype(np.asarray(s.noise_key).dtype, np.integer):
        raise InputError(f"Scenario.noise_key: dtype {np.asarray(s.noise_key).dtype} is not"
                         " allowed; expected uint32 (jax.random.PRNGKey)")
    nonneg = ("payload", "dist_len", "noise_std", "quant", "viscous", "coulomb", "armature_scale")
    for f in nonneg:
        check_range(f"Scenario.{f}", getattr(s, f), 0.0, lo_open=False)
    for f in ("friction_vel", "mass_scale"):
        check_range(f"Scenario.{f}", getattr(s, f), 0.0)
    check_range("Scenario.u_max", s.u_max, 0.0, allow_inf=True)
    check_range("Scenario.smooth_sat", s.smooth_sat, 0.0, 1.0, lo_open=False)
    for f in ("dist_t", "dist_amp"):
        check_finite(f"Scenario.{f}", getattr(s, f))
    return s


def stack_scenarios(scenarios) -> Scenario:
    """Stack scenarios along a new leading axis for ``vmap``, padding pulse tables with zeros."""
    k = max(np.shape(s.dist_t)[-1] for s in scenarios)
    concrete = is_concrete(scenarios)  # then padded and stacked on the host, transferred once
    xp = np if concrete else jnp

    def pad(s: Scenario) -> Scenario:
        extra = k - np.shape(s.dist_t)[-1]
        return s._replace(dist_t=xp.pad(s.dist_t, (0, extra)),
                          dist_len=xp.pad(s.dist_len, (0, extra)),
                          dist_amp=xp.pad(s.dist_amp, ((0, extra), (0, 0))))

    def stack(*xs):
        out = xp.stack(xs)
        return jax.device_put(out) if concrete else out

    return jax.tree_util.tree_map(stack, *[pad(s) for s in scenarios])


def disturbance(s: Scenario, t):
    """External torque d(t) of eq. (1), shape (2,) (N m)."""
    on = (t >= s.dist_t) & (t < s.dist_t + s.dist_len)
    return unrolled_sum(jnp.where(on[:, None], s.dist_amp, 0.0), axis=0)  # ladrc_jax.sums


def actuator(s: Scenario):
    """The torque limiter u_cmd -> (u_applied, saturated) of the scenario."""
    finite = jnp.isfinite(s.u_max)
    umax = jnp.where(finite, s.u_max, 1.0)
    inv_umax = 1.0 / umax
    smooth_on = s.smooth_sat > 0.5

    def apply(u):
        smooth = umax * jnp.tanh(u * inv_umax)
        hard = jnp.clip(u, -umax, umax)
        limited = jnp.where(smooth_on, smooth, hard)
        return jnp.where(finite, limited, u), finite & (jnp.abs(u) >= umax)

    return apply


def friction_model(s: Scenario, arm=None):
    """The resisting joint torque ``torque(qd)`` (N m), (2,) from (2,) velocities (rad/s),
    with its constants computed once: viscous qd + coulomb tanh(qd / friction_vel).

    With ``arm`` (an ``ArmParams``), its own ``viscous`` and ``coulomb`` add to the
    scenario's (same ``friction_vel``) and its ``tau_offset`` enters with a minus sign (the
    plant sees u + d - torque(qd)). Terms the arm leaves ``None`` add nothing, so an arm
    without them gives exactly the scenario's torque.
    """
    torque, params = friction_parts(s, arm)
    return partial(torque, params)


def friction_parts(s: Scenario, arm=None):
    """``friction_model`` as a pure function and its parameters: ``(torque, params)`` with
    ``torque(params, qd)`` the same torque (N m); ``params`` a tuple of arrays (viscous,
    coulomb, 1 / friction_vel[, offset]), which derivatives can reach."""
    viscous, coulomb, offset = s.viscous, s.coulomb, None
    if arm is not None:
        viscous = viscous if arm.viscous is None else viscous + arm.viscous
        coulomb = coulomb if arm.coulomb is None else coulomb + arm.coulomb
        offset = arm.tau_offset
    params = (viscous, coulomb, 1.0 / s.friction_vel)
    if offset is None:
        return _friction_torque, params
    return _friction_torque_offset, params + (offset,)


def _friction_torque(params, qd):
    viscous, coulomb, inv_vel = params
    return viscous * qd + coulomb * jnp.tanh(qd * inv_vel)


def _friction_torque_offset(params, qd):
    return _friction_torque(params[:3], qd) - params[3]


def friction(s: Scenario, qd):
    """Friction torque opposing motion, viscous + smooth Coulomb (N m), shape (2,)."""
    return friction_model(s)(qd)


def sensor(s: Scenario):
    """The encoder model (q, noise) -> y of ``measure`` with its constants computed once."""
    on = s.quant > 0
    step = jnp.where(on, s.quant, 1.0)

    def read(q, noise):
        y = q + noise
        yq = jnp.round(y / step) * step
        return jnp.where(on, y + jax.lax.stop_gradient(yq - y), y)

    return read


def measure(s: Scenario, q, noise):
    """Measured angles: q plus noise, then encoder quantisation (straight-through gradient)."""
    return sensor(s)(q, noise)
