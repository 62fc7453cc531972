"""The error type of bad input: an ``InputError`` is a ``ValueError`` (and its type variant a
``TypeError``) that the library raises with the field, the value and the allowed range."""

import pytest

import ladrc_jax as lj
from ladrc_jax.errors import InputError, InputTypeError
from tuning.pareto import effort_scales
from tuning.sweep_axes import parse_axis


def test_input_errors_are_value_errors_and_type_errors_are_both():
    assert issubclass(InputError, ValueError) and not issubclass(InputError, TypeError)
    assert issubclass(InputTypeError, InputError) and issubclass(InputTypeError, TypeError)
    assert lj.InputError is InputError


@pytest.mark.parametrize("call, words", [
    (lambda: parse_axis("wc=0,1"), ("wc=[0.0]", "out of range", "(0, inf)")),
    (lambda: effort_scales(0), ("K=0", "out of range", "integers >= 1")),
])
def test_library_checks_raise_input_error_naming_field_value_and_range(call, words):
    with pytest.raises(InputError) as exc:
        call()
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1
    for w in words:
        assert w in msg
