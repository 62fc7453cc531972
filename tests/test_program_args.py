"""Program arguments: one compiled program for every value of an ``Argument``, each call
with its own value, the same numbers as a program that folds the value in, and a key that
still tells values apart where results are kept by value."""

import copy
import os
import pickle
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ladrc_jax import value_cache as vc
from ladrc_jax.program_args import Argument, bound
from ladrc_jax.program_cache import LEAF, SUFFIX
from tuning import cache


@pytest.fixture(autouse=True)
def _empty_table():
    cache.clear()
    yield
    cache.clear()


def test_an_argument_is_its_value_outside_a_program_and_the_bound_one_inside():
    a = Argument([45.0, 2.0])
    got = a.get()
    assert got.dtype == jnp.result_type(float) and got.tolist() == [45.0, 2.0]
    with pytest.raises(AttributeError):
        a.value = 3.0
    with pytest.raises(ValueError):
        a.value[0] = 3.0  # read-only array
    with bound([a], [jnp.array([1.0, 5.0])]):
        assert a.get().tolist() == [1.0, 5.0]
    assert a.get().tolist() == [45.0, 2.0]  # unbound again after the block
    with pytest.raises(ValueError, match="1 arguments, 2 values"):
        with bound([a], [1.0, 2.0]):
            pass


def test_an_argument_pickles_and_copies_to_an_equal_value_and_another_object():
    a = Argument([45.0, 2.0])
    for b in (pickle.loads(pickle.dumps(a)), copy.deepcopy(a)):
        assert b is not a and b.value.tolist() == [45.0, 2.0] and not b.value.flags.writeable
        assert vc.value_key(b) == vc.value_key(a)


def test_the_value_digest_tells_values_apart_and_the_program_digest_does_not():
    a, b, c = Argument(45.0), Argument(50.0), Argument([45.0, 1.0])
    assert vc.value_key({"x": a}) != vc.value_key({"x": b})
    assert vc.value_key({"x": a}) == vc.value_key({"x": Argument(45.0)})
    args_a, args_b = [], []
    assert vc.digest({"x": a}, args_a)[0] == vc.digest({"x": b}, args_b)[0]
    assert args_a == [a] and args_b == [b]
    assert vc.digest({"x": a}, [])[0] != vc.digest({"x": c}, [])[0]  # another shape
    # the same object met twice is one argument; two objects of one value are two
    shared, apart = [], []
    k1 = vc.digest((a, a), shared)[0]
    k2 = vc.digest((a, Argument(45.0)), apart)[0]
    assert len(shared) == 1 and len(apart) == 2 and k1 != k2
    assert vc.file_key("t", a, []) == vc.file_key("t", b, [])
    assert vc.file_key("t", a) != vc.file_key("t", b)


def _scaled(level: Argument, traces: list):
    def make():
        def fn(x):
            traces.append(1)
            return jnp.sin(x) * level.get() - level.get() ** 2
        return fn
    return make


def _reference(value: float, x):
    """The same function with the value folded in as a constant."""
    return jax.jit(lambda y: jnp.sin(y) * value - value**2)(x)


@pytest.mark.parametrize("stored", [False, True])
def test_every_value_shares_one_program_and_each_call_uses_its_own(stored, tmp_path):
    if stored:
        vc.enable_value_cache(tmp_path / "values")
    try:
        x = jnp.linspace(0.1, 2.0, 7)
        traces, results = [], {}
        for value in (45.0, 50.0, 45.0, 12.5):
            level = Argument(value)
            prog = cache.memoised_program("toy", {"level": level, "n": 7},
                                          _scaled(level, traces), LEAF)
            results.setdefault(value, []).append(np.asarray(prog(x)))
        assert len(traces) == 1  # traced once, for the first value
        for value, got in results.items():
            for g in got:
                np.testing.assert_array_equal(g, np.asarray(_reference(value, x)))
        if stored:  # one file for every value
            assert len(list((tmp_path / "values").glob(f"*{SUFFIX}"))) == 1
    finally:
        vc.disable_value_cache()


def test_inputs_without_arguments_fold_values_in_as_before():
    traces = []

    def make(value):
        def build():
            def fn(x):
                traces.append(1)
                return x * value
            return fn
        return build

    x = jnp.arange(3.0)
    assert cache.memoised_program("plain", 2.0, make(2.0), LEAF)(x).tolist() == [0, 2, 4]
    assert cache.memoised_program("plain", 3.0, make(3.0), LEAF)(x).tolist() == [0, 3, 6]
    assert len(traces) == 2


_SHARDED = """
import sys
import jax
jax.config.update("jax_num_cpu_devices", 2)
import jax.numpy as jnp
import numpy as np
from ladrc_jax import value_cache as vc
from ladrc_jax.program_args import Argument
from ladrc_jax.program_cache import LEAF, SUFFIX
from tuning import cache

d = vc.enable_value_cache(sys.argv[1])
traces = []
x = jnp.linspace(0.1, 3.0, 8 * 5).reshape(8, 5)
for value in (2.0, 3.0):
    level = Argument([value, 1.0])

    def make(level=level):
        def rows(x):
            traces.append(1)
            return jax.vmap(lambda r: jnp.sum(jnp.sin(r)) * level.get()[0] + level.get()[1])(x)
        return rows

    got = cache.memoised_program("rows", {"level": level}, make, LEAF, shards=2)(x)
    want = jax.vmap(lambda r: jnp.sum(jnp.sin(r)) * value + 1.0)(x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert len(got.sharding.device_set) == 2
assert len(traces) == 1 and len(list(d.glob("*" + SUFFIX))) == 1
print("ok")
"""


def test_a_sharded_program_gives_every_device_the_whole_argument(tmp_path):
    """shards=2 (two host devices, a fresh process): the rows split, the argument whole on
    each device, one program for both values, the same numbers as one device."""
    env = dict(os.environ)
    env.pop("JAX_ENABLE_X64", None)
    r = subprocess.run([sys.executable, "-c", _SHARDED, str(tmp_path / "values")], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_an_integer_argument_keeps_its_dtype_and_a_tree_is_wrapped_leaf_by_leaf():
    """A PRNG key stays uint32 (the program's argument and the value outside it); a
    NamedTuple of arrays becomes one of Arguments and reads back with ``values``."""
    from ladrc_jax.program_args import arguments, values

    key = Argument(np.array([0, 7], np.uint32))
    assert key.value.dtype == np.uint32 and key.get().dtype == jnp.uint32
    assert Argument(True).value.dtype == np.float64  # bool: a float, as before
    args = []
    vc.digest(key, args)
    assert vc.digest(Argument(np.array([1, 2], np.uint32)), [])[0] == vc.digest(key, [])[0]
    assert vc.digest(Argument([1.0, 2.0]), [])[0] != vc.digest(key, [])[0]  # another dtype
    tree = arguments({"a": np.arange(3.0), "k": np.array([0, 1], np.uint32)})
    assert all(isinstance(v, Argument) for v in tree.values())
    assert arguments(tree)["a"] is tree["a"]  # Arguments kept
    out = values(tree)
    assert out["a"].tolist() == [0.0, 1.0, 2.0] and out["k"].dtype == jnp.uint32
    with bound([tree["a"]], [jnp.ones(3)]):
        assert values(tree)["a"].tolist() == [1.0, 1.0, 1.0]
