import jax
import numpy as np
import pytest

import ladrc_jax as lj


def test_table1_b0_is_the_default_arms_input_gain_at_90_degrees():
    """The default armature is chosen so that Table 1's b0 equals diag(M^-1) at theta2 = 90
    deg: checked against the inverse of the mass matrix of eq. (1) written out here."""
    lad, pid = lj.paper_gains("simulation")
    arm = lj.ArmParams()
    m1, m2, l1, l2 = arm.m1, arm.m2, arm.l1, arm.l2
    J1, J2 = arm.armature
    c2 = 0.0  # cos(90 deg)
    M11 = (m1 / 3 + m2) * l1**2 + m2 * l2**2 / 3 + m2 * l1 * l2 * c2 + J1
    M12 = m2 * l2**2 / 3 + m2 * l1 * l2 * c2 / 2
    M22 = m2 * l2**2 / 3 + J2
    det = M11 * M22 - M12**2
    np.testing.assert_allclose(lad.b0, [M22 / det, M11 / det], rtol=2e-3)
    assert isinstance(pid, lj.PIDGains) and np.shape(pid.kp) == (2,)
    with pytest.raises(ValueError, match="which='lab'"):
        lj.paper_gains("lab")


def test_default_armature_reproduces_table1_b0():
    """The armature default is the one that makes diag(M^-1) = Table 1's b0 at theta2 = 90 deg."""
    bare = lj.ArmParams(armature=(0.0, 0.0))
    j = lj.armature_for_gains(bare, (20.0, 55.0))
    np.testing.assert_allclose(j, lj.DEFAULT_ARMATURE, rtol=2e-3)
    b = lj.input_gains(lj.ArmParams(), np.array([0.3, np.pi / 2]))
    np.testing.assert_allclose(b, [20.0, 55.0], rtol=2e-3)


@pytest.mark.parametrize("field,value", [("m1", -1.0), ("m2", 0.0), ("l1", -0.3), ("l2", 0.0),
                                         ("payload", -0.5)])
def test_bad_arm_is_refused_naming_field(field, value):
    arm = lj.ArmParams()._replace(**{field: value})
    with pytest.raises(ValueError, match=rf"ArmParams\.{field}=.*allowed"):
        lj.check_arm(arm)


@pytest.mark.parametrize("field,value,pattern", [
    ("wc", (-1.0, 30.0), r"LADRCGains\.wc=\[-1\.0\].*allowed \(0"),
    ("wo", (500.0, 0.0), r"LADRCGains\.wo=\[0\.0\]"),
    ("b0", (0.0, 55.0), r"LADRCGains\.b0=.*b0 != 0"),
    ("alpha", (1.0, 1.0, 2.0), r"alpha=.*Hurwitz"),
])
def test_bad_ladrc_gains_are_refused(field, value, pattern):
    lad, _ = lj.paper_gains()
    with pytest.raises(ValueError, match=pattern):
        lj.check_gains(lad._replace(**{field: np.asarray(value)}))


def test_bad_pid_gains_are_refused():
    _, pid = lj.paper_gains()
    with pytest.raises(ValueError, match=r"PIDGains\.kp"):
        lj.check_gains(pid._replace(kp=np.array([-1.0, 1.0])))
    with pytest.raises(ValueError, match=r"PIDGains\.tf"):
        lj.check_gains(pid._replace(tf=np.array([0.0, 1e-3])))


def test_hurwitz_routh_test():
    from ladrc_jax.params import hurwitz3

    assert hurwitz3((3, 3, 1))  # (s + 1)^3
    assert not hurwitz3((1, 1, 2))  # a1 a2 < a3
    assert not hurwitz3((-3, 3, 1))


@pytest.mark.parametrize("field", ["m1", "m2", "l1", "l2", "g", "payload"])
@pytest.mark.parametrize("value", [np.inf, np.nan, -np.inf])
def test_non_finite_arm_fields_are_refused(field, value):
    with pytest.raises(lj.InputError, match=rf"ArmParams\.{field}=.*allowed"):
        lj.check_arm(lj.ArmParams()._replace(**{field: value}))


@pytest.mark.parametrize("field,value,shape", [("m1", [0.85, 0.85], r"\(2,\)"),
                                               ("armature", (0.1, 0.1, 0.1), r"\(3,\)"),
                                               ("armature", 0.01, r"\(\)")])
def test_wrong_arm_shapes_name_field_and_expected_shape(field, value, shape):
    with pytest.raises(ValueError, match=rf"ArmParams\.{field}: shape {shape}.*expected"):
        lj.check_arm(lj.ArmParams()._replace(**{field: value}))


def test_non_numeric_values_name_the_field():
    with pytest.raises(lj.InputError, match=r"ArmParams\.armature='abc'.*expected numbers"):
        lj.check_arm(lj.ArmParams(armature="abc"))


@pytest.mark.parametrize("field,value", [("wc", (np.inf, 30.0)), ("wo", (500.0, np.nan)),
                                         ("b0", (np.inf, 55.0)), ("alpha", (3.0, np.nan, 1.0))])
def test_non_finite_ladrc_gains_are_refused(field, value):
    lad, _ = lj.paper_gains()
    with pytest.raises(lj.InputError, match=rf"LADRCGains\.{field}="):
        lj.check_gains(lad._replace(**{field: np.asarray(value)}))


@pytest.mark.parametrize("value", [np.ones(3), np.ones((2, 2)), 35.0])
def test_wrong_gain_shapes_name_field_and_expected_shape(value):
    lad, pid = lj.paper_gains()
    with pytest.raises(lj.InputError, match=r"LADRCGains\.wc: shape .* expected \(2,\)"):
        lj.check_gains(lad._replace(wc=value))
    with pytest.raises(lj.InputError, match=r"PIDGains\.tf: shape .* expected \(2,\)"):
        lj.check_gains(pid._replace(tf=value))


@pytest.mark.parametrize("field", ["kp", "ki", "kd", "tf"])
def test_infinite_pid_gains_are_refused(field):
    _, pid = lj.paper_gains()
    with pytest.raises(lj.InputError, match=rf"PIDGains\.{field}=\[inf\]"):
        lj.check_gains(pid._replace(**{field: np.array([np.inf, 1e-3])}))


def test_messages_keep_tiny_values_and_type_errors_are_input_errors():
    lad, _ = lj.paper_gains()
    with pytest.raises(ValueError, match=r"wo=\[-1e-300, -1e-300\]"):
        lj.check_gains(lad._replace(wo=np.array([-1e-300, -1e-300])))
    with pytest.raises(TypeError, match="LADRCGains or PIDGains") as exc:
        lj.check_gains(lj.ArmParams())
    assert isinstance(exc.value, lj.InputError)


def test_optional_arm_terms_add_no_leaves():
    """Arms that leave base / friction / offset out have the leaves they always had."""
    assert len(jax.tree_util.tree_leaves(lj.ArmParams())) == 8  # armature is a pair
    arm = lj.ArmParams(viscous=(0.1, 0.2))
    assert len(jax.tree_util.tree_leaves(arm)) == 10
    assert lj.as_arrays(lj.ArmParams()).base is None


@pytest.mark.parametrize("kw,pattern", [
    ({"base": (0.1, 0.2, 0.01, 0.05, 1.0, 0.1)}, r"ArmParams.base=.*positive definite"),
    ({"base": (0.1, 0.02, 0.01)}, r"ArmParams.base: shape \(3,\)"),
    ({"viscous": (-0.1, 0.0)}, r"ArmParams.viscous=\[-0.1\] is out of range"),
    ({"coulomb": (0.1,)}, r"ArmParams.coulomb: shape \(1,\)"),
    ({"tau_offset": (np.inf, 0.0)}, r"ArmParams.tau_offset=.*finite"),
])
def test_bad_optional_arm_terms(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.check_arm(lj.ArmParams(**kw))


def test_base_positive_definite_check_matches_eigenvalues():
    """The endpoint test of det M agrees with eigenvalues of M over a dense theta2 grid."""
    rng = np.random.default_rng(0)
    th = np.linspace(-np.pi, np.pi, 721)
    for _ in range(200):
        base = np.concatenate([rng.uniform(-0.05, 0.1, 4), [1.0, 0.2]])
        m11, m11_c, m12, m22 = base[:4]
        c = np.cos(th)
        M = np.stack([np.stack([m11 + m11_c * c, m12 + m11_c / 2 * c], -1),
                      np.stack([m12 + m11_c / 2 * c, np.full_like(c, m22)], -1)], -2)
        pd = bool(np.all(np.linalg.eigvalsh(M) > 0))
        try:
            lj.check_arm(lj.ArmParams(base=tuple(base)))
            ok = True
        except ValueError:
            ok = False
        assert ok == pd, base


def test_device_array_is_jnp_asarray_without_a_program():
    """Host values are converted on the host and transferred: the bits, dtype and shape of
    ``jnp.asarray`` (and ``jnp.broadcast_to``), and no program compiled; JAX arrays of the
    dtype come back as they are, others and tracers go through jnp."""
    import jax.numpy as jnp
    from helpers import compilations

    from ladrc_jax.params import device_array

    rng = np.random.default_rng(3)
    # shapes no other test converts, so that jnp.asarray would compile here
    wide = rng.normal(size=(7, 3)) * 10.0 ** rng.integers(-45, 38, (7, 3))  # subnormals too
    cases = [(wide, np.float32, None), (0.1, np.float64, None),
             (rng.normal(size=(5, 1)), np.float64, (5, 4)), (2.5, np.float32, (3,)),
             ([1, 2, 3], np.int32, None)]
    for value, dtype, shape in cases:
        with compilations() as seen:
            got = device_array(value, dtype, shape)
        assert seen == [], (value, dtype, seen)
        want = jnp.asarray(value, dtype)
        want = want if shape is None else jnp.broadcast_to(want, shape)
        assert isinstance(got, jax.Array) and got.dtype == want.dtype and not got.weak_type
        assert got.shape == want.shape and np.asarray(got).tobytes() == np.asarray(want).tobytes()
    x = jnp.arange(3.0)
    assert device_array(x, x.dtype) is x
    assert device_array(x, np.float32).dtype == np.float32
    traced = jax.jit(lambda v: device_array(v, np.float32, (2, 3)))(jnp.arange(3.0))
    np.testing.assert_array_equal(traced, np.broadcast_to(np.arange(3.0, dtype=np.float32),
                                                          (2, 3)))
    for dtype in (np.float32, np.float64):  # tracers in a tuple
        pair = jax.jit(lambda a, b, d=dtype: device_array((a, b), d))(1.0, 2.0)
        assert pair.shape == (2,) and pair.dtype == dtype
