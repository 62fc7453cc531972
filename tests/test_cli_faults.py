"""`ladrc-jax tune` under faults: damaged checkpoints, resumes that cannot continue,
signals. Every refusal exits 2 with one line, before any work, and overwrites nothing."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.cli import main
from tuning.checkpoint import Terminated, interrupt_on, raise_if_interrupted
from tuning.fit import fit
from tuning.objective import CustomObjective

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "--approach-time",
    "0.3",
    "--segment-time",
    "0.1",
    "--scenarios",
    "nominal@0.5",
    "--integrator",
    "euler",
    "--mode",
    "forward",
]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """The arrays and metadata of a real checkpoint (a quick run of the same loop)."""
    ck = tmp_path_factory.mktemp("ck") / "checkpoint.npz"
    obj = CustomObjective(lambda g, w: jnp.sum(jnp.log(g.wc) ** 2))
    fit(obj, lj.paper_gains()[0], steps=3, mode="forward", rollouts_per_grad=1.0, checkpoint=ck)
    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(str(arrays.pop("__meta__")))


def _write(path, arrays, meta):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez(f, **arrays, __meta__=np.asarray(json.dumps(meta)))


DAMAGE = {
    "truncated": lambda p, a, m: p.write_bytes(p.read_bytes()[:200]),
    "empty": lambda p, a, m: p.write_bytes(b""),
    "no_theta": lambda p, a, m: _write(p, {k: v for k, v in a.items() if k != "theta"}, m),
    "rpg_null": lambda p, a, m: _write(p, a, {**m, "rollouts_per_grad": None}),
    "theta_shape": lambda p, a, m: _write(p, {**a, "theta": np.zeros((1, 5))}, m),
    "iteration_negative": lambda p, a, m: _write(p, a, {**m, "iteration": -5}),
    "iteration_beyond": lambda p, a, m: _write(p, a, {**m, "iteration": 500}),
    "records_truncated": lambda p, a, m: _write(p, {**a, "rec_theta": a["rec_theta"][:-1]}, m),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_damaged_checkpoint_exits_2_with_the_message_and_nothing_is_overwritten(
    tmp_path, capsys, monkeypatch, checkpoint, kind
):
    ck = tmp_path / "out" / "checkpoint.npz"
    _write(ck, *checkpoint)
    DAMAGE[kind](ck, *checkpoint)
    before = {p.name: p.read_bytes() for p in ck.parent.iterdir()}

    def no_work(*args, **kwargs):
        raise AssertionError("the tuning problem was built before the checkpoint was checked")

    monkeypatch.setattr("tuning.tune.make_problem", no_work)  # refused before any work
    assert main(["tune", *TINY, "--resume", "--out", str(ck.parent)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("; remove it or run without --resume")
    assert f"checkpoint {ck} is unusable: " in err[0]
    assert {p.name: p.read_bytes() for p in ck.parent.iterdir()} == before


def test_runs_that_cannot_continue_are_refused_before_any_work(tmp_path, capsys, checkpoint):
    ck = tmp_path / "out" / "checkpoint.npz"
    _write(ck, *checkpoint)  # written in forward mode
    before = ck.read_bytes()
    assert main(["tune", *TINY, "--mode", "reverse", "--resume", "--out", str(ck.parent)]) == 2
    assert main(["tune", *TINY, "--out", str(ck.parent)]) == 2  # would replace it
    assert (
        main(["tune", *TINY, "--scenarios", "nominal", "nominal", "--out", str(tmp_path / "dup")])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert "mode='reverse' is not allowed on resume" in err[0]
    assert "of an earlier run exists" in err[1] and "--resume" in err[1]
    assert "nominal" in err[2] and "more than once" in err[2]
    assert ck.read_bytes() == before and not (tmp_path / "dup").exists()


def test_sigterm_is_handled_like_ctrl_c():
    with pytest.raises(Terminated) as exc, interrupt_on():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises at once
    assert exc.value.signum == signal.SIGTERM and isinstance(exc.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


@pytest.fixture
def sigint_handled():
    """SIGINT raising KeyboardInterrupt in this process, as in an interactive Python, whatever
    started pytest (a shell starts a background job with SIGINT ignored); restored after."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_a_signal_the_process_ignores_stays_ignored():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupt_on(signal.SIGINT, signal.SIGTERM):
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL  # taken
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    finally:
        signal.signal(signal.SIGINT, old)


class _SignalledWhileFinalised:
    """Sends ``signum`` to this process from its ``__del__``: the handler raises there, and
    Python drops an exception raised in a finaliser (it prints "Exception ignored")."""

    def __init__(self, signum):
        self.signum = signum

    def __del__(self):
        os.kill(os.getpid(), self.signum)
        sum(range(100_000))  # the handler runs at the next bytecode, still in here


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_signal_dropped_in_a_finaliser_is_raised_at_the_next_check(sigint_handled):
    with interrupt_on(signal.SIGINT):
        raise_if_interrupted()  # nothing received: nothing raised
        obj = _SignalledWhileFinalised(signal.SIGINT)
        del obj  # its Terminated is dropped, and the block goes on
        with pytest.raises(Terminated) as exc:
            raise_if_interrupted()
    assert exc.value.signum == signal.SIGINT
    raise_if_interrupted()  # the block is closed: nothing pending


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_tune_ends_130_on_a_ctrl_c_dropped_while_the_objective_is_built(tmp_path, capsys,
                                                                         monkeypatch,
                                                                         sigint_handled):
    from tuning import tune as tn

    def dropped(*a, **k):  # Ctrl-C lands in a finaliser: the build returns as if nothing came
        obj = _SignalledWhileFinalised(signal.SIGINT)
        del obj
        return None

    monkeypatch.setattr(tn, "make_problem", dropped)
    assert main(["tune", *TINY, "--out", str(tmp_path / "x")]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("ladrc-jax tune: interrupted; nothing saved (interrupted before the first"
                       " checkpoint)")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


# the command line with SIGINT raising KeyboardInterrupt, as started from an interactive
# shell, even where pytest runs as a background job (which starts with SIGINT ignored, and
# its children inherit that)
_CLI_WITH_CTRL_C = ("import runpy, signal;"
                    " signal.signal(signal.SIGINT, signal.default_int_handler);"
                    " runpy.run_module('ladrc_jax.cli', run_name='__main__', alter_sys=True)")


def _tune(out, *extra):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("JAX_ENABLE_X64", None)
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            _CLI_WITH_CTRL_C,
            "tune",
            *TINY,
            "--iterations",
            "6",
            "--checkpoint-every",
            "1",
            "--baseline",
            "none",
            "--no-constraints",
            "--out",
            str(out),
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for(path: Path, proc, timeout=300.0):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None and time.monotonic() - t0 < timeout
        time.sleep(0.05)


@pytest.mark.slow
def test_tune_signals_sigkill_sigterm_then_resume_equals_the_uninterrupted_run(tmp_path):
    rng = np.random.default_rng(5)
    out = tmp_path / "split"
    ck = out / "checkpoint.npz"
    # SIGINT before the first checkpoint (at the progress line that precedes the start's
    # evaluation; warm, the whole run can end within 3 s): nothing saved, and it says so
    proc = _tune(out)
    for line in proc.stderr:
        if "compiling the" in line:
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "nothing saved" in err and not ck.exists(), err
    # SIGKILL twice at random points after a checkpoint, SIGTERM once: state saved, 143
    for k, sig in enumerate((signal.SIGKILL, signal.SIGKILL, signal.SIGTERM)):
        proc = _tune(out, *(["--resume"] if ck.exists() else []))
        if k == 0:
            _wait_for(ck, proc)
        else:  # its first progress line: the handlers are in place (not the imports)
            proc.stderr.readline()
        time.sleep(float(rng.uniform(0.0, 2.0)))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0:
            break
        assert proc.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 143), err
        if sig == signal.SIGTERM:
            assert "state saved" in err
    proc = _tune(out, "--resume")
    assert proc.wait(timeout=600) == 0
    whole = tmp_path / "whole"
    assert _tune(whole).wait(timeout=600) == 0
    a, b = (json.loads((d / "report.json").read_text()) for d in (out, whole))
    assert a["iterations"] == b["iterations"] == 6
    for key in ("wc", "wo", "b0"):
        np.testing.assert_allclose(a["final"]["gains"][key], b["final"]["gains"][key], rtol=1e-6)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
