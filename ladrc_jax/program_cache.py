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

Loading ahead. ``call.prefetch(*args)`` (arrays or ``jax.ShapeDtypeStruct`` s) compiles, or
reads from the compilation cache, the program for those shapes before any call, and the
first call then finds it compiled; ``load_ahead([(call, args), ...])`` does that for several
programs at once in threads, since reading and deserialising an executable runs outside
Python's lock (the tuning iteration's three programs: ``tuning.fit.compile_step``).

The digest covers the value of ``inputs`` (which must determine what ``fn`` computes: the
objective, the parameterisation, the optimiser's settings), the arguments' tree, shapes and
dtypes, the backend, and what ``ladrc_jax.value_cache`` digests (package sources, JAX
version, default float dtype). Inputs holding an object without a value (a function, a
user's optax transformation) give no digest, and ``cached_jit`` is ``jax.jit(fn)``. With
``takes_arguments``, the ``ladrc_jax.program_args.Argument`` s in ``inputs`` count by
position, shape and dtype only: ``fn`` takes their values as its first argument, so one
stored program serves every value (``tuning.cache.memoised_program`` builds such calls).

Policy: the files live in the value cache's directory (``ladrc_jax.value_cache``; on with
the command line's compilation cache, off with ``LADRC_JAX_CACHE=0``). A file that cannot
be read or deserialised is traced again and replaced; one that cannot be written leaves the
run as it is; a function that ``jax.export`` cannot store (a host callback, a custom call
without a stable ABI) is ``jax.jit(fn)``.

Shards. With ``shards=d`` (d > 1) every argument and result is split along its leading axis
over the first d local devices (``jax.shard_map`` over a one-axis mesh, ``SHARD_AXIS``):
each device runs the program for its 1/d of the leading axis, and the stored program is the
one for that shard's shapes, so it is the same file as an unsharded call with those shapes.
Each row of the leading axis must be computed independently of the others (a vmapped
function); the leading axis of every argument must divide by d.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import jax

from ladrc_jax.io import atomic_write
from ladrc_jax.value_cache import file_key, value_cache_dir

__all__ = ["cached_jit", "load_ahead", "LEAF", "SHARD_AXIS"]

SUFFIX = ".jaxexport"
LEAF = jax.tree_util.tree_structure(0)  # the output tree of a function returning one array
SHARD_AXIS = "rows"  # the mesh axis of a sharded call


def cached_jit(tag: str, inputs, fn: Callable, out_tree, shards: int = 1,
               takes_arguments: bool = False) -> Callable:
    """``jax.jit(fn)``, its program read from or written to disk (module docstring).

    Parameters
    ----------
    tag : file name prefix (letters, digits, ``-``, ``_``; spaces become ``-``).
    inputs : values that determine ``fn`` (digested with the arguments' shapes).
    fn : the function of positional pytree arguments.
    out_tree : the ``PyTreeDef`` of ``fn(*args)``, or ``out_tree(args)`` giving it (a stored
        program returns flat leaves; this rebuilds its output without tracing ``fn``);
        ``LEAF`` for a function returning one array.
    shards : devices to split the leading axis over (module docstring); 1: one device.
    takes_arguments : ``fn``'s first argument is the tuple of the values of the
        ``ladrc_jax.program_args.Argument`` s in ``inputs`` (in the order ``digest`` meets
        them), which the file key then counts by position, not by value; with ``shards``,
        every device gets all of it (the other arguments are split). A callable
        ``out_tree`` is then given the arguments after it.
    """
    if isinstance(out_tree, jax.tree_util.PyTreeDef):
        out_tree = (lambda tree: lambda args: tree)(out_tree)
    if takes_arguments:  # ``out_tree`` is told of the arguments after the values
        out_tree = (lambda tree_of: lambda args: tree_of(args[1:]))(out_tree)
    mesh = _mesh(shards)
    jitted: dict = {}  # number of positional arguments -> jax.jit of fn
    programs: dict = {}

    def entry(args):
        leaves, tree = jax.tree_util.tree_flatten(args)
        whole = len(jax.tree_util.tree_leaves(args[0])) if takes_arguments else 0
        _check_divides(leaves[whole:], shards)
        sig = (str(tree), tuple((_shard_shape(x, shards if i >= whole else 1),
                                 str(jax.numpy.result_type(x))) for i, x in enumerate(leaves)))
        if sig not in programs:
            programs[sig] = _program(tag, inputs, fn, out_tree, args, sig, mesh,
                                     takes_arguments, whole)
        return leaves, programs[sig]

    def call(*args):
        leaves, program = entry(args)
        if program is None:
            if len(args) not in jitted:
                jitted[len(args)] = (jax.jit(fn) if mesh is None else _jit_over(
                    mesh, fn, len(args), 1 if takes_arguments else 0))
            return jitted[len(args)](*args)
        return jax.tree_util.tree_unflatten(out_tree(args), program(*leaves))

    def prefetch(*args):
        """Compile (or read from the compilation cache) the program for arguments of these
        shapes and dtypes (arrays or ``jax.ShapeDtypeStruct``) now, so that the first call
        finds it compiled (a jit with its placement given keeps what ``lower().compile()``
        made); ``load_ahead`` runs several at once. Nothing for a program kept as
        ``jax.jit(fn)`` or one over several devices."""
        leaves, program = entry(args)
        if program is not None and mesh is None:
            program.lower(*leaves).compile()

    call.prefetch = prefetch
    return call


def load_ahead(calls) -> None:
    """``prefetch`` each ``(call, args)`` of ``calls`` (``cached_jit`` calls; others are
    skipped), all at once in threads: reading and deserialising a compiled program from the
    compilation cache runs outside Python's lock, so the programs of a step load side by side
    and each one's reading overlaps the others' lowering (the tuning iteration's three, warm:
    a median of 0.70 s against 0.80 s one after another). Returns when all are loaded; an
    error of one is raised."""
    calls = [(c, a) for c, a in calls if hasattr(c, "prefetch")]
    if len(calls) < 2:
        for c, a in calls:
            c.prefetch(*a)
        return
    with ThreadPoolExecutor(len(calls)) as pool:
        for done in [pool.submit(c.prefetch, *a) for c, a in calls]:
            done.result()


def _mesh(shards: int):
    """The one-axis mesh of the first ``shards`` local devices; None for one."""
    if shards == 1:
        return None
    if not (isinstance(shards, int) and 1 <= shards <= jax.local_device_count()):
        raise ValueError(f"shards={shards!r}: expected 1 .. {jax.local_device_count()}"
                         " (the local devices)")
    return jax.sharding.Mesh(jax.local_devices()[:shards], (SHARD_AXIS,))


def _jit_over(mesh, fn, n_args: int, whole: int = 0):
    """``jax.jit`` of ``fn`` (``n_args`` positional arguments) run on every device of
    ``mesh`` on its block of every leading axis, but for the first ``whole`` arguments,
    which every device gets entire; arguments and results are placed that way.

    Every argument is put in its place before the call: an array fresh from numpy has no
    sharding in its type and one returned by the last call has the mesh's, and the two
    would be two programs to trace and compile (an iteration's inputs mix both, so a
    loop fed with its own outputs would compile its step three times)."""
    rows, every = jax.sharding.PartitionSpec(SHARD_AXIS), jax.sharding.PartitionSpec()
    specs = tuple(every if i < whole else rows for i in range(n_args))
    split = jax.sharding.NamedSharding(mesh, rows)
    placed = tuple(jax.sharding.NamedSharding(mesh, s) for s in specs)
    body = jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=rows, check_vma=False)
    jitted = jax.jit(body, in_shardings=placed, out_shardings=split)

    def call(*args):
        return jitted(*map(jax.device_put, args, placed))

    return call


def _check_divides(leaves, shards: int) -> None:
    if shards > 1:
        for x in leaves:
            if jax.numpy.ndim(x) == 0 or jax.numpy.shape(x)[0] % shards:
                raise ValueError(f"cached_jit: an argument of shape {jax.numpy.shape(x)}"
                                 f" cannot be split over {shards} devices along its first axis")


def _shard_shape(x, shards: int) -> tuple:
    shape = tuple(jax.numpy.shape(x))
    return shape if shards == 1 else (shape[0] // shards,) + shape[1:]


def _program(tag, inputs, fn, out_tree, args, sig, mesh=None, takes_arguments=False,
             whole: int = 0):
    """The jitted call of the stored or newly exported program (on every device of
    ``mesh``, when given, on its shard of the arguments but the first ``whole`` leaves);
    None when not cacheable."""
    directory = value_cache_dir()
    key = None if directory is None else file_key(
        tag, (inputs, sig, jax.default_backend()), [] if takes_arguments else None)
    if key is None:
        return None
    path = directory / f"{tag.replace(' ', '-')}-{key}{SUFFIX}"
    exported = _read(path)
    if exported is None:
        try:
            exported = _export(fn, out_tree, args, 1 if mesh is None else mesh.size, whole)
            data = exported.serialize()
        except (ValueError, NotImplementedError):  # a program jax.export cannot store (host
            return None  # callbacks, custom calls without a stable ABI): plain jax.jit
        try:
            atomic_write(path, lambda f: f.write(data), mode="wb")
        except OSError:  # a full or read-only disk: the program is still good
            pass
    if mesh is not None:
        return _jit_over(mesh, exported.call, len(sig[1]), whole)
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


def _export(fn, out_tree, args, shards: int = 1, whole: int = 0):
    leaves, tree = jax.tree_util.tree_flatten(args)
    want = out_tree(args)

    def flat(*xs):
        out = fn(*jax.tree_util.tree_unflatten(tree, xs))
        got, structure = jax.tree_util.tree_flatten(out)
        if structure != want:
            raise TypeError(f"cached_jit: fn returned {structure}, out_tree said {want}")
        return got

    specs = [jax.ShapeDtypeStruct(_shard_shape(x, shards if i >= whole else 1),
                                  jax.numpy.result_type(x)) for i, x in enumerate(leaves)]
    return jax.export.export(jax.jit(flat))(*specs)
