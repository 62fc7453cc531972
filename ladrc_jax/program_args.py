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
anywhere else, its value as an array of the default float dtype. Code that reads the value
must use ``get()``: reading ``arg.value`` in a traced function would fold in one value for
a program that every value shares.
"""

from __future__ import annotations

import contextlib
import contextvars

import jax.numpy as jnp
import numpy as np

__all__ = ["Argument", "bound"]

# id(Argument) -> its value in the program being traced; None: none bound (never mutated)
_BOUND: contextvars.ContextVar = contextvars.ContextVar("ladrc_jax_program_args", default=None)


class Argument:
    """A float (or float array) that a program takes as an argument (module docstring).

    Attributes
    ----------
    value : numpy float64 array (any shape), read-only.
    """

    __slots__ = ("value",)

    def __init__(self, value):
        v = np.array(value, dtype=np.float64)
        v.flags.writeable = False
        object.__setattr__(self, "value", v)

    def __setattr__(self, name, value):
        raise AttributeError("Argument is immutable")

    def __reduce__(self):  # pickle and copy.deepcopy: a new Argument of the same value
        return Argument, (self.value,)

    def get(self):
        """The bound argument inside the traced program (``bound``), else the value as an
        array of the default float dtype."""
        v = (_BOUND.get() or {}).get(id(self))
        return jnp.asarray(self.value, jnp.result_type(float)) if v is None else v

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
