"""Results of deterministic setup steps kept on disk between processes.

Before its first iteration a tuning run recomputes values that depend only on its settings:
the joint reference of the plan (CLIK, ``octagon_reference``), the operating envelope's
input gains (``ladrc_jax.margins.envelope``: some twenty operations, each a program to trace
and look up in a fresh process) and the start moved into the feasible set of the loop
constraints (``tuning.constraints.restore``: a few hundred margin steps, and the tracing of
their programs, which JAX's compilation cache does not keep).
``cached(tag, inputs, build, kind)`` keeps such a result, a NamedTuple of arrays, in
``DIR/<tag>-<digest>.npz`` and returns it bit-identical on the next run.

The digest covers the values of ``inputs`` (``value_key``: arrays by dtype,
shape and bytes), every source file of the ``ladrc_jax`` and ``tuning`` packages, JAX's
version and the default float dtype, so an edited library or another precision never reads
an old result.

Policy: off until ``enable_value_cache(DIR)``; the command line turns it on with the
compilation cache (``ladrc_jax.compile_cache``: ``DIR`` is the subdirectory ``values`` of its
directory, and ``LADRC_JAX_CACHE=0`` turns both off). Files are written atomically (a
temporary file renamed into place); one that cannot be read or does not match ``kind`` is
built again and replaced. The directory can be deleted at any time.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.io import atomic_write
from ladrc_jax.program_args import Argument

__all__ = ["feed_value", "digest", "value_key", "file_key", "enable_value_cache",
           "disable_value_cache", "value_cache_dir", "cached", "source_digest"]

_STATE: dict = {"dir": None, "source": None}
_PACKAGES = ("ladrc_jax", "tuning")


def enable_value_cache(path) -> Path:
    """Keep ``cached`` results in ``path`` (made if missing). Returns the directory."""
    path = Path(path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    _STATE["dir"] = path
    return path


def disable_value_cache() -> None:
    """Stop reading and writing cached results (``cached`` then always builds)."""
    _STATE["dir"] = None


def value_cache_dir() -> Path | None:
    """The directory in use, or None when the cache is off."""
    return _STATE["dir"]


def source_digest() -> str:
    """SHA-1 of every ``.py`` file of the ``ladrc_jax`` and ``tuning`` packages (path and
    bytes, sorted by path); computed once per process."""
    if _STATE["source"] is None:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha1()
        for pkg in _PACKAGES:
            for f in sorted((root / pkg).rglob("*.py")):
                h.update(str(f.relative_to(root)).encode())
                h.update(f.read_bytes())
        _STATE["source"] = h.hexdigest()
    return _STATE["source"]


def feed_value(h, x, alive: list, args: list | None = None) -> None:
    """Feed the value of ``x`` to the hash ``h``; objects without a value (functions) count
    by identity and are appended to ``alive`` (keep them alive while the digest is used).
    With a list ``args``, each ``ladrc_jax.program_args.Argument`` counts by its position
    among the distinct ones met (appended to ``args``), shape and dtype, not by its value.
    A dataclass field with ``metadata={"digest": False}`` is left out (another field holds
    its value, e.g. ``tuning.objective.Objective.arrays``)."""
    if x is None or isinstance(x, (bool, int, float, str, bytes, complex)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
    elif isinstance(x, Argument):
        if args is None:
            feed_value(h, x.value, alive)
        else:
            i = next((i for i, a in enumerate(args) if a is x), None)
            if i is None:
                i = len(args)
                args.append(x)
            h.update(f"argument{i}{x.value.dtype}{x.value.shape};".encode())
    elif isinstance(x, (np.ndarray, np.generic, jax.Array)):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)  # typed PRNG keys have no numpy form
        a = np.asarray(x)
        h.update(f"array{a.dtype}{a.shape};".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(f"{type(x).__qualname__}(".encode())
        for f in dataclasses.fields(x):
            if f.metadata.get("digest", True) is False:  # another field stands for it
                continue
            h.update(f"{f.name}=".encode())
            feed_value(h, getattr(x, f.name), alive, args)
        h.update(b")")
    elif isinstance(x, (tuple, list)):
        h.update(f"{type(x).__qualname__}[".encode())
        for v in x:
            feed_value(h, v, alive, args)
        h.update(b"]")
    elif isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x, key=repr):
            feed_value(h, k, alive, args)
            feed_value(h, x[k], alive, args)
        h.update(b"}")
    elif isinstance(x, jax.sharding.Sharding):  # hashable values with a descriptive repr
        h.update(f"{type(x).__qualname__}:{x!r};".encode())
    else:  # a function or another object without a value: its identity, kept alive
        alive.append(x)
        h.update(f"{type(x).__qualname__}@{id(x)};".encode())


def digest(x, args: list | None = None) -> tuple[str, list]:
    """(SHA-1 hex digest of the value of ``x``, the objects without a value that it counted
    by identity: keep them alive while the digest is in use). ``args``: count each
    ``Argument`` by position instead of value, appending the distinct ones (``feed_value``)."""
    h, alive = hashlib.sha1(), []
    feed_value(h, x, alive, args)
    return h.hexdigest(), alive


def value_key(x) -> str:
    """A digest of the value of ``x`` (nested dataclasses, tuples, dicts, arrays, scalars)."""
    return digest(x)[0]


def file_key(tag: str, inputs, args: list | None = None) -> str | None:
    """The file key of ``inputs``, or None when they hold an object without a value (a
    function): its identity differs between processes, so no file could be found again.
    ``args``: as in ``digest`` (the key of a program taking the ``Argument`` s)."""
    key, alive = digest((tag, inputs, source_digest(), jax.__version__,
                         str(jnp.result_type(float))), args)
    return None if alive else key


def _load(path: Path, kind):
    try:
        with np.load(path, allow_pickle=False) as z:
            if sorted(z.files) != sorted(kind._fields):
                return None
            # transferred as they are (jnp.asarray would compile a copy per array)
            return kind(*(jax.device_put(z[f]) for f in kind._fields))
    except (OSError, ValueError, KeyError):
        return None


def cached(tag: str, inputs, build: Callable, kind):
    """``build()``, a ``kind`` (NamedTuple of arrays), read from the cache when an earlier
    process built it from the same ``inputs`` (module docstring); ``build()`` itself when
    the cache is off. An exception of ``build`` stores nothing."""
    directory = _STATE["dir"]
    key = None if directory is None else file_key(tag, inputs)
    if key is None:
        return build()
    path = directory / f"{tag}-{key}.npz"
    value = _load(path, kind)  # None when missing, damaged or of another kind
    if value is not None:
        return value
    value = build()
    if not isinstance(value, kind):
        raise TypeError(f"cached({tag!r}): build() returned {type(value).__name__}, not"
                        f" {kind.__name__}")
    arrays = {k: np.asarray(v) for k, v in value._asdict().items()}
    try:
        atomic_write(path, lambda f: np.savez(f, **arrays), mode="wb")
    except OSError:  # a full or read-only disk: the result is still good
        pass
    return value
