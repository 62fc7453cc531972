"""The loop engine: options validated once, dt from the reference, the divergence guard as
reducers see it, and the checkpointed segments computing what the plain scan computes."""

import jax
import numpy as np
import pytest
from helpers import SHORT_PLAN

import ladrc_jax as lj

ARM = lj.ArmParams()
LAD, PID = lj.paper_gains()


@pytest.mark.parametrize(
    "kw,pattern",
    [
        ({"integrator": "ode45"}, "integrator='ode45' is not allowed"),
        ({"eso": "rk"}, "eso='rk' is not allowed"),
        ({"substeps": 0}, r"substeps=0 is out of range; allowed integers \[1, 1000\]"),
        ({"substeps": 2.0}, "substeps=2.0 is out of range"),
        ({"diverge_threshold": 0.0}, "diverge_threshold=0.0 is out of range"),
    ],
)
def test_options_are_validated_on_construction(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.LoopOptions(**kw)


def test_options_know_the_plant_of_the_theory():
    assert [lj.LoopOptions(integrator=i).plant for i in lj.INTEGRATORS] == [
        "exact",
        "euler",
        "semi_implicit",
    ]
    assert lj.LoopOptions() == lj.LoopOptions() and hash(lj.LoopOptions()) == hash(
        lj.LoopOptions()
    )  # a value: usable as a jit static argument


def test_dt_is_the_references_sampling_at_its_precision():
    plan = lj.OctagonPlan(approach_time=0.2, segment_time=0.1, hold_time=0.0)
    ref = lj.octagon_reference(ARM, dt=2e-3, plan=plan)
    ref32 = ref._replace(t=np.asarray(ref.t, np.float32))
    assert lj.reference_dt(ref) == 0.002 and lj.reference_dt(ref32) == 0.002
    assert float(np.float32(0.002)) != 0.002  # what reading t[1] naively would give
    with pytest.raises(ValueError, match="dt=0.001 is not allowed; the reference is sampled"):
        lj.reference_dt(ref, 1e-3)
    with pytest.raises(ValueError, match="dt=None is not allowed when the reference is traced"):
        jax.jit(lambda r: lj.simulate(ARM, LAD, r).q)(ref)
    traced = jax.jit(lambda r: lj.simulate(ARM, LAD, r, dt=2e-3).q)(ref)
    np.testing.assert_allclose(traced, lj.simulate(ARM, LAD, ref).q, rtol=1e-9, atol=1e-12)


def _record_reducer():
    def update(acc, rec):
        return acc, (rec.q, rec.u, rec.diverged)

    return lj.Reducer(lambda c: None, update, lambda acc, outs, carry: (outs, carry.first))


def test_a_diverged_run_is_frozen_with_zero_torque():
    """The bare arm under Table 1 LADRC diverges (README, 0.096 s with the ZOH observer and the
    start from rest)."""
    bare = ARM._replace(armature=(0.0, 0.0))
    ref = lj.octagon_reference(bare, plan=SHORT_PLAN)
    (q, u, div), first = jax.jit(
        lambda: lj.run_loop(bare, LAD, ref, lj.scenario("nominal"), _record_reducer()))()
    q, u, div, first = map(np.asarray, (q, u, div, first))
    assert 0 < first < len(div) - 2 and not div[:first].any() and div[first:].all()
    assert np.all(u[first:] == 0) and np.any(u[:first] != 0)
    assert np.all(q[first + 1 :] == q[first + 1]) and np.all(np.isfinite(q))
    assert 0.07 < first * 1e-3 < 0.12


def test_checkpointed_segments_compute_the_plain_scan():
    ref = lj.octagon_reference(ARM, plan=SHORT_PLAN)
    red = lj.loss_reducer(ref.t.shape[0], ref.x.dtype, segment=37)
    s = lj.scenario("payload")
    plain = lj.run_loop(ARM, LAD, ref, s, red)
    seg = lj.run_loop(ARM, LAD, ref, s, red, segment=37)
    assert float(plain) == float(seg)
    # and the loss is the trajectory's mean squared Cartesian error
    out = lj.simulate(ARM, LAD, ref, s)
    e2 = np.sum((np.asarray(out.x) - np.asarray(out.x_ref)) ** 2, axis=1)
    assert float(plain) == pytest.approx(e2.mean(), rel=1e-12)


def test_the_per_step_checkpointed_scan_computes_the_plain_scan_and_its_gradient():
    """remat=True (the tuner's reverse mode: parameters passed in once per block of steps;
    SHORT_PLAN's length is not a whole number of blocks, so the padding is used): the loss
    and the reverse-mode gradient of the plain scan (float64; compiled differently, so equal
    to rounding, not to the bit)."""
    ref = lj.octagon_reference(ARM, plan=SHORT_PLAN)
    red = lj.loss_reducer(ref.t.shape[0], ref.x.dtype)
    s = lj.scenario("payload")

    def loss(wo, remat):
        return lj.run_loop(ARM, LAD._replace(wo=wo), ref, s, red, remat=remat)

    vg = jax.jit(jax.value_and_grad(loss), static_argnums=1)
    wo = jax.numpy.asarray(LAD.wo)
    (v_remat, g_remat), (v_plain, g_plain) = (vg(wo, r) for r in (True, False))
    assert float(v_remat) == pytest.approx(float(v_plain), rel=1e-12)
    assert np.all(np.asarray(g_plain) != 0)
    np.testing.assert_allclose(g_remat, g_plain, rtol=1e-9)


@pytest.mark.parametrize("kw", [{"remat": True}, {"segment": 37}])
def test_a_diverging_runs_reverse_mode_gradient_is_the_plain_scans(kw):
    """A checkpointed step keeps its divergence flag for the backward pass instead of
    computing it again (loop._SAVED; the tuner's remat=True and rollout_loss's segments):
    through a run that diverges part-way, the value and gradient are the plain scan's
    (float64)."""
    bare = ARM._replace(armature=(0.0, 0.0))
    ref = lj.octagon_reference(bare, plan=SHORT_PLAN)
    s = lj.scenario("nominal")
    red = lj.Reducer(lambda c: 0.0,
                     lambda acc, r: (acc + jax.numpy.sum((r.q - r.q_r) ** 2)
                                     + 1e-6 * jax.numpy.sum(r.u ** 2), None),
                     lambda acc, outs, c: (acc, c.first))

    def loss(wc, checkpointed):
        options = kw if checkpointed else {}
        return lj.run_loop(bare, LAD._replace(wc=wc), ref, s, red, **options)

    vg = jax.jit(jax.value_and_grad(loss, has_aux=True), static_argnums=1)
    wc = jax.numpy.asarray(LAD.wc)
    ((v_ckpt, first), g_ckpt), ((v_plain, _), g_plain) = (vg(wc, c) for c in (True, False))
    assert 0 < int(first) < ref.t.shape[0] - 2  # it diverges part-way
    assert float(v_ckpt) == pytest.approx(float(v_plain), rel=1e-12)
    assert np.all(np.asarray(g_plain) != 0) and np.all(np.isfinite(np.asarray(g_plain)))
    np.testing.assert_allclose(g_ckpt, g_plain, rtol=1e-9)


@pytest.mark.parametrize("n", [3, 8, 24, 29])
def test_blocks_of_steps_compute_the_plain_scan(n):
    """_params_by_block (blocks of 8 steps; n shorter than a block, whole blocks, a padded
    last block): the carry, every step's output and the gradient with respect to the
    parameters and the start of the scan over single steps (float64)."""
    from ladrc_jax.loop import _params_by_block

    rng = np.random.default_rng(n)
    xs = {"a": jax.numpy.asarray(rng.normal(size=(n, 2))), "k": jax.numpy.arange(n)}

    def body_of(p):
        def body(c, x):
            new = jax.numpy.sin(c * p["w"]) + x["a"] * p["v"]
            return new, (new ** 2, x["k"])
        return body

    def both(p, c0):
        plain = jax.lax.scan(body_of(p), c0, xs)
        blocked = _params_by_block(body_of, c0, xs, p, block=8)
        return plain, blocked

    p = {"w": jax.numpy.asarray([0.9, 1.1]), "v": jax.numpy.asarray(0.3)}
    c0 = jax.numpy.asarray([0.2, -0.4])
    plain, blocked = jax.jit(both)(p, c0)
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(blocked),
                    strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-15)

    def loss(p, c0, which):
        carry, (sq, _) = both(p, c0)[which]
        return jax.numpy.sum(carry) + jax.numpy.sum(sq * jax.numpy.arange(1, n + 1)[:, None])

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)), static_argnums=2)
    g_plain, g_blocked = (grad(p, c0, w) for w in (0, 1))
    for a, b in zip(jax.tree_util.tree_leaves(g_plain), jax.tree_util.tree_leaves(g_blocked),
                    strict=True):
        assert np.all(np.asarray(a) != 0)
        np.testing.assert_allclose(b, a, rtol=1e-12)


def test_step_parameter_cotangents_are_summed_pairwise():
    """The cotangent of parameters tiled over n steps is a pairwise sum: in float32 its
    error against the exact (float64) sum is a small fraction of a running sum's."""
    from ladrc_jax.loop import _tile

    rng = np.random.default_rng(0)
    n = 5000
    w = (rng.normal(size=n) * 1e4 + 1.0).astype(np.float32)  # large terms, small total
    p = jax.numpy.float32(1.0)
    g = jax.jit(jax.grad(lambda a: jax.numpy.sum(_tile(a, n) * w)))(p)
    exact = np.sum(w.astype(np.float64))
    running = np.float32(0)
    for x in w:  # what a scan's accumulated cotangent does
        running = np.float32(running + x)
    assert g.dtype == np.float32
    assert abs(float(g) - exact) < 0.1 * abs(float(running) - exact)
    assert abs(float(g) - exact) < 1e-6 * np.sum(np.abs(w))
