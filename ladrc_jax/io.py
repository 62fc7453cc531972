"""Atomic file output: nothing half-written is ever left on disk."""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ladrc_jax.errors import InputError


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "w") -> Path:
    """Call ``write(fileobj)`` on a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def prepare_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Create the directory ``path`` (with its parents) and check that a file can be written
    in it, before any computation; ``InputError`` naming ``option``, the path and the
    system's reason otherwise (a file in the way, a read-only or virtual file system)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", suffix=".tmp", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"argument {option}: {str(path)!r} is not a writable directory"
                         f" ({reason})") from None
    return path


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats by None (strict JSON has no inf / NaN); numpy to Python."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "tolist"):
        return json_safe(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def text_value(v: Any, spec: str = "") -> str:
    """A value as the text tables print it, in the JSON convention: ``true`` / ``false``
    for booleans and ``—`` where the JSON has ``null`` (None, inf, NaN)."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if v is None or (isinstance(v, (float, np.floating)) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented strict JSON, atomically."""
    text = json.dumps(json_safe(obj), indent=2, allow_nan=False)
    return atomic_write(path, lambda f: f.write(text + "\n"))


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save a matplotlib figure atomically as PNG with a 256-colour palette: line plots have
    few colours, so it looks the same at about a third of the size."""
    from PIL import Image  # a dependency of matplotlib

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    buf.seek(0)
    image = Image.open(buf).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    return atomic_write(path, lambda f: image.save(f, format="PNG", optimize=True), mode="wb")
