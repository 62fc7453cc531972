"""Tests run in float64 (gradient checks against finite differences need it), with one
persistent compilation cache for the session: the in-process tests and the command-line
subprocesses they start (which inherit ``LADRC_JAX_CACHE``) load a program compiled once.

Under pytest-xdist (``-n``) the controlling process makes the directory before it starts the
workers; they inherit it through ``LADRC_JAX_CACHE`` and share it, and only the controller
removes it at the end."""

import gc
import os
import shutil
import subprocess
import sys
import tempfile

import pytest
from file_order import file_seconds, longest_files_first


# the suite is mostly compilation (a fresh cache per session), so it compiles fast rather
# than well: at LLVM's lowest optimisation level (362 s instead of 432-486 s on 2 cores) and
# with XLA's elemental fusion emitters instead of its MLIR ones (298 s instead of 373 s),
# where this XLA has the option (an unknown XLA flag aborts the process, so a short
# subprocess tries it first). The subprocesses the tests start (command line, notebooks)
# and the xdist workers inherit the flags. The code may round differently (float32 results
# move in their last digits); the tests pass with either setting (README)
def _xla_accepts(flag: str) -> bool:
    env = dict(os.environ, XLA_FLAGS=flag)
    probe = [sys.executable, "-c", "import jax; jax.devices()"]
    return subprocess.run(probe, env=env, capture_output=True).returncode == 0


def _add_xla_flag(flag: str, probe: bool = False) -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    name = flag.split("=")[0]
    if name not in flags and (not probe or _xla_accepts(flag)):
        os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()


_add_xla_flag("--xla_backend_optimization_level=0")
_add_xla_flag("--xla_cpu_use_fusion_emitters=false", probe=True)

import jax  # noqa: E402

from ladrc_jax import value_cache as vc  # noqa: E402
from ladrc_jax.compile_cache import CACHE_ENV, enable_compilation_cache  # noqa: E402
from ladrc_jax.gc_thresholds import THRESHOLDS  # noqa: E402

# the command line's garbage-collector thresholds for the whole session (controller and
# workers): full collections of a worker's millions of long-lived objects had taken 18 s of
# its 516 s (ladrc_jax.gc_thresholds)
gc.set_threshold(*THRESHOLDS)

jax.config.update("jax_enable_x64", True)

_WORKER = "PYTEST_XDIST_WORKER" in os.environ and bool(os.environ.get(CACHE_ENV))
_CACHE = os.environ[CACHE_ENV] if _WORKER else tempfile.mkdtemp(prefix="ladrc_jax_test_cache_")
os.environ[CACHE_ENV] = _CACHE
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
enable_compilation_cache(_CACHE)


def pytest_collection_modifyitems(config, items):
    """In a pytest-xdist worker, the test files longest first (``file_order.py``), so that
    both workers finish together; every worker collects the same order."""
    if hasattr(config, "workerinput"):
        longest_files_first(items, file_seconds())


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


@pytest.fixture
def no_value_cache():
    """The value cache off for one test (a command line run earlier in the process may have
    turned it on), so that a result is computed, not read; the setting before is restored."""
    before = vc.value_cache_dir()
    vc.disable_value_cache()
    yield
    if before is not None:
        vc.enable_value_cache(before)
