"""Float64 where it is needed: the float32 refusal below its round-off control period, and the
reference planned in float64 whatever the default dtype."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TINY_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax.precision import FLOAT32_MIN_DT, check_roundoff, float64


def test_float32_is_refused_below_its_round_off_dt_only():
    check_roundoff(FLOAT32_MIN_DT, np.float32)
    check_roundoff(1e-7, np.float64)
    with pytest.raises(lj.InputError, match="not allowed in float32"):
        check_roundoff(FLOAT32_MIN_DT / 2, np.float32)


def test_the_default_dtype_decides_when_none_is_given():
    with jax.enable_x64(False):
        with pytest.raises(lj.InputError, match=r"dt=5e-06 s .*allowed dt >= 1e-05 s"):
            check_roundoff(5e-6)
    with float64():
        check_roundoff(5e-6)
        assert jnp.zeros(1).dtype == jnp.float64


def test_the_reference_is_planned_in_float64_whatever_the_default_dtype():
    with float64():
        ref64 = lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=SHORT)
    with jax.enable_x64(False):
        ref32 = lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=SHORT)
        assert ref32.q.dtype == jnp.float32
    # the float32 reference is the float64 one rounded, not a float32 integration of it
    np.testing.assert_array_equal(np.asarray(ref32.q), np.asarray(ref64.q, np.float32))
