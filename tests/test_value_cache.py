"""The disk cache of setup results: read back bit-identical, keyed by value, never a
half-written or foreign file, off unless turned on."""

import os
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN

import ladrc_jax as lj
from ladrc_jax import compile_cache as cc
from ladrc_jax import value_cache as vc


class Pair(NamedTuple):
    a: object
    b: object


def _counting(value):
    calls = []

    def build():
        calls.append(1)
        return value

    return build, calls


def test_off_builds_every_time():
    vc.disable_value_cache()
    build, calls = _counting(Pair(jnp.ones(2), jnp.zeros(3)))
    vc.cached("t", (1.0,), build, Pair)
    vc.cached("t", (1.0,), build, Pair)
    assert len(calls) == 2


def test_second_call_reads_the_file_bit_identical(values_dir):
    value = Pair(jnp.asarray([1.0, np.pi, -1e-300]), jnp.arange(3, dtype=jnp.int32))
    build, calls = _counting(value)
    first = vc.cached("t", ("x", np.arange(4.0)), build, Pair)
    second = vc.cached("t", ("x", np.arange(4.0)), build, Pair)
    assert len(calls) == 1 and len(list(values_dir.glob("t-*.npz"))) == 1
    assert type(second) is Pair
    for f in Pair._fields:
        x, y = np.asarray(getattr(first, f)), np.asarray(getattr(second, f))
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    # another value of the inputs is another entry
    vc.cached("t", ("x", np.arange(4.0) + 1e-12), build, Pair)
    assert len(calls) == 2 and len(list(values_dir.glob("t-*.npz"))) == 2


def test_reading_back_compiles_nothing(values_dir):
    """The arrays read back are transferred as they are: no program per array (shapes no
    other test reads, so that a conversion by jnp.asarray would compile here)."""
    from helpers import compilations

    build, _ = _counting(Pair(jnp.full((11, 3), 0.5), jnp.arange(13, dtype=jnp.int32)))
    vc.cached("t", ("read",), build, Pair)
    with compilations() as seen:
        again = vc.cached("t", ("read",), build, Pair)
    assert seen == [] and again.a.shape == (11, 3) and again.b.dtype == jnp.int32


def test_a_damaged_file_is_rebuilt_and_replaced(values_dir):
    build, calls = _counting(Pair(jnp.ones(2), jnp.ones(2)))
    vc.cached("t", (3,), build, Pair)
    (path,) = values_dir.glob("t-*.npz")
    path.write_bytes(b"not an npz")
    again = vc.cached("t", (3,), build, Pair)
    assert len(calls) == 2 and np.array_equal(again.a, [1.0, 1.0])
    assert vc.cached("t", (3,), build, Pair) is not None and len(calls) == 2  # replaced


def test_a_file_of_another_kind_is_not_read(values_dir):
    class Other(NamedTuple):
        a: object

    vc.cached("t", (4,), lambda: Other(jnp.ones(1)), Other)
    build, calls = _counting(Pair(jnp.ones(1), jnp.ones(1)))
    assert type(vc.cached("t", (4,), build, Pair)) is Pair and calls == [1]


def test_inputs_without_a_value_and_failed_builds_store_nothing(values_dir):
    build, calls = _counting(Pair(jnp.ones(1), jnp.ones(1)))
    vc.cached("t", (lambda x: x,), build, Pair)  # a function's identity differs per process
    assert not any(values_dir.iterdir())

    def fails():
        raise ValueError("no")

    with pytest.raises(ValueError):
        vc.cached("t", (5,), fails, Pair)
    assert not any(values_dir.iterdir())  # no file, no temporary left


def test_the_library_source_is_part_of_the_key(values_dir, monkeypatch):
    build, calls = _counting(Pair(jnp.ones(1), jnp.ones(1)))
    vc.cached("t", (6,), build, Pair)
    monkeypatch.setitem(vc._STATE, "source", "an edited library")
    vc.cached("t", (6,), build, Pair)
    assert len(calls) == 2


def test_the_reference_read_back_is_the_planned_one(values_dir):
    plan = TUNING_SHORT_PLAN
    vc.disable_value_cache()
    planned = lj.octagon_reference(plan=plan)
    vc.enable_value_cache(values_dir)
    lj.octagon_reference(plan=plan)
    assert len(list(values_dir.glob("octagon_reference-*.npz"))) == 1
    read = lj.octagon_reference(plan=plan)
    for f in planned._fields:
        assert np.asarray(getattr(read, f)).tobytes() == np.asarray(getattr(planned, f)).tobytes()


def test_the_command_line_turns_it_on_and_off_with_the_compilation_cache():
    before = vc.value_cache_dir()
    session = {cc.CACHE_ENV: os.environ[cc.CACHE_ENV]}  # the compilation cache in use already
    try:
        path = cc.cli_compilation_cache(session)
        assert vc.value_cache_dir() == path / cc.VALUES_SUBDIR and path.is_dir()
        assert cc.cli_compilation_cache({cc.CACHE_ENV: "0"}) is None
        assert vc.value_cache_dir() is None
    finally:
        if before is None:
            vc.disable_value_cache()
        else:
            vc.enable_value_cache(before)


def test_a_field_marked_digest_false_is_left_out_of_the_value_key():
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Held:
        shown: object
        hidden: object = dataclasses.field(default=None, metadata={"digest": False})

    assert vc.value_key(Held(1.0, np.zeros(3))) == vc.value_key(Held(1.0, np.ones(3)))
    assert vc.value_key(Held(1.0)) != vc.value_key(Held(2.0))
