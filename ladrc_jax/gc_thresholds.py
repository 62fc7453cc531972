"""Python's cyclic garbage collector run less often while a command traces and compiles.

Tracing and lowering JAX programs allocate many short-lived objects, and a process that has
compiled a few programs holds millions of long-lived ones (JAX's caches, the MLIR and the
executables' Python side). With Python's default thresholds (700, 10, 10) the collector
walks all of them again and again: over the test suite each worker spent 23-25 s of 516 s
in collections, 18 s of it in 17-32 full ones (0.5-1 s each, the heap grown to several GB);
in a cold ``ladrc-jax tune``, 2.3 s of 44 s. ``THRESHOLDS`` (10 000, 50, 100) collects the
young generation about 14 times less often and the oldest one almost never: 10.7 s in the
suite's worker, 0.46 s in the cold tune (docs/tune_time.md, "Fewer garbage collections").
Reference counting frees everything that is not in a cycle as before, and cycles among
young objects are still collected; the suite's peak memory did not change measurably.

The command line (``ladrc_jax.cli.main``) runs inside ``fewer_collections()``, and the test
suite sets the same thresholds (tests/conftest.py). Importing the library changes nothing
(the import itself, JAX's included, spends about 0.15-0.18 s in collections either way: what
it allocates survives); from Python, ``with fewer_collections(): ...`` around a long tuning
run does what the command line does.
"""

from __future__ import annotations

import contextlib
import gc

__all__ = ["THRESHOLDS", "fewer_collections"]

THRESHOLDS = (10_000, 50, 100)


@contextlib.contextmanager
def fewer_collections(thresholds: tuple = THRESHOLDS):
    """Run the block with ``gc.set_threshold(*thresholds)``; the thresholds before it are
    restored on the way out, also when the block raises."""
    before = gc.get_threshold()
    gc.set_threshold(*thresholds)
    try:
        yield thresholds
    finally:
        gc.set_threshold(*before)
