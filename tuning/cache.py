"""Compiled functions kept between calls, keyed by the values of what they close over, and
the one padded, chunked map that every batch evaluation uses.

``memoised(tag, inputs, build)`` returns ``build()``, computed once per distinct value of
``inputs``: two objectives built alike share their compiled programs, and an object that is
garbage-collected and replaced at the same address cannot be mistaken for its predecessor.
Values are digested by ``value_key`` (``ladrc_jax.value_cache``; arrays by dtype, shape
and bytes; dataclasses and NamedTuples field by field); opaque callables, which have no
value, count by identity and are kept alive with the entry.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.program_args import bound
from ladrc_jax.program_cache import cached_jit
from ladrc_jax.value_cache import digest, value_key

__all__ = ["value_key", "memoised", "memoised_program", "row_shards", "clear", "chunked_map",
           "MAX_ENTRIES"]

MAX_ENTRIES = 16
_ENTRIES: dict = {}


def memoised(tag: str, inputs: Any, build: Callable[[], Any]):
    """``build()``, computed once per ``(tag, value of inputs)`` (at most ``MAX_ENTRIES``
    kept; the table is emptied when full)."""
    return _memo(*digest((tag, inputs)), build)


def _memo(key: str, alive: list, build: Callable[[], Any]):
    if key not in _ENTRIES:
        if len(_ENTRIES) >= MAX_ENTRIES:
            _ENTRIES.clear()
        _ENTRIES[key] = (alive, build())
    return _ENTRIES[key][1]


def memoised_program(tag: str, inputs: Any, make_fn: Callable[[], Callable], out_tree,
                     shards: int = 1):
    """``jax.jit(make_fn())`` compiled once per ``(tag, value of inputs, shards)`` in a
    process, its traced program kept on disk for later processes
    (``ladrc_jax.program_cache.cached_jit``; ``inputs`` must determine what the function
    computes, ``out_tree`` is its output's tree; ``shards`` devices split the leading axis of
    every argument).

    The ``ladrc_jax.program_args.Argument`` s in ``inputs`` are the program's arguments
    instead (every device gets all of them): it is compiled once for every value of them,
    and the returned call passes this ``inputs``' values. Either way the call has
    ``cached_jit``'s ``prefetch``."""
    args: list = []
    key, alive = digest((tag, inputs, shards), args)  # without Arguments: the value digest
    if not args:
        return _memo(key, alive, lambda: cached_jit(tag, inputs, make_fn(), out_tree,
                                                    shards=shards))
    program = _memo(key, alive, lambda: _taking_arguments(
        tag, inputs, make_fn(), out_tree, list(args), shards))
    values = tuple(a.get() for a in args)

    def call(*xs):
        return program(values, *xs)

    call.prefetch = lambda *xs: program.prefetch(values, *xs)
    return call


def _taking_arguments(tag, inputs, fn, out_tree, args, shards):
    """``cached_jit`` of ``(values, *xs) -> fn(*xs)`` with ``args[i].get()`` reading
    ``values[i]`` while ``fn`` is traced."""
    def with_values(values, *xs):
        with bound(args, values):
            return fn(*xs)

    return cached_jit(tag, inputs, with_values, out_tree, shards=shards, takes_arguments=True)


def row_shards(rows: int) -> int:
    """Devices to split a leading axis of ``rows`` independent rows over (``shards`` of
    ``memoised_program``): all local devices when there are several and their number
    divides ``rows``, else 1 (``ladrc_jax.xla_options.host_devices`` makes CPU devices)."""
    n = jax.local_device_count()
    return n if n > 1 and rows % n == 0 else 1


def clear() -> None:
    """Forget every memoised function."""
    _ENTRIES.clear()


def chunked_map(
    fn: Callable,
    rows,
    chunk: int,
    put: Callable | None = None,
    on_chunk: Callable[[int], None] | None = None,
):
    """``fn`` over the leading axis of ``rows`` in chunks of exactly ``chunk`` rows.

    The last chunk is padded with copies of the last row (valid values) and the padding is
    dropped from the outputs, so ``fn`` sees one shape and compiles once.

    Parameters
    ----------
    fn : function of a (chunk, ...) array returning a pytree of (chunk, ...) arrays.
    rows : (n, ...) numpy array, n >= 1.
    chunk : rows per call, >= 1.
    put : ``put(host_chunk) -> device array`` (default ``jnp.asarray``), e.g. a sharded
        placement.
    on_chunk : called with the number of real rows after each chunk (progress bars).

    Returns
    -------
    The pytree of ``fn``'s outputs, (n, ...) numpy arrays.
    """
    rows = np.asarray(rows)
    put = jnp.asarray if put is None else put
    parts = []
    for lo in range(0, rows.shape[0], chunk):
        part = rows[lo : lo + chunk]
        m = part.shape[0]
        if m < chunk:
            part = np.concatenate([part, np.repeat(part[-1:], chunk - m, axis=0)])
        out = fn(put(part))
        parts.append(jax.tree_util.tree_map(lambda a, m=m: np.asarray(a)[:m], out))
        if on_chunk is not None:
            on_chunk(m)
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)
