"""Compiled functions kept between calls, keyed by the values of what they close over, and
the one padded, chunked map that every batch evaluation uses.

``memoised(tag, inputs, build)`` returns ``build()``, computed once per distinct value of
``inputs``: two objectives built alike share their compiled programs, and an object that is
garbage-collected and replaced at the same address cannot be mistaken for its predecessor.
Values are digested by ``value_key`` (arrays by dtype, shape and bytes; dataclasses and
NamedTuples field by field); opaque callables, which have no value, count by identity and
are kept alive with the entry.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["value_key", "memoised", "clear", "chunked_map", "MAX_ENTRIES"]

MAX_ENTRIES = 16
_ENTRIES: dict = {}


def _feed(h, x, alive: list) -> None:
    if x is None or isinstance(x, (bool, int, float, str, bytes, complex)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
    elif isinstance(x, (np.ndarray, np.generic, jax.Array)):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)  # typed PRNG keys have no numpy form
        a = np.asarray(x)
        h.update(f"array{a.dtype}{a.shape};".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(f"{type(x).__qualname__}(".encode())
        for f in dataclasses.fields(x):
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(x, f.name), alive)
        h.update(b")")
    elif isinstance(x, (tuple, list)):
        h.update(f"{type(x).__qualname__}[".encode())
        for v in x:
            _feed(h, v, alive)
        h.update(b"]")
    elif isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x, key=repr):
            _feed(h, k, alive)
            _feed(h, x[k], alive)
        h.update(b"}")
    elif isinstance(x, jax.sharding.Sharding):  # hashable values with a descriptive repr
        h.update(f"{type(x).__qualname__}:{x!r};".encode())
    else:  # a function or another object without a value: its identity, kept alive
        alive.append(x)
        h.update(f"{type(x).__qualname__}@{id(x)};".encode())


def value_key(x) -> str:
    """A digest of the value of ``x`` (nested dataclasses, tuples, dicts, arrays, scalars)."""
    h = hashlib.sha1()
    _feed(h, x, [])
    return h.hexdigest()


def memoised(tag: str, inputs: Any, build: Callable[[], Any]):
    """``build()``, computed once per ``(tag, value of inputs)`` (at most ``MAX_ENTRIES``
    kept; the table is emptied when full)."""
    h, alive = hashlib.sha1(), []
    _feed(h, (tag, inputs), alive)
    key = h.hexdigest()
    if key not in _ENTRIES:
        if len(_ENTRIES) >= MAX_ENTRIES:
            _ENTRIES.clear()
        _ENTRIES[key] = (alive, build())
    return _ENTRIES[key][1]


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
