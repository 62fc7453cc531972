"""Tests run in float64 (gradient checks against finite differences need it), with one
persistent compilation cache for the session: the in-process tests and the command-line
subprocesses they start (which inherit ``LADRC_JAX_CACHE``) load a program compiled once.

Under pytest-xdist (``-n``) the controlling process makes the directory before it starts the
workers; they inherit it through ``LADRC_JAX_CACHE`` and share it, and only the controller
removes it at the end."""

import os
import shutil
import tempfile

# compile at LLVM's lowest optimisation level: the suite is mostly compilation (a fresh cache
# per session; 362 s instead of 432-486 s on 2 cores). The subprocesses the tests start
# (command line, notebooks) inherit it. The code rounds differently (float32 results move in
# their last digits); the tests pass at either level (README)
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402
import pytest

from ladrc_jax import value_cache as vc
from ladrc_jax.compile_cache import CACHE_ENV, enable_compilation_cache

jax.config.update("jax_enable_x64", True)

_WORKER = "PYTEST_XDIST_WORKER" in os.environ and bool(os.environ.get(CACHE_ENV))
_CACHE = os.environ[CACHE_ENV] if _WORKER else tempfile.mkdtemp(prefix="ladrc_jax_test_cache_")
os.environ[CACHE_ENV] = _CACHE
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
enable_compilation_cache(_CACHE)


def pytest_unconfigure(config):
    if not _WORKER:
        shutil.rmtree(_CACHE, ignore_errors=True)


@pytest.fixture
def values_dir(tmp_path):
    """The value cache (``ladrc_jax.value_cache``, and with it the stored programs) on in
    ``tmp_path / "values"`` for one test; the setting before it is restored."""
    before = vc.value_cache_dir()
    yield vc.enable_value_cache(tmp_path / "values")
    if before is None:
        vc.disable_value_cache()
    else:
        vc.enable_value_cache(before)
