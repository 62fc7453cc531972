"""Checkpoints of an optimisation run: one ``.npz`` file, written atomically.

A checkpoint holds named numpy arrays plus a JSON ``meta`` dict (stored as a 0-d string
array). It is written to a temporary file beside the target, flushed, fsynced and renamed into
place (``ladrc_jax.io.atomic_write``), so an interrupted run leaves either the previous
complete checkpoint or the new one, never a half-written file. Arrays round-trip bitwise,
which is what lets a resumed run reproduce an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import zipfile
from pathlib import Path

import jax
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.io import atomic_write, json_safe

FORMAT = "ladrc-jax-tune-checkpoint"
VERSION = 2  # 2: "version" key, validated run state (tuning.run_state.check_state)


class CheckpointError(InputError):
    """A checkpoint file that cannot be used; the message says why and what to do."""

    def __init__(self, path, why: str):
        super().__init__(f"checkpoint {path} is unusable: {why}; remove it or run without"
                         " --resume")
        self.path, self.why = str(path), why


def save_checkpoint(path: str | os.PathLike, arrays: dict, meta: dict) -> Path:
    """Write ``arrays`` ({name: array}) and ``meta`` (JSON-able dict) to ``path`` atomically."""
    for name in arrays:
        if name.startswith("__"):
            raise InputError(f"checkpoint array name {name!r} is not allowed (reserved prefix)")
    buf = io.BytesIO()
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    header = {"format": FORMAT, "version": VERSION, **meta}
    payload["__meta__"] = np.asarray(json.dumps(json_safe(header), allow_nan=False))
    np.savez(buf, **payload)
    data = buf.getvalue()
    return atomic_write(path, lambda f: f.write(data), mode="wb")


def load_checkpoint(path: str | os.PathLike) -> tuple[dict, dict]:
    """Read a checkpoint written by ``save_checkpoint``.

    Returns
    -------
    (arrays, meta). ``CheckpointError`` if the file cannot be read, is not a checkpoint or
    has another format version; the arrays' contents are checked by the reader of the state
    (``tuning.run_state.check_state``).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise CheckpointError(path, f"cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(arrays, dict) or "__meta__" not in arrays:
        raise CheckpointError(path, "not a tuning checkpoint (no metadata)")
    try:
        meta = json.loads(str(arrays.pop("__meta__")))
    except json.JSONDecodeError as exc:
        raise CheckpointError(path, f"its metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise CheckpointError(path, f"format {got!r}; expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise CheckpointError(path, f"format version {meta.get('version')!r}; this ladrc-jax"
                              f" reads version {VERSION}")
    return arrays, meta


def stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Temporary files an interrupted ``save_checkpoint`` of ``path`` may have left (a
    SIGKILL between writing and renaming): ``.NAME.*.tmp`` beside it."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    return sorted(path.parent.glob(f".{path.name}.*.tmp"))


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete ``stale_temporaries(path)`` (one run writes a checkpoint at a time); returns
    them."""
    gone = stale_temporaries(path)
    for p in gone:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    return gone


class Terminated(KeyboardInterrupt):
    """SIGTERM (or another signal) received; handled like Ctrl-C so that the state is saved."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum


_RECEIVED: list[int] = []  # signals interrupt_on's handler took within the open block


@contextlib.contextmanager
def interrupt_on(*signums: int):
    """Within the block, the given signals (default SIGTERM) raise ``Terminated``, so a run
    that saves its state on Ctrl-C does so on them too. Only in the main thread. A signal
    this process ignores (a shell starts a background job with SIGINT ignored) is left
    ignored, as Python leaves it.

    Python drops an exception raised while it runs a ``__del__`` method or a weakref
    callback (it prints "Exception ignored" and goes on), and a signal's handler runs
    wherever the interpreter happens to be, so a signal can be lost that way;
    ``raise_if_interrupted()`` raises it again."""
    signums = signums or (signal.SIGTERM,)

    def handler(signum, frame):
        _RECEIVED.append(signum)
        raise Terminated(signum)

    old = {}
    try:
        for s in signums:
            if signal.getsignal(s) is not signal.SIG_IGN:  # ignored by the parent: stays so
                old[s] = signal.signal(s, handler)
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _RECEIVED.clear()


def raise_if_interrupted() -> None:
    """``Terminated`` for a signal that ``interrupt_on``'s block received and whose exception
    was dropped; nothing otherwise. A run calls it where an interrupt may end it (each stage,
    each iteration): a signal whose exception did propagate has ended the run already."""
    if _RECEIVED:
        raise Terminated(_RECEIVED[-1])


def flatten_tree(prefix: str, tree) -> dict:
    """{prefix + index: leaf} for the leaves of a pytree (e.g. an optax state)."""
    return {f"{prefix}{i}": np.asarray(x) for i, x in enumerate(jax.tree_util.tree_leaves(tree))}


def unflatten_tree(prefix: str, arrays: dict, template):
    """Rebuild a pytree with the structure of ``template`` from ``flatten_tree`` output.

    ValueError when the number, shapes or dtypes of the leaves do not match the template.
    """
    leaves, treedef = jax.tree_util.tree_flatten(template)
    got = [arrays.get(f"{prefix}{i}") for i in range(len(leaves))]
    extra = [k for k in arrays if k.startswith(prefix) and not k[len(prefix):].isdigit()]
    n_saved = sum(1 for k in arrays if k.startswith(prefix) and k[len(prefix):].isdigit())
    if n_saved != len(leaves) or extra or any(g is None for g in got):
        raise InputError(f"checkpoint state {prefix!r} has {n_saved} arrays; this run's"
                         f" optimiser state has {len(leaves)} (different optimiser?)")
    for i, (g, t) in enumerate(zip(got, leaves, strict=True)):
        if np.shape(g) != np.shape(t) or np.asarray(g).dtype != np.asarray(t).dtype:
            raise InputError(f"checkpoint state {prefix}{i}: shape {np.shape(g)} dtype"
                             f" {np.asarray(g).dtype} does not match this run's"
                             f" {np.shape(t)} {np.asarray(t).dtype}")
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(g) for g in got])
