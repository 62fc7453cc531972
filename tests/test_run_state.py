"""A tuning run's state and its checkpoint: the round trip of a loop state, and every check
that refuses a file or a continuation before any work, naming the first problem."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import ladrc_jax as lj
from tuning import run_state as rs
from tuning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

K, N, ITERATIONS = 2, 3, 2
FP = {"kind": "ladrc", "members": K, "user": {"seed": 0}}


def _state(dtype=np.float64):
    rng = np.random.default_rng(0)
    opt = optax.adam(1e-2)
    rec = {k: [] for k in rs.REC_KEYS}
    theta = rng.normal(size=(K, N)).astype(dtype)
    st = None
    for i in range(ITERATIONS + 1):
        theta = theta + 0.1
        st = rs.LoopState(i, jnp.asarray(theta), jnp.asarray(rng.random(K), dtype),
                          jnp.asarray(rng.normal(size=(K, N)), dtype), jnp.ones(K, dtype),
                          _opt_state(opt, theta), jnp.ones(K, dtype), 7.0 * (i + 1),
                          0.5 * i, rec)
        rs.record(rec, st, np.ones(K, bool), np.ones(K, dtype), np.ones(K, dtype))
    return st, opt


def _opt_state(opt, theta):
    return jax.vmap(opt.init)(jnp.asarray(theta))  # one optimiser state per member


@pytest.fixture
def saved(tmp_path):
    st, opt = _state()
    path = tmp_path / "run.ckpt.npz"
    rs.save_state(path, st, FP, "forward", 7.0, "steps")
    return path, st, opt


def test_a_saved_state_loads_back_bit_for_bit(saved):
    path, st, opt = saved
    back, meta = rs.load_state(path, FP, _opt_state(opt, st.theta), jnp.float64, None,
                               "forward")
    assert back.iteration == ITERATIONS and back.rollouts == 21.0 and back.elapsed == 1.0
    assert meta["stop_reason"] == "steps" and meta["rollouts_per_grad"] == 7.0
    for a, b in zip(back[1:5] + (back.scale,), st[1:5] + (st.scale,), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree_util.tree_leaves(back.opt_state),
                    jax.tree_util.tree_leaves(st.opt_state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert len(back.rec["objective"]) == ITERATIONS + 1
    np.testing.assert_array_equal(back.rec["theta"][-1], np.asarray(st.theta))


def _rewrite(path, change):
    arrays, meta = load_checkpoint(path)
    change(arrays, meta)
    save_checkpoint(path, arrays, meta)


@pytest.mark.parametrize("change, why", [
    (lambda a, m: m.update(iteration=-1), "'iteration' is -1; expected an integer >= 0"),
    (lambda a, m: m.update(mode="sideways"), "'mode' is 'sideways'"),
    (lambda a, m: m.update(rollouts_per_grad=0.0), "'rollouts_per_grad' is 0.0"),
    (lambda a, m: m.pop("fingerprint"), "'fingerprint' is missing"),
    (lambda a, m: a.pop("grad"), "['grad'] missing"),
    (lambda a, m: a.update(radius=np.ones(K + 1)), "'radius' has shape (3,); expected (2,)"),
    (lambda a, m: a.update(rec_objective=a["rec_objective"][:-1]),
     "'rec_objective' has shape (2, 2); expected (3, 2)"),
    (lambda a, m: a.update(theta=a["theta"].astype(np.int64)), "'theta' has dtype int64"),
    (lambda a, m: a["grad"].__setitem__((0, 0), np.nan), "'grad' holds NaN or inf"),
    (lambda a, m: a.update(theta=a["theta"] + 1.0), "'theta' differs from the record"),
    (lambda a, m: m.update(rollouts=99.0), "'rollouts' 99.0 differs from the record"),
])
def test_an_inconsistent_checkpoint_is_refused_naming_the_first_problem(saved, change, why):
    path = saved[0]
    _rewrite(path, change)
    with pytest.raises(CheckpointError) as exc:
        rs.check_resume(path)
    assert why in exc.value.why and str(path) in str(exc.value)


def test_a_resume_that_cannot_continue_is_refused(saved, tmp_path):
    path, st, opt = saved
    assert rs.check_resume(path, "auto", steps=ITERATIONS)["iteration"] == ITERATIONS
    with pytest.raises(lj.InputError, match="forward mode; mode='reverse' is not allowed"):
        rs.check_resume(path, "reverse")
    with pytest.raises(lj.InputError, match="beyond steps=1; allowed steps >= 2"):
        rs.check_resume(path, steps=1)
    with pytest.raises(lj.InputError, match="no checkpoint"):
        rs.check_resume(tmp_path / "none.npz")
    template = _opt_state(opt, st.theta)
    with pytest.raises(lj.InputError, match=r"different run \(differs in \['user'\]\)"):
        rs.load_state(path, {**FP, "user": {"seed": 1}}, template, jnp.float64, None, "auto")
    one = _opt_state(opt, st.theta[:1])
    with pytest.raises(lj.InputError, match="holds 2 member"):
        rs.load_state(path, FP, one, jnp.float64, None, "forward")
    with pytest.raises(lj.InputError, match="in float32"):
        rs.load_state(path, FP, template, jnp.float32, None, "forward")


def test_a_fresh_run_keeps_an_earlier_checkpoint_unless_forced(saved):
    path = saved[0]
    with pytest.raises(lj.InputError, match="continue it with --resume"):
        rs.check_fresh(path)
    assert path.exists()
    rs.check_fresh(path, force=True)
    assert not path.exists()
    rs.check_fresh(path)  # nothing there: nothing to refuse
