"""The TOML layer: what ``dumps`` writes is what Python's own ``tomllib`` reads, and every
getter of ``Table`` refuses a wrong type, shape or range naming the file, table and key."""

import math

import numpy as np
import pytest
import tomllib

from ladrc_jax import toml_format as tf


def test_dumps_is_read_back_exactly_by_tomllib():
    values = {
        "flag": True,
        "n": 7,
        "x": 0.1 + 0.2,  # not a short decimal: repr must keep every digit
        "tiny": 5e-324,
        "big": -1.7976931348623157e308,
        "up": math.inf,
        "down": -math.inf,
        "name": 'quote " and \\ backslash',
        "rows": [[1.0, 2.5], [np.float64(1 / 3), 4]],
    }
    text = tf.dumps(
        [(None, [("top", 1, "a comment")]), ("t", [(k, v, "") for k, v in values.items()])]
    )
    data = tomllib.loads(text)
    assert data["top"] == 1
    for key, want in values.items():
        assert data["t"][key] == (np.asarray(want).tolist() if key == "rows" else want), key
    assert math.isnan(tomllib.loads(tf.dumps([(None, [("v", math.nan, "")])]))["v"])


def test_write_toml_is_read_by_read_toml_and_checks_kind(tmp_path):
    path = tf.write_toml(tmp_path / "a.toml", "arm", [("arm", [("l1", 0.3, "m")])], "a header")
    data = tf.read_toml(path, "arm")
    assert data["arm"] == {"l1": 0.3} and data["schema"] == tf.SCHEMA
    assert path.read_text().startswith("# a header\n")
    with pytest.raises(tf.FileFormatError, match=r"a.toml: kind must be 'plan'.*got 'arm'"):
        tf.read_toml(path, "plan")


@pytest.mark.parametrize(
    "call,value,pattern",
    [
        (lambda t: t.number("k", "kg", lo=0.0, lo_open=True), 0.0, r"positive number \(kg\)"),
        (lambda t: t.number("k", "kg", lo=0.0), -1e-300, r"non-negative number \(kg\)"),
        (lambda t: t.number("k", "m"), math.inf, r"a finite number \(m\), got inf"),
        (lambda t: t.number("k", "m"), True, r"got True"),
        (lambda t: t.numbers("k", "s", (2,)), [1.0], r"a list of 2 finite numbers \(s\)"),
        (lambda t: t.numbers("k", "s", (-1, 2)), [[1, 2], [3]], r"N rows of 2"),
        (lambda t: t.numbers("k", "s", (-1,)), [], r"one or more"),
        (lambda t: t.integer("k", "count", lo=1), 0, r"an integer >= 1 \(count\)"),
        (lambda t: t.string("k", ("a", "b")), "c", r"one of 'a', 'b'"),
    ],
)
def test_table_refuses_naming_file_table_and_key(call, value, pattern):
    t = tf.Table("f.toml", "tab", {"k": value})
    with pytest.raises(tf.FileFormatError, match=r"^f.toml: \[tab\]\.k must be .*" + pattern):
        call(t)


def test_table_accepts_the_bounds_and_defaults():
    t = tf.Table("f.toml", "tab", {"z": 0.0, "m": [[1, 2], [3, 4.5]], "i": 3})
    assert t.number("z", "kg", lo=0.0) == 0.0
    assert t.number("absent", "kg", 2.5) == 2.5
    np.testing.assert_array_equal(t.numbers("m", "m", (-1, 2)), [[1.0, 2.0], [3.0, 4.5]])
    assert t.integer("i", "count") == 3
    with pytest.raises(tf.FileFormatError, match=r"\[tab\]\.absent is missing; it must be"):
        t.number("absent", "kg")
    with pytest.raises(tf.FileFormatError, match=r"\[tab\]\.i is not allowed; allowed keys: z, m"):
        t.allow(["z", "m"])
