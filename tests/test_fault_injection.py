"""SIGKILL at random points of a checkpointed run, resume, and the uninterrupted result.

The child process runs ``fit`` with a checkpoint after every iteration and prints each
iteration; the parent kills it (SIGKILL: no handler runs, a write may be cut anywhere) a
random time after a random iteration, then starts it again with ``resume=True``; the last
resume runs in the test process and completes. The result must equal the uninterrupted run
and no temporary file may be left.
The seed is fixed, so the kill points are the same on every run.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ladrc_jax as lj
from tuning.fit import fit

ROOT = Path(__file__).resolve().parents[1]
STEPS = 12
OBJECTIVE = """
import jax.numpy as jnp
from tuning.objective import CustomObjective

def valley(g, w):
    x = jnp.log(g.wc) - jnp.log(40.0)
    y = jnp.log(g.b0) - jnp.log(30.0)
    return jnp.sum((1 - x) ** 2 + 10.0 * (y - x**2) ** 2)

objective = CustomObjective(valley)
"""
KW = dict(steps=STEPS, mode="forward", rollouts_per_grad=2.0, freeze=("wo",))
CHILD = (
    OBJECTIVE
    + f"""
import sys, time
import numpy as np
import ladrc_jax as lj
from tuning.fit import fit

def tick(i, info):
    print(i, flush=True)
    time.sleep(0.02)

h = fit(objective, lj.paper_gains()[0], checkpoint=sys.argv[1], checkpoint_every=1,
        resume=sys.argv[2] == "1", callback=tick, **{KW!r})
"""
)


def _child(ck: Path, resume: bool) -> subprocess.Popen:
    env = {**os.environ, "JAX_ENABLE_X64": "1", "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(ck), "1" if resume else "0"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def _kill_and_resume(tmp_path, kills: int, seed: int):
    """Run the child ``kills`` times, each SIGKILLed at a random point, then finish the run
    in this process with ``resume=True``; returns (resumed history, uninterrupted history)."""
    ns: dict = {}
    exec(OBJECTIVE, ns)
    rng = np.random.default_rng(seed)
    ck = tmp_path / "ck.npz"
    for k in range(kills):
        proc = _child(ck, k > 0 and ck.exists())
        kill_after = int(rng.integers(1, STEPS // 2))
        for n, _ in enumerate(proc.stdout, start=1):
            if n == kill_after:
                time.sleep(float(rng.uniform(0.0, 0.03)))  # anywhere in the next iteration
                proc.send_signal(signal.SIGKILL)
                break
        proc.wait(timeout=120)
        assert proc.returncode == -signal.SIGKILL
    resumed = fit(ns["objective"], lj.paper_gains()[0], checkpoint=ck, resume=True, **KW)
    return resumed, fit(ns["objective"], lj.paper_gains()[0], **KW)


def test_sigkill_at_a_random_point_then_resume_equals_the_uninterrupted_run(tmp_path):
    resumed, full = _kill_and_resume(tmp_path, kills=1, seed=11)
    assert resumed.iterations == full.iterations == STEPS
    np.testing.assert_allclose(resumed.theta, full.theta, rtol=1e-12, atol=0)
    np.testing.assert_allclose(resumed.rollouts, full.rollouts)
    assert [p.name for p in tmp_path.iterdir()] == ["ck.npz"]  # no temporary file left


@pytest.mark.slow
def test_sigkill_at_several_random_points(tmp_path):
    resumed, full = _kill_and_resume(tmp_path, kills=3, seed=12)
    np.testing.assert_allclose(resumed.theta, full.theta, rtol=1e-12, atol=0)
    assert [p.name for p in tmp_path.iterdir()] == ["ck.npz"]
