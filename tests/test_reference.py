"""Validation of a ``Reference`` (``ladrc_jax.reference``)."""

import numpy as np
import pytest
from helpers import TINY_PLAN

import ladrc_jax as lj
from ladrc_jax.reference import check_reference

ARM = lj.ArmParams()


def test_check_reference_names_field_shape_and_non_finite_values():
    r = lj.octagon_reference(ARM, dt=0.01, plan=TINY_PLAN)
    assert check_reference(r) is r
    with pytest.raises(lj.InputError, match=r"Reference\.x=\[nan\]"):
        check_reference(r._replace(x=r.x.at[3, 0].set(np.nan)))
    with pytest.raises(lj.InputError, match=r"Reference\.qd: shape \(5, 2\)"):
        check_reference(r._replace(qd=r.qd[:5]))
    with pytest.raises(lj.InputError, match=r"Reference\.t: shape \(0,\)"):
        check_reference(lj.Reference(*(a[:0] for a in r)))
