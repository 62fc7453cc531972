"""The planned trajectory a rollout follows: ``Reference``, sampled at the control period.

Planners (``ladrc_jax.planner``, ``ladrc_jax.trajectories``) return it, the loop engine and
the logs read it; ``check_reference`` validates one that comes from outside.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.params import check_finite, check_shape, is_concrete


class Reference(NamedTuple):
    """Planned trajectory sampled at the control period; arrays time-first.

    Attributes
    ----------
    t : (n,) time (s).
    q, qd, qdd : (n, 2) joint reference angle (rad), velocity (rad/s), acceleration (rad/s^2).
    x, xd, xdd : (n, 2) Cartesian reference position (m), velocity (m/s), acceleration (m/s^2).
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    x: jax.Array
    xd: jax.Array
    xdd: jax.Array


def check_reference(ref: Reference) -> Reference:
    """Validate a concrete ``Reference``: t (n,), the others (n, 2), n >= 2, all finite."""
    if not isinstance(ref, Reference):
        raise InputError(f"reference must be a Reference, got {type(ref).__name__}")
    if not is_concrete(ref):
        return ref
    t = np.shape(ref.t)
    if len(t) != 1 or t[0] < 2:
        raise InputError(f"Reference.t: shape {t} is not allowed; expected (n,) with n >= 2")
    for f in Reference._fields[1:]:
        check_shape(f"Reference.{f}", getattr(ref, f), (t[0], 2))
    for f in Reference._fields:
        check_finite(f"Reference.{f}", getattr(ref, f))
    return ref
