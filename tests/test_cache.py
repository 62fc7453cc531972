"""Compiled functions keyed by value (``memoised``) and the padded, chunked map."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning import cache


@pytest.fixture(autouse=True)
def _empty_table():
    cache.clear()
    yield
    cache.clear()


def test_equal_values_share_one_build_and_different_values_build_again():
    builds = []

    def build():
        builds.append(1)
        return object()

    a = cache.memoised("t", {"x": np.arange(3.0), "dt": 1e-3}, build)
    # a different array object of the same value: the same entry
    assert cache.memoised("t", {"x": np.arange(3.0), "dt": 1e-3}, build) is a
    assert cache.memoised("t", {"x": np.arange(3.0), "dt": 2e-3}, build) is not a
    assert cache.memoised("t", {"x": np.arange(3.0, dtype=np.float32), "dt": 1e-3},
                          build) is not a  # the dtype is part of the value
    assert cache.memoised("other", {"x": np.arange(3.0), "dt": 1e-3}, build) is not a
    assert len(builds) == 4


def test_callables_count_by_identity_and_the_full_table_is_emptied():
    def f(x):
        return x

    def g(x):
        return x

    first = cache.memoised("fn", f, object)
    assert cache.memoised("fn", f, object) is first
    assert cache.memoised("fn", g, object) is not first
    for i in range(cache.MAX_ENTRIES):
        cache.memoised("fill", i, object)
    assert cache.memoised("fn", f, object) is not first  # emptied when full, built again


def test_chunked_map_pads_the_last_chunk_with_valid_rows_and_drops_the_padding():
    seen, traces = [], []

    @jax.jit
    def fn(x):
        traces.append(x.shape)  # runs once per traced shape
        return {"sum": jnp.sum(x, axis=1), "inv": 1.0 / x[:, 0]}

    def spy(part):
        seen.append(np.asarray(part).copy())
        return fn(part)

    rows = np.arange(1.0, 15.0).reshape(7, 2)
    done = []
    out = cache.chunked_map(spy, rows, 3, on_chunk=done.append)
    np.testing.assert_array_equal(out["sum"], rows.sum(axis=1))
    np.testing.assert_array_equal(out["inv"], 1.0 / rows[:, 0])
    assert traces == [(3, 2)] and done == [3, 3, 1]
    np.testing.assert_array_equal(seen[-1], rows[[6, 6, 6]])  # copies of the last row
    assert np.all(np.isfinite(seen[-1]))


def test_chunked_map_puts_each_chunk_through_the_given_placement():
    placed = []

    def put(part):
        placed.append(part.shape)
        return jnp.asarray(part) * 2

    out = cache.chunked_map(lambda x: x + 1, np.zeros((5, 1)), 4, put=put)
    assert placed == [(4, 1), (4, 1)]
    np.testing.assert_array_equal(out, np.ones((5, 1)))
