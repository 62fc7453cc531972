"""Traced programs on disk: read back instead of traced, the same numbers as ``jax.jit``,
keyed by value and shapes, never from a damaged file, off unless the value cache is on."""

import os
import subprocess
import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import compilations

from ladrc_jax import value_cache as vc
from ladrc_jax.program_cache import LEAF, SUFFIX, cached_jit, load_ahead


class State(NamedTuple):
    x: object
    n: object


def _counting(scale):
    """fn(state, w) -> (State, scalar), counting its traces."""
    traces = []

    def fn(state, w):
        traces.append(1)
        y = jnp.sin(state.x) * scale + jnp.cumsum(w) ** 2
        return State(y, state.n + 1), jnp.sum(y)

    return fn, traces


def _tree(args):
    return jax.tree_util.tree_structure((State(0, 0), 0))


def _args(n=5):
    x = jnp.linspace(0.1, 2.0, n, dtype=jnp.float32)
    return State(x, jnp.zeros((), jnp.int32)), jnp.arange(n, dtype=jnp.float32) / 7


def _programs(values_dir):
    return sorted(p.name for p in values_dir.glob(f"*{SUFFIX}"))


def test_a_later_process_reads_the_program_instead_of_tracing_it(values_dir):
    fn, traces = _counting(3.0)
    expected = jax.jit(fn)(*_args())
    first = cached_jit("toy", ("toy", 3.0), fn, _tree)(*_args())
    assert len(_programs(values_dir)) == 1
    again, traces_again = _counting(3.0)  # a new process: a new function object
    second = cached_jit("toy", ("toy", 3.0), again, _tree)(*_args())
    assert traces_again == []
    for got in (first, second):
        assert isinstance(got[0], State)
        leaves = jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(expected)
        for a, b in zip(*leaves, strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_other_inputs_or_shapes_are_other_programs(values_dir):
    fn, _ = _counting(3.0)
    cached_jit("toy", ("toy", 3.0), fn, _tree)(*_args())
    cached_jit("toy", ("toy", 4.0), _counting(4.0)[0], _tree)(*_args())
    call = cached_jit("toy", ("toy", 3.0), fn, _tree)
    call(*_args(7))
    assert len(_programs(values_dir)) == 3
    y4 = cached_jit("toy", ("toy", 4.0), _counting(4.0)[0], _tree)(*_args())[1]
    y3 = call(*_args())[1]
    assert float(y4) != float(y3)


def test_no_file_without_a_value_or_without_the_cache(values_dir, tmp_path):
    fn, traces = _counting(3.0)
    got = cached_jit("toy", ("toy", lambda: 0), fn, _tree)(*_args())  # a function: no value
    assert _programs(values_dir) == [] and len(traces) == 1
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(jax.jit(fn)(*_args())[1]))
    vc.disable_value_cache()
    cached_jit("toy", ("toy", 3.0), fn, _tree)(*_args())
    assert list(tmp_path.rglob(f"*{SUFFIX}")) == []


def test_a_function_that_cannot_be_stored_runs_as_jit(values_dir):
    def fn(x):  # a host callback: jax.export cannot serialise it
        twice = jax.pure_callback(lambda a: np.asarray(a) * 2, jax.ShapeDtypeStruct(
            x.shape, x.dtype), x)
        return twice + 1

    x = jnp.arange(3, dtype=jnp.float32)
    np.testing.assert_array_equal(np.asarray(cached_jit("cb", ("cb",), fn, LEAF)(x)),
                                  [1.0, 3.0, 5.0])
    assert _programs(values_dir) == []


def test_a_damaged_file_is_traced_again_and_replaced(values_dir):
    fn, _ = _counting(3.0)
    cached_jit("toy", ("toy", 3.0), fn, _tree)(*_args())
    (path,) = values_dir.glob(f"*{SUFFIX}")
    path.write_bytes(b"not a program")
    again, traces = _counting(3.0)
    got = cached_jit("toy", ("toy", 3.0), again, _tree)(*_args())
    assert len(traces) == 1 and path.stat().st_size > 100
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(jax.jit(fn)(*_args())[1]))
    assert not [p for p in values_dir.iterdir() if p.name.endswith(".tmp")]


def test_an_output_tree_that_is_not_the_function_s_is_refused(values_dir):
    fn, _ = _counting(3.0)
    with pytest.raises(TypeError, match="out_tree"):
        cached_jit("toy", ("toy", 3.0), fn, lambda args: jax.tree_util.tree_structure(0))(
            *_args())



def test_programs_loaded_ahead_are_the_ones_called(values_dir):
    """``load_ahead`` compiles both programs (from their arguments' shapes alone); the calls
    after it then compile nothing and give jax.jit's numbers, also fed their own outputs, and
    a traced call (eval_shape) still works."""
    fn, _ = _counting(3.0)
    other, _ = _counting(5.0)
    calls = [cached_jit("toy", ("toy", 3.0), fn, _tree), cached_jit("toy", ("toy", 5.0), other,
                                                                     _tree)]
    specs = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), _args())
    load_ahead([(c, specs) for c in calls] + [(lambda *a: None, specs)])  # no prefetch: skipped
    with compilations() as seen:
        got = [c(*_args()) for c in calls]
        again = calls[0](got[0][0], _args()[1])  # its own output as the argument
    assert seen == []
    for g, f in zip(got, (fn, other), strict=True):
        for a, b in zip(jax.tree_util.tree_leaves(g), jax.tree_util.tree_leaves(
                jax.jit(f)(*_args())), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(again[1]),
                                  np.asarray(jax.jit(fn)(got[0][0], _args()[1])[1]))
    shapes = jax.eval_shape(calls[0], *specs)
    assert jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), shapes) == (
        jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), got[0]))


def test_a_program_already_called_is_not_loaded_again(values_dir):
    fn, _ = _counting(3.0)
    call = cached_jit("toy", ("toy", 3.0), fn, _tree)
    call(*_args())
    with compilations() as seen:
        call.prefetch(*_args())
        call(*_args())
    assert seen == []

_SHARDED = """
import sys
import jax
jax.config.update("jax_num_cpu_devices", 2)
import jax.numpy as jnp
import numpy as np
from ladrc_jax import value_cache as vc
from ladrc_jax.program_cache import SUFFIX, cached_jit

d = vc.enable_value_cache(sys.argv[1])
rows = jax.vmap(lambda x, w: (jnp.cumsum(jnp.sin(x) * w), jnp.sum(x ** 2)))
x = jnp.linspace(0.1, 3.0, 8 * 5).reshape(8, 5)
w = jnp.arange(8.0)
whole = jax.jit(rows)(x, w)
half = cached_jit("rows", ("rows",), rows, lambda a: jax.tree_util.tree_structure((0, 0)))
sharded = cached_jit("rows", ("rows",), rows, lambda a: jax.tree_util.tree_structure((0, 0)),
                     shards=2)
got = sharded(x, w)
assert len(list(d.glob("*" + SUFFIX))) == 1
half(x[:4], w[:4])  # the shard's shapes on one device: the same stored program
assert len(list(d.glob("*" + SUFFIX))) == 1
vc.disable_value_cache()
bare = cached_jit("rows", ("rows",), rows, lambda a: jax.tree_util.tree_structure((0, 0)),
                  shards=2)  # no directory: jax.jit over the mesh
for a, b in zip(got, whole, strict=True):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
assert len(got[0].sharding.device_set) == 2
compiles = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, secs, **kw: compiles.append(event) if "backend_compile" in event else None)
for program in (sharded, bare):  # stored and not: fed its own outputs, nothing to compile
    program(x, w)
    compiles.clear()
    a, b = program(x, w)  # the shapes of x and of w
    program(x, b)  # one argument fresh, one from the last call
    program(a, b)
    assert compiles == [], compiles
try:
    cached_jit("rows", ("rows",), rows, lambda a: None, shards=2)(x[:3], w[:3])
except ValueError as e:
    assert "(3, 5)" in str(e) and "2 devices" in str(e), e
else:
    raise AssertionError("an odd leading axis was split")
print("ok")
"""


def test_a_sharded_call_runs_the_shard_s_stored_program_on_every_device(tmp_path):
    """shards=2 (two host devices, a fresh process): the same numbers as one device, the
    result spread over both, one file shared with an unsharded call of the shard's shapes,
    no second compilation when fed its own outputs (stored or not), and a leading axis that
    does not divide refused."""
    env = dict(os.environ)
    env.pop("JAX_ENABLE_X64", None)
    r = subprocess.run([sys.executable, "-c", _SHARDED, str(tmp_path / "values")], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
