"""Traced programs kept on disk between processes (``jax.export``).

JAX's persistent compilation cache (``ladrc_jax.compile_cache``) keeps compiled executables,
but every process still traces and lowers a program before the cache is consulted: for the
tuning iteration (the gradient of five rollouts and of the loop margins at 36
envelope points) that is 1.5-3.5 s of every ``ladrc-jax tune``. ``cached_jit(tag, inputs,
fn, out_tree)`` returns a callable used like ``jax.jit(fn)``. On its first call with
arguments of given shapes and dtypes it reads ``DIR/<tag>-<digest>.jaxexport`` and calls
the program stored there; when there is none, it exports ``fn`` (the one trace and lowering
that ``jax.jit`` would do), writes the file and calls that. Both ways run the same
exported program, so a run reads the same numbers whether its program was traced in this
process or an earlier one.

The digest covers the value of ``inputs`` (which must determine what ``fn`` computes: the
objective, the parameterisation, the optimiser's settings), the arguments' tree, shapes and
dtypes, the backend, and what ``ladrc_jax.value_cache`` digests (package sources, JAX
version, default float dtype). Inputs holding an object without a value (a function, a
user's optax transformation) give no digest, and ``cached_jit`` is ``jax.jit(fn)``.

Policy: the files live in the value cache's directory (``ladrc_jax.value_cache``; on with
the command line's compilation cache, off with ``LADRC_JAX_CACHE=0``). A file that cannot
be read or deserialised is traced again and replaced; one that cannot be written leaves the
run as it is; a function that ``jax.export`` cannot store (a host callback, a custom call
without a stable ABI) is ``jax.jit(fn)``.
"""

from __future__ import annotations

from typing import Callable

import jax

from ladrc_jax.io import atomic_write
from ladrc_jax.value_cache import file_key, value_cache_dir

__all__ = ["cached_jit", "LEAF"]

SUFFIX = ".jaxexport"
LEAF = jax.tree_util.tree_structure(0)  # the output tree of a function returning one array


def cached_jit(tag: str, inputs, fn: Callable, out_tree) -> Callable:
    """``jax.jit(fn)``, its program read from or written to disk (module docstring).

    Parameters
    ----------
    tag : file name prefix (letters, digits, ``-``, ``_``; spaces become ``-``).
    inputs : values that determine ``fn`` (digested with the arguments' shapes).
    fn : the function of positional pytree arguments.
    out_tree : the ``PyTreeDef`` of ``fn(*args)``, or ``out_tree(args)`` giving it (a stored
        program returns flat leaves; this rebuilds its output without tracing ``fn``);
        ``LEAF`` for a function returning one array.
    """
    if isinstance(out_tree, jax.tree_util.PyTreeDef):
        out_tree = (lambda tree: lambda args: tree)(out_tree)
    jitted = jax.jit(fn)
    programs: dict = {}

    def call(*args):
        leaves, tree = jax.tree_util.tree_flatten(args)
        sig = (str(tree), tuple((jax.numpy.shape(x), str(jax.numpy.result_type(x)))
                                for x in leaves))
        if sig not in programs:
            programs[sig] = _program(tag, inputs, fn, out_tree, args, sig)
        program = programs[sig]
        if program is None:
            return jitted(*args)
        return jax.tree_util.tree_unflatten(out_tree(args), program(*leaves))

    return call


def _program(tag, inputs, fn, out_tree, args, sig):
    """The jitted call of the stored or newly exported program; None when not cacheable."""
    directory = value_cache_dir()
    key = None if directory is None else file_key(
        tag, (inputs, sig, jax.default_backend()))
    if key is None:
        return None
    path = directory / f"{tag.replace(' ', '-')}-{key}{SUFFIX}"
    exported = _read(path)
    if exported is None:
        try:
            exported = _export(fn, out_tree, args)
            data = exported.serialize()
        except (ValueError, NotImplementedError):  # a program jax.export cannot store (host
            return None  # callbacks, custom calls without a stable ABI): plain jax.jit
        try:
            atomic_write(path, lambda f: f.write(data), mode="wb")
        except OSError:  # a full or read-only disk: the program is still good
            pass
    # one placement for every call: arguments fresh from numpy (uncommitted) and outputs of
    # the last call (committed to the device) would otherwise be two programs to compile
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    return jax.jit(exported.call, in_shardings=device, out_shardings=device)


def _read(path):
    """The program in ``path``; None when missing or unreadable (a damaged flatbuffer can
    fail with any error of the decoder, so every one means: trace again)."""
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # noqa: BLE001
        return None


def _export(fn, out_tree, args):
    leaves, tree = jax.tree_util.tree_flatten(args)
    want = out_tree(args)

    def flat(*xs):
        out = fn(*jax.tree_util.tree_unflatten(tree, xs))
        got, structure = jax.tree_util.tree_flatten(out)
        if structure != want:
            raise TypeError(f"cached_jit: fn returned {structure}, out_tree said {want}")
        return got

    specs = [jax.ShapeDtypeStruct(jax.numpy.shape(x), jax.numpy.result_type(x))
             for x in leaves]
    return jax.export.export(jax.jit(flat))(*specs)
