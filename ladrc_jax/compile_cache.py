"""JAX's persistent compilation cache: compiled programs kept on disk between processes.

A process that compiles a program already compiled by an earlier one (same program, JAX
version, device and XLA options) loads it from the cache directory instead of compiling it
again: the second ``ladrc-jax tune`` with the same settings starts iterating after a fraction
of the compile time of the first.

Policy:

- The command line (``ladrc_jax.cli.main``) turns the cache on by default, in
  ``default_cache_dir()``: ``$XDG_CACHE_HOME/ladrc_jax/jax``, or ``~/.cache/ladrc_jax/jax``.
  ``LADRC_JAX_CACHE=0`` turns it off; ``LADRC_JAX_CACHE=DIR`` puts it in DIR; a cache directory
  set through JAX's own ``JAX_COMPILATION_CACHE_DIR`` is used as it is.
- Importing the library writes nothing: call ``enable_compilation_cache()`` to use the cache
  from Python, or ``cli_compilation_cache()`` for the command line's choice and everything it
  keeps (below), as the notebooks do.

The command line also keeps the results of deterministic setup steps (the plan's reference,
the feasible start) and the traced programs of the tuning run (``ladrc_jax.program_cache``:
what this cache cannot keep, since tracing precedes its lookup) in its subdirectory
``values`` (``ladrc_jax.value_cache``); the same opt-out turns them off.

The directory grows with every distinct program (a few kB to a few MB each; the default
``tune`` writes about 230 files, 7 MB); it can be deleted at any time.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "CACHE_ENV",
    "MIN_COMPILE_TIME_S",
    "VALUES_SUBDIR",
    "default_cache_dir",
    "enable_compilation_cache",
    "cli_compilation_cache",
]

CACHE_ENV = "LADRC_JAX_CACHE"
# every program is written: a run dispatches a few hundred small programs (eager setup:
# input gains, envelopes, metrics), each compiled in 5-20 ms and read back in about 1 ms
MIN_COMPILE_TIME_S = 0.0
VALUES_SUBDIR = "values"  # ladrc_jax.value_cache's directory inside the cache directory


def default_cache_dir(environ=None) -> Path:
    """``$XDG_CACHE_HOME/ladrc_jax/jax`` (``~/.cache`` when XDG_CACHE_HOME is unset)."""
    environ = os.environ if environ is None else environ
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ladrc_jax" / "jax"


def enable_compilation_cache(path=None, min_compile_time_s: float = MIN_COMPILE_TIME_S) -> Path:
    """Turn JAX's persistent compilation cache on in ``path`` (default ``default_cache_dir()``).

    Call it before the programs to be cached are compiled. Programs that compile in less
    than ``min_compile_time_s`` seconds are not written. Returns the directory.
    """
    if not (min_compile_time_s >= 0):
        raise ValueError(
            f"min_compile_time_s={min_compile_time_s} is out of range; allowed [0, inf)"
        )
    import jax

    path = Path(default_cache_dir() if path is None else path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def cli_compilation_cache(environ=None) -> Path | None:
    """The command line's choice (module docstring): the directory in use, or None (off).

    The value cache of setup results (``ladrc_jax.value_cache``) follows it, in the
    subdirectory ``values``, and with it the stored programs (``ladrc_jax.program_cache``).
    Call it before the programs to be kept are compiled (a notebook: in its first cell)."""
    from ladrc_jax.value_cache import disable_value_cache, enable_value_cache

    path = _cli_cache_dir(os.environ if environ is None else environ)
    try:
        enable_value_cache(path / VALUES_SUBDIR) if path is not None else disable_value_cache()
    except OSError:
        disable_value_cache()
    return path


def _cli_cache_dir(environ) -> Path | None:
    setting = environ.get(CACHE_ENV, "").strip()
    if setting == "0":
        return None
    if setting:
        return enable_compilation_cache(setting)
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return enable_compilation_cache(environ["JAX_COMPILATION_CACHE_DIR"])
    try:
        return enable_compilation_cache(default_cache_dir(environ))
    except OSError:  # an unwritable home: run without the cache
        return None
