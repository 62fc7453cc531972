"""Checkpoints: bitwise round trip, atomic writes, interrupt + resume == uninterrupted."""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
import ladrc_jax.io as lio
from ladrc_jax.errors import InputError
from tuning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from tuning.fit import fit
from tuning.objective import CustomObjective

LAD, _ = lj.paper_gains("simulation")


def _rosenbrock():
    """A curved valley in (log wc, log b0): Adam's path through it depends on its moments."""
    def f(g, w):
        x = jnp.log(g.wc) - jnp.log(40.0)
        y = jnp.log(g.b0) - jnp.log(30.0)
        return jnp.sum((1 - x) ** 2 + 10.0 * (y - x**2) ** 2)
    return CustomObjective(f)


def test_round_trip_is_bitwise(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {"a": rng.normal(size=(3, 4)), "b": rng.normal(size=5).astype(np.float32),
              "c": np.arange(4)}
    path = save_checkpoint(tmp_path / "ck.npz", arrays, {"iteration": 3, "x": [1.5, None]})
    got, meta = load_checkpoint(path)
    assert meta["iteration"] == 3 and meta["x"] == [1.5, None]
    for k, v in arrays.items():
        assert got[k].dtype == v.dtype
        np.testing.assert_array_equal(got[k], v)
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not a tuning checkpoint"):
        load_checkpoint(tmp_path / "other.npz")


def test_interrupted_write_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "ck.npz"
    save_checkpoint(path, {"a": np.ones(3)}, {"iteration": 1})
    before = path.read_bytes()

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(lio.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"a": np.zeros(10_000)}, {"iteration": 2})
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["ck.npz"]  # no temporary file left behind


def test_interrupt_then_resume_equals_an_uninterrupted_run(tmp_path):
    obj = _rosenbrock()
    kw = dict(steps=25, mode="forward", rollouts_per_grad=2.0, freeze=("wo",))
    full = fit(obj, LAD, **kw)

    ck = tmp_path / "run" / "ck.npz"

    def ctrl_c(i, info):
        if i == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit(obj, LAD, checkpoint=ck, checkpoint_every=5, callback=ctrl_c, **kw)
    assert os.listdir(ck.parent) == ["ck.npz"]
    _, meta = load_checkpoint(ck)
    assert meta["iteration"] == 7 and meta["stop_reason"] == "interrupted"

    resumed = fit(obj, LAD, checkpoint=ck, resume=True, **kw)
    assert resumed.iterations == full.iterations == 25
    np.testing.assert_allclose(resumed.theta, full.theta, rtol=1e-6, atol=0)
    for a, b in zip(resumed.final_gains[:3], full.final_gains[:3], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    np.testing.assert_allclose(resumed.rollouts, full.rollouts)
    assert full.final_objective < 0.1 * full.objective[0]  # the run did go somewhere

    # a finished run resumes to the same end without further iterations
    again = fit(obj, LAD, checkpoint=ck, resume=True, **kw)
    np.testing.assert_array_equal(again.theta, resumed.theta)


def test_resume_refuses_a_checkpoint_of_another_run(tmp_path):
    obj = _rosenbrock()
    ck = tmp_path / "ck.npz"
    fit(obj, LAD, steps=3, mode="forward", rollouts_per_grad=1.0, checkpoint=ck,
        meta={"lr": 0.05})
    with pytest.raises(ValueError, match="different run"):
        fit(obj, LAD, steps=5, mode="forward", rollouts_per_grad=1.0, checkpoint=ck,
            resume=True, meta={"lr": 0.1})
    with pytest.raises(ValueError, match="different run"):
        fit(obj, LAD, steps=5, mode="forward", rollouts_per_grad=1.0, checkpoint=ck,
            resume=True, freeze=("b0",), meta={"lr": 0.05})


# ---------------------------------------------------------------------------------------
# damaged checkpoints: every one is refused with the same one-line message, left unchanged

KW = dict(steps=6, mode="forward", rollouts_per_grad=1.0, freeze=("wo",))


def _damage(kind, arrays, meta):
    a, m = dict(arrays), dict(meta)
    if kind == "no_theta":
        del a["theta"]
    elif kind == "rpg_null":
        m["rollouts_per_grad"] = None
    elif kind == "theta_shape":
        a["theta"] = np.zeros((1, a["theta"].shape[1] + 1))
    elif kind == "iteration_negative":
        m["iteration"] = -5
    elif kind == "iteration_beyond":
        m["iteration"] = 500
    elif kind == "records_truncated":
        a["rec_objective"] = a["rec_objective"][:-2]
    elif kind == "theta_nan":
        a["theta"] = np.full_like(a["theta"], np.nan)
    elif kind == "old_version":
        m["version"] = 1
    return a, m


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    ck = tmp_path_factory.mktemp("ck") / "ck.npz"
    fit(_rosenbrock(), LAD, checkpoint=ck, checkpoint_every=2, **{**KW, "steps": 4})
    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(str(arrays.pop("__meta__")))


@pytest.mark.parametrize("kind", ["truncated", "empty", "no_theta", "rpg_null", "theta_shape",
                                  "iteration_negative", "iteration_beyond",
                                  "records_truncated", "theta_nan", "old_version"])
def test_damaged_checkpoints_are_refused_and_left_alone(tmp_path, saved_run, kind):
    ck = tmp_path / "ck.npz"
    arrays, meta = saved_run
    np.savez(ck, **arrays, __meta__=np.asarray(json.dumps(meta)))
    if kind == "truncated":
        ck.write_bytes(ck.read_bytes()[:300])
    elif kind == "empty":
        ck.write_bytes(b"")
    else:
        bad_arrays, bad_meta = _damage(kind, arrays, meta)
        np.savez(ck, **bad_arrays, __meta__=np.asarray(json.dumps(bad_meta)))
    before = ck.read_bytes()
    with pytest.raises(CheckpointError, match=rf"checkpoint {ck} is unusable: .+; remove it or"
                                              " run without --resume$"):
        fit(_rosenbrock(), LAD, checkpoint=ck, resume=True, **KW)
    assert ck.read_bytes() == before


def test_stale_temporaries_are_removed_and_a_mode_change_is_refused(tmp_path):
    ck = tmp_path / "ck.npz"
    stale = tmp_path / ".ck.npz.abc123.tmp"  # what a SIGKILL during a write leaves
    stale.write_bytes(b"partial")
    other = tmp_path / ".other.npz.x.tmp"
    other.write_bytes(b"")
    fit(_rosenbrock(), LAD, checkpoint=ck, **{**KW, "steps": 2})
    assert not stale.exists() and other.exists()
    with pytest.raises(InputError, match="written in forward mode; mode='reverse' is not"):
        fit(_rosenbrock(), LAD, checkpoint=ck, resume=True, **{**KW, "mode": "reverse"})
    again = fit(_rosenbrock(), LAD, checkpoint=ck, resume=True, **{**KW, "mode": "auto"})
    assert again.mode == "forward" and again.iterations == KW["steps"]


def test_resume_and_fresh_runs_are_checked_before_any_work(tmp_path, saved_run):
    from tuning.run_state import check_fresh, check_resume

    ck = tmp_path / "ck.npz"
    with pytest.raises(InputError, match="no checkpoint"):
        check_resume(ck)
    arrays, meta = saved_run
    np.savez(ck, **arrays, __meta__=np.asarray(json.dumps(meta)))
    assert check_resume(ck, "forward", 10)["iteration"] == 4
    with pytest.raises(InputError, match="mode='reverse' is not allowed on resume"):
        check_resume(ck, "reverse")
    with pytest.raises(InputError, match="at iteration 4, beyond steps=3"):
        check_resume(ck, "auto", 3)
    with pytest.raises(InputError, match="of an earlier run exists"):
        check_fresh(ck)
    check_fresh(ck, force=True)
    assert not ck.exists()
    check_fresh(ck)  # nothing there: a fresh run may start
