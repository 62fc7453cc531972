"""Size limits, checked before any work: steps of one rollout, points of a sweep, memory.

A request beyond a limit is refused with an ``InputError`` that says what it would need, so a
too-fine ``dt`` or a too-large grid fails in a second instead of after minutes or with an
``OverflowError`` / out-of-memory. ``LADRC_JAX_MEMORY_LIMIT_GB`` (environment) raises or
lowers the memory limit.
"""

from __future__ import annotations

import math
import os

from ladrc_jax.errors import InputError

MAX_STEPS = 20_000_000  # control periods of one rollout (int32 indices stay far from overflow)
MAX_POINTS = 1_000_000  # parameter points of one sweep
DEFAULT_MEMORY_LIMIT_GB = 8.0
# float values stored per step by ``simulate``: reference (13), scan inputs (10), trajectory
# (23); doubled for XLA's temporaries of the scan outputs
SIMULATE_VALUES_PER_STEP = 2 * (13 + 10 + 23)
# bytes stored per sweep point: the fields in float64 three times over (results, their
# reshaped copy, the npz buffer) and about 1.3 kB of CSV text
SWEEP_BYTES_PER_POINT = 3 * 8 * 64 + 1300


def memory_limit_bytes() -> float:
    """The memory limit in bytes: ``LADRC_JAX_MEMORY_LIMIT_GB`` (GB) or 8 GB."""
    text = os.environ.get("LADRC_JAX_MEMORY_LIMIT_GB")
    if text is None:
        return DEFAULT_MEMORY_LIMIT_GB * 1e9
    try:
        gb = float(text)
    except ValueError:
        gb = math.nan
    if not (gb > 0 and math.isfinite(gb)):
        raise InputError(
            f"LADRC_JAX_MEMORY_LIMIT_GB={text!r} is out of range; allowed a positive number of GB"
        )
    return gb * 1e9


def steps_for(duration: float, dt: float) -> int:
    """Number of samples ``round(duration / dt) + 1`` of a path of ``duration`` s; refused
    (``InputError``) above ``MAX_STEPS``, before anything is allocated."""
    n = duration / dt if dt > 0 else math.inf
    if not math.isfinite(n) or n + 1 > MAX_STEPS:
        raise InputError(
            f"dt={dt:g} s over a {duration:g} s path needs {n + 1:.4g} steps; allowed at most"
            f" {MAX_STEPS:,} (dt >= {duration / (MAX_STEPS - 1):.3g} s, or a shorter path)"
        )
    return int(round(n)) + 1


PADDED_STEP = 65_536  # beyond this many steps, a padded length is a multiple of it


def padded_steps(n: int) -> int:
    """The length a host-side path program (reference tables, CLIK) runs for n steps, so
    that paths of nearby lengths share one compiled program: n rounded up to a power of two
    (at least 64), or above ``PADDED_STEP`` to a multiple of it (fewer than that many steps
    more). The caller keeps the first n samples; the programs that use it are causal or
    elementwise, so those samples do not depend on the padding."""
    if n > PADDED_STEP:
        return -(-n // PADDED_STEP) * PADDED_STEP
    return max(64, 1 << (n - 1).bit_length())


def check_points(n_points: float, what: str = "sweep") -> int:
    """``n_points`` as an int; ``InputError`` above ``MAX_POINTS`` or the memory limit."""
    if not n_points <= MAX_POINTS:
        raise InputError(
            f"{what}: {n_points:.4g} points are not allowed; allowed at most"
            f" {MAX_POINTS:,} (use fewer or coarser axes)"
        )
    check_memory(n_points * SWEEP_BYTES_PER_POINT, f"{what} of {int(n_points):,} points")
    return int(n_points)


def check_memory(nbytes: float, what: str) -> None:
    """``InputError`` when an estimated ``nbytes`` exceed ``memory_limit_bytes()``."""
    limit = memory_limit_bytes()
    if nbytes > limit:
        raise InputError(
            f"{what} would need about {nbytes / 1e9:.3g} GB; allowed"
            f" {limit / 1e9:.3g} GB (LADRC_JAX_MEMORY_LIMIT_GB)"
        )


def check_rollout_memory(n_steps: int, itemsize: int) -> None:
    """Memory of one stored ``simulate`` trajectory of ``n_steps`` (``check_memory``)."""
    check_memory(
        n_steps * SIMULATE_VALUES_PER_STEP * itemsize, f"a stored rollout of {n_steps:,} steps"
    )
