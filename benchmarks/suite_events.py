"""A pytest plugin that records where the test suite's time goes (``bench_suite.py`` loads
it with ``-p suite_events``; it does nothing unless ``SUITE_EVENTS_DIR`` names a directory).

Per process (the controller and each pytest-xdist worker) it writes
``SUITE_EVENTS_DIR/<worker>.json`` at the end of the session:

- ``tests``: {test id: seconds} of setup, call and teardown, from pytest's reports;
- ``events``: {test file: {event: [seconds, count]}} of JAX's compile events, from
  ``jax.monitoring``'s duration listener: tracing (``jaxpr_trace_duration``), lowering to
  MLIR (``jaxpr_to_mlir_module_duration``) and XLA's compilation
  (``backend_compile_duration``), each under the file of the test that ran then
  (``<collection>`` before the first test);
- ``programs``: {"event program": [seconds, count]}, the same by the name JAX gives the
  program (``jit(_rollout)``; an eager operation is ``jit(multiply)`` and the like);
- ``first_test_s``: seconds from this plugin's import (the process's start, about) to its
  first test: start-up and collection;
- ``cache``: {"put" | "get": [seconds, count]}, the persistent compilation cache's writes
  and reads, where this JAX has the functions it wraps (``jax._src.compilation_cache``,
  internal; left out otherwise);
- ``gc``: {"all" | "full": [seconds, count]}, Python's garbage collections (from
  ``gc.callbacks``), all of them and the full ones (the oldest generation).

Subprocesses the tests start (command line, notebook kernels) are not recorded; their time
is in the tests' seconds.
"""

from __future__ import annotations

import collections
import gc
import json
import os
import time
from pathlib import Path

import pytest

ENV = "SUITE_EVENTS_DIR"
EVENTS = ("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration")


class _Recorder:
    def __init__(self):
        self.start, self.first_test = time.perf_counter(), None
        self.where = "<collection>"
        self.tests = collections.defaultdict(float)
        self.events = collections.defaultdict(lambda: collections.defaultdict(lambda: [0.0, 0]))
        self.programs = collections.defaultdict(lambda: [0.0, 0])
        self.cache = collections.defaultdict(lambda: [0.0, 0])
        self.gc = {"all": [0.0, 0], "full": [0.0, 0]}
        self._gc_start = None

    def on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_start = time.perf_counter()
        elif self._gc_start is not None:
            seconds = time.perf_counter() - self._gc_start
            _add(self.gc["all"], seconds)
            if info["generation"] == 2:
                _add(self.gc["full"], seconds)

    def on_duration(self, event: str, duration: float, **kw) -> None:
        name = event.rsplit("/", 1)[-1]
        if name not in EVENTS:
            return
        _add(self.events[self.where][name], duration)
        _add(self.programs[f"{name} {kw.get('fun_name', '?')}"], duration)

    def wrap_cache(self) -> None:
        try:
            from jax._src import compilation_cache as cc
        except ImportError:
            return
        for fn, label in (("put_executable_and_time", "put"), ("get_executable_and_time", "get")):
            if hasattr(cc, fn):
                setattr(cc, fn, self._timed(getattr(cc, fn), label))

    def _timed(self, f, label):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                _add(self.cache[label], time.perf_counter() - t0)
        return timed

    def as_json(self) -> dict:
        return {"first_test_s": self.first_test, "tests": self.tests, "events": self.events,
                "programs": self.programs, "cache": self.cache, "gc": self.gc}


def _add(acc: list, seconds: float) -> None:
    acc[0] += seconds
    acc[1] += 1


_REC = _Recorder() if os.environ.get(ENV) else None
if _REC is not None:
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_REC.on_duration)
    _REC.wrap_cache()
    gc.callbacks.append(_REC.on_gc)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if _REC is not None:
        _REC.where = item.nodeid.split("::")[0]
        if _REC.first_test is None:
            _REC.first_test = time.perf_counter() - _REC.start
    yield


def pytest_runtest_logreport(report):
    if _REC is not None:
        _REC.tests[report.nodeid] += report.duration


def pytest_sessionfinish(session):
    if _REC is None:
        return
    # pytest-xdist gives each worker its id (a nested pytest started by a test inherits the
    # worker's environment, so not from PYTEST_XDIST_WORKER)
    worker = getattr(session.config, "workerinput", {}).get("workerid", "controller")
    from ladrc_jax.io import atomic_write  # here, not at import: conftest sets XLA up first

    atomic_write(Path(os.environ[ENV]) / f"{worker}.json",
                 lambda f: json.dump(_REC.as_json(), f))
