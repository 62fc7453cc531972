"""Parameter pytrees: the arm, the controller gains, and their validation.

All parameter sets are ``NamedTuple`` s, so they are pytrees without registration and
pass through ``jit``, ``vmap`` and ``grad``. Construction never validates (JAX rebuilds
these tuples from tracers and from gradients, whose values may be anything); the public
entry points call the ``check_*`` functions below on concrete values before tracing.

Units are SI throughout: kg, m, s, rad, N m.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError, InputTypeError

# Reflected motor + reducer inertia that makes the true input gains (M^-1)_11 and
# (M^-1)_22 of the Table 2 arm equal Table 1's b0 = (20, 55) at theta2 = 90 deg
# (see ``ladrc_jax.dynamics.armature_for_gains`` and docs/model.md, "Input gains and the armature").
DEFAULT_ARMATURE = (0.00922, 0.01626)


class ArmParams(NamedTuple):
    """Physical parameters of the two-link arm of eq. (1)-(2) and Table 2.

    Attributes
    ----------
    m1, m2 : float
        Masses of the uniform rods (kg).
    l1, l2 : float
        Rod lengths (m).
    g : float
        Gravitational acceleration (m/s^2).
    payload : float
        Point mass at the end effector (kg); adds to a1..a5 (docs/model.md, "The model").
    armature : (2,) float
        Reflected actuator inertia (J1, J2) added to M11 and M22 (kg m^2).
        ``(0, 0)`` is the bare arm of Table 2.
    base : None or (6,) float
        Identifiable coefficients of the unloaded arm, armature included,
        ``(m11, m11_c, m12, m22, a4, a5)`` (kg m^2 x 4, N m x 2) in the notation of
        ``dynamics.ArmCoefficients``: M11 = m11 + m11_c cos(theta2),
        M12 = m12 + m11_c / 2 cos(theta2), M22 = m22, Coriolis coefficient a2 = m11_c,
        G1 = a4 sin(theta1) + a5 sin(theta1 + theta2), G2 = a5 sin(theta1 + theta2).
        When given it replaces the rod model: m1, m2 and armature are then ignored by the
        dynamics; l1, l2 still give the kinematics and ``payload`` still adds on top.
    viscous : None or (2,) float
        Viscous joint friction (N m s/rad), opposing qd.
    coulomb : None or (2,) float
        Coulomb joint friction (N m), as coulomb tanh(qd / friction_vel) with the
        scenario's ``friction_vel``.
    tau_offset : None or (2,) float
        Constant torque the actuators add to the commanded one (N m).

    The optional fields default to ``None`` (no pytree leaves), so arms that do not use
    them have exactly the leaves, and give exactly the results, they had before.
    """

    m1: Any = 0.85
    m2: Any = 0.15
    l1: Any = 0.3
    l2: Any = 0.2
    g: Any = 9.81
    payload: Any = 0.0
    armature: Any = DEFAULT_ARMATURE
    base: Any = None
    viscous: Any = None
    coulomb: Any = None
    tau_offset: Any = None


BASE_FIELDS = ("m11", "m11_c", "m12", "m22", "a4", "a5")
BASE_UNITS = ("kg m^2", "kg m^2", "kg m^2", "kg m^2", "N m", "N m")


class LADRCGains(NamedTuple):
    """LADRC gains per joint (eq. 22-23), Gao's bandwidth parameterisation.

    Attributes
    ----------
    wc : (2,) controller bandwidths (rad/s); k1 = wc^2, k2 = 2 wc.
    wo : (2,) observer bandwidths (rad/s); LESO gains (alpha1 wo, alpha2 wo^2, alpha3 wo^3).
    b0 : (2,) nominal input gains (rad/s^2 per N m).
    alpha : (3,) observer polynomial coefficients; (3, 3, 1) gives (s + wo)^3.
    """

    wc: Any
    wo: Any
    b0: Any
    alpha: Any = (3.0, 3.0, 1.0)


class PIDGains(NamedTuple):
    """PID gains per joint, derivative on measurement through a first-order filter.

    Attributes
    ----------
    kp : (2,) proportional gains (N m/rad).
    ki : (2,) integral gains (N m/(rad s)).
    kd : (2,) derivative gains (N m s/rad).
    tf : (2,) derivative filter time constants (s).
    """

    kp: Any
    ki: Any
    kd: Any
    tf: Any = (0.002, 0.002)


_PAPER_GAINS = {
    # Table 1 (simulation) and Table 3 (experiment).
    "simulation": (
        dict(wc=(35.0, 30.0), wo=(500.0, 500.0), b0=(20.0, 55.0)),
        dict(kp=(300.0, 150.0), ki=(50.0, 40.0), kd=(0.5, 0.5)),
    ),
    "experiment": (
        dict(wc=(40.0, 50.0), wo=(200.0, 200.0), b0=(900.0, 1000.0)),
        dict(kp=(1600.0, 2500.0), ki=(50.0, 50.0), kd=(80.0, 100.0)),
    ),
}


def as_arrays(params: NamedTuple) -> NamedTuple:
    """Return ``params`` with every field converted to a JAX array (default float dtype);
    ``None`` fields (an arm's unused optional terms) stay ``None``."""
    dtype = jnp.result_type(float)
    return type(params)(*(None if f is None else device_array(f, dtype) for f in params))


def device_array(value: Any, dtype, shape: tuple[int, ...] | None = None) -> jax.Array:
    """``jnp.asarray(value, dtype)`` (broadcast to ``shape`` when given) without a program.

    A JAX array already of ``dtype`` (and ``shape``) is returned as it is, and one to convert
    (or anything holding a tracer) goes through ``jnp``; a Python or numpy value is converted
    on the host and transferred. ``jnp.asarray`` would convert it on the host too (the same
    bits), and then compile a program to copy it: one per operation, shape and dtype, some
    8 ms each in every process (a tuning run made a dozen before its first iteration)."""
    dtype = np.dtype(dtype)
    if isinstance(value, jax.Array) or not is_concrete(value):
        same = isinstance(value, jax.Array) and value.dtype == dtype  # (a dtype equals None)
        out = value if same else jnp.asarray(value, dtype)
        return out if shape is None or out.shape == tuple(shape) else jnp.broadcast_to(out, shape)
    host = np.asarray(value, dtype)
    return jax.device_put(host if shape is None else np.broadcast_to(host, shape))


def paper_gains(which: str = "simulation") -> tuple[LADRCGains, PIDGains]:
    """Gains printed in the paper: ``"simulation"`` = Table 1, ``"experiment"`` = Table 3.

    Returns
    -------
    (LADRCGains, PIDGains) with (2,) array fields.
    """
    if which not in _PAPER_GAINS:
        raise InputError(
            f"paper_gains: which={which!r} is not allowed; choose one of {sorted(_PAPER_GAINS)}"
        )
    lad, pid = _PAPER_GAINS[which]
    return as_arrays(LADRCGains(**lad)), as_arrays(PIDGains(**pid))


def is_concrete(tree: Any) -> bool:
    """True when no leaf of ``tree`` is a tracer (so its values can be checked in Python)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def one_line(value: Any, width: int = 60) -> str:
    """``repr(value)`` on one line, shortened to about ``width`` characters (for messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= width else text[: width - 3] + "..."


def as_float_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float numpy array; ``InputError`` naming ``name`` when it is not numbers."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}={one_line(value)} is not allowed; expected numbers") from None


def check_shape(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of exactly ``shape``, else ``InputError`` naming ``name``."""
    arr = as_float_array(name, value)
    if arr.shape != tuple(shape):
        raise InputError(f"{name}: shape {arr.shape} is not allowed; expected {tuple(shape)}")
    return arr


def _shown(arr: np.ndarray):
    """Values for a message: 6 significant digits, never rounded to 0 (1e-300 stays 1e-300)."""
    out = [float(f"{v:.6g}") for v in np.ravel(arr)]
    return out[0] if arr.ndim == 0 else out


def check_range(name: str, value: Any, lo: float, hi: float = np.inf, *, lo_open=True,
                allow_inf: bool = False):
    """Raise ``InputError`` naming ``name`` unless every element lies in the range.

    The range is (lo, hi] when ``lo_open`` else [lo, hi]; NaN is never in it, and +-inf only
    with ``allow_inf`` (where inf means "off", as for a torque limit). Tracers are skipped.
    """
    if not is_concrete(value):
        return
    arr = as_float_array(name, value)
    ok = (arr > lo) if lo_open else (arr >= lo)
    ok = ok & (arr <= hi) & ~np.isnan(arr)
    if not allow_inf:
        ok = ok & np.isfinite(arr)
    if not np.all(ok):
        bad = arr[~ok] if arr.ndim else arr
        left = "(" if lo_open else "["
        right = "]" if (allow_inf or np.isfinite(hi)) else ")"
        raise InputError(f"{name}={_shown(bad)} is out of range; allowed {left}{lo}, {hi}{right}")


def check_finite(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array, else ``InputError`` naming ``name`` if any entry is NaN or
    +-inf."""
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}={_shown(arr[~np.isfinite(arr)] if arr.ndim else arr)} is out"
                         " of range; allowed finite values")
    return arr


def check_arm(arm: ArmParams) -> ArmParams:
    """Validate an ``ArmParams`` with concrete values; returns it unchanged."""
    if not is_concrete(arm):
        return arm
    for field in ("m1", "m2", "l1", "l2", "g", "payload"):
        check_shape(f"ArmParams.{field}", getattr(arm, field), ())
    for field in ("m1", "m2", "l1", "l2"):
        check_range(f"ArmParams.{field}", getattr(arm, field), 0.0)
    check_range("ArmParams.g", arm.g, 0.0, lo_open=False)
    check_range("ArmParams.payload", arm.payload, 0.0, lo_open=False)
    check_shape("ArmParams.armature", arm.armature, (2,))
    check_range("ArmParams.armature", arm.armature, 0.0, lo_open=False)
    if arm.base is not None:
        _check_base(check_shape("ArmParams.base", arm.base, (6,)))
    for field in ("viscous", "coulomb"):
        if getattr(arm, field) is not None:
            check_shape(f"ArmParams.{field}", getattr(arm, field), (2,))
            check_range(f"ArmParams.{field}", getattr(arm, field), 0.0, lo_open=False)
    if arm.tau_offset is not None:
        check_finite("ArmParams.tau_offset",
                     check_shape("ArmParams.tau_offset", arm.tau_offset, (2,)))
    return arm


def _check_base(base: np.ndarray) -> None:
    """M(theta2) of the base coefficients positive definite for every theta2.

    det M = (m11 + m11_c c) m22 - (m12 + m11_c c / 2)^2 is concave in c = cos(theta2),
    so it is positive on [-1, 1] when it is positive at c = -1 and c = 1.
    """
    check_finite("ArmParams.base", base)
    m11, m11_c, m12, m22, _, _ = base
    c = np.array([-1.0, 1.0])
    det = (m11 + m11_c * c) * m22 - (m12 + 0.5 * m11_c * c) ** 2
    if not (m22 > 0 and np.all(m11 + m11_c * c > 0) and np.all(det > 0)):
        raise InputError(
            f"ArmParams.base={np.round(base, 8).tolist()} is out of range; allowed m22 > 0,"
            " m11 - |m11_c| > 0 and det M > 0 at cos(theta2) = +-1 (M positive definite)")


def hurwitz3(alpha: Any) -> bool:
    """Routh-Hurwitz test for s^3 + a1 s^2 + a2 s + a3."""
    a1, a2, a3 = (float(a) for a in np.asarray(alpha, dtype=float))
    return a1 > 0 and a2 > 0 and a3 > 0 and a1 * a2 > a3


def check_gains(gains: NamedTuple) -> NamedTuple:
    """Validate ``LADRCGains`` or ``PIDGains`` with concrete values; returns them unchanged."""
    if not is_concrete(gains):
        return gains
    name = type(gains).__name__
    if isinstance(gains, LADRCGains):
        for field in ("wc", "wo", "b0"):
            check_shape(f"{name}.{field}", gains._asdict()[field], (2,))
        for field in ("wc", "wo"):
            check_range(f"{name}.{field}", gains._asdict()[field], 0.0)
        b0 = np.asarray(gains.b0, dtype=float)
        if np.any(b0 == 0) or np.any(~np.isfinite(b0)):
            raise InputError(f"{name}.b0={b0.tolist()} is out of range; allowed b0 != 0, finite")
        alpha = check_finite(f"{name}.alpha", check_shape(f"{name}.alpha", gains.alpha, (3,)))
        if not hurwitz3(alpha):
            raise InputError(
                f"{name}.alpha={alpha.tolist()} is not allowed; s^3 + a1 s^2 + a2 s + a3 must be"
                " Hurwitz (a1, a2, a3 > 0 and a1*a2 > a3)"
            )
    elif isinstance(gains, PIDGains):
        for field in PIDGains._fields:
            check_shape(f"{name}.{field}", gains._asdict()[field], (2,))
        for field in ("kp", "ki", "kd"):
            check_range(f"{name}.{field}", gains._asdict()[field], 0.0, lo_open=False)
        check_range(f"{name}.tf", gains.tf, 0.0)
    else:
        raise InputTypeError(
            f"gains must be LADRCGains or PIDGains, got {type(gains).__name__}")
    return gains
