"""Values that a stored program takes as arguments instead of as constants.

A number that a traced function closes over (a loop constraint's limit) is folded into the
traced program as a constant, so every value of it is another program to trace and compile.
Wrapped as ``Argument(value)`` it is passed to the program at each call instead, and every
value shares one compiled program (``tuning.cache.memoised_program``): ``ladrc-jax tune
--min-phase-margin 50`` after a run at 45 reuses that run's programs.

Two digests (``ladrc_jax.value_cache.digest``): by value (the default: results kept on disk,
compiled functions that fold it in) and with an argument list, where an ``Argument`` counts
only by its position among the distinct ones met (in traversal order), its shape and dtype:
the key of a program that takes them as arguments.

Inside the traced function, ``arg.get()`` returns the program's argument (``bound``);
anywhere else, its value as an array (a float value in the default float dtype, an integer
one in its own). Code that reads the value must use ``get()``: reading ``arg.value`` in a
traced function would fold in one value for a program that every value shares.

``arguments(tree)`` wraps every array of a pytree (an objective's arm, reference and
scenario set), ``values(tree)`` reads them back with ``get()``; a traced leaf (an objective
built inside ``jit`` or ``grad``, differentiated with respect to its arm) is kept as it is.
"""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Argument", "bound", "arguments", "values"]

# id(Argument) -> its value in the program being traced; None: none bound (never mutated)
_BOUND: contextvars.ContextVar = contextvars.ContextVar("ladrc_jax_program_args", default=None)


class Argument:
    """A float or integer (or an array of them) that a program takes as an argument (module
    docstring).

    Attributes
    ----------
    value : numpy array (any shape), read-only: float64 for a float (or bool) value, the
        value's own dtype for an integer one (a uint32 PRNG key stays uint32).
    """

    __slots__ = ("value",)

    def __init__(self, value):
        v = np.array(value)
        v = np.array(v, dtype=v.dtype if np.issubdtype(v.dtype, np.integer) else np.float64)
        v.flags.writeable = False
        object.__setattr__(self, "value", v)

    def __setattr__(self, name, value):
        raise AttributeError("Argument is immutable")

    def __reduce__(self):  # pickle and copy.deepcopy: a new Argument of the same value
        return Argument, (self.value,)

    def get(self):
        """The bound argument inside the traced program (``bound``), else the value as an
        array (floats in the default float dtype, integers in their own)."""
        v = (_BOUND.get() or {}).get(id(self))
        if v is not None:
            return v
        integer = np.issubdtype(self.value.dtype, np.integer)
        # converted on the host and transferred: no conversion program to compile or load
        return jax.device_put(self.value.astype(self.value.dtype if integer
                                                else jnp.result_type(float)))

    def __repr__(self) -> str:
        return f"Argument({self.value.tolist()!r})"


@contextlib.contextmanager
def bound(args, values):
    """Within the block, ``args[i].get()`` returns ``values[i]`` (tracing a program that
    takes them)."""
    if len(args) != len(values):
        raise ValueError(f"bound: {len(args)} arguments, {len(values)} values")
    token = _BOUND.set({**(_BOUND.get() or {}),
                        **{id(a): v for a, v in zip(args, values, strict=True)}})
    try:
        yield
    finally:
        _BOUND.reset(token)


def arguments(tree):
    """``tree`` with every leaf an ``Argument`` of its value (leaves that are Arguments
    already, and traced leaves, kept as they are)."""
    def wrap(x):
        return x if isinstance(x, (Argument, jax.core.Tracer)) else Argument(x)
    return jax.tree_util.tree_map(wrap, tree)


def values(tree):
    """``tree`` with every ``Argument`` leaf replaced by ``get()`` (other leaves kept): the
    program's arguments while it is traced (``bound``), the values anywhere else."""
    return jax.tree_util.tree_map(lambda x: x.get() if isinstance(x, Argument) else x, tree)
