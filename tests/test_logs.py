"""CSV logs: round trip, and every malformed input is refused with a message naming it."""

import numpy as np
import pytest

from ladrc_jax.logs import Log, LogError, read_log, write_log


def _log(n=3000, dt=1e-3, qd=False):
    t = np.arange(n) * dt
    q = np.stack([np.sin(t), np.cos(2 * t)], -1)
    tau = np.stack([np.cos(t), 0.5 * np.sin(3 * t)], -1)
    return Log(t, q, tau, np.gradient(q, dt, axis=0) if qd else None, dt)


def _csv(tmp_path, text):
    p = tmp_path / "log.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize("qd", [False, True])
def test_round_trip(tmp_path, qd):
    log = _log(qd=qd)
    back = read_log(write_log(tmp_path / "log.csv", log))
    np.testing.assert_allclose(back.q, log.q, rtol=1e-9)
    np.testing.assert_allclose(back.tau, log.tau, rtol=1e-9)
    assert (back.qd is None) == (not qd)
    assert back.dt == pytest.approx(1e-3)


def test_extra_columns_are_ignored_and_jitter_is_resampled(tmp_path):
    log = _log()
    t = log.t + 2e-5 * np.sin(np.arange(log.t.size))  # 2 % jitter
    rows = "\n".join(
        f"{a},{b:.12g},{c},{d},{e},{f},9"
        for a, b, c, d, e, f in zip(["x"] * t.size, t, *log.q.T, *log.tau.T, strict=True)
    )
    back = read_log(_csv(tmp_path, "note,t,q1,q2,tau1,tau2,extra\n" + rows))
    np.testing.assert_allclose(back.t[1] - back.t[0], 1e-3, rtol=1e-3)
    np.testing.assert_allclose(
        back.q, np.stack([np.sin(back.t + t[0]), np.cos(2 * (back.t + t[0]))], -1), atol=1e-4
    )


def _text(log, drop=None, edit=None):
    cols = ["t", "q1", "q2", "tau1", "tau2"]
    data = np.concatenate([log.t[:, None], log.q, log.tau], 1)
    lines = [",".join(c for c in cols if c != drop)]
    for i, row in enumerate(data):
        cells = [f"{v:.10g}" for c, v in zip(cols, row, strict=True) if c != drop]
        if edit and i in edit:
            cells = edit[i](cells)
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda log: _text(log, drop="tau2"), "missing column(s) tau2"),
        (
            lambda log: _text(log, edit={10: lambda c: [c[0], "nan", *c[2:]]}),
            "NaN or inf values (rows 12)",
        ),
        (
            lambda log: _text(log, edit={5: lambda c: [c[0], "abc", *c[2:]]}),
            "row 7, column q1: 'abc'",
        ),
        (
            lambda log: _text(log, edit={100: lambda c: ["0.05", *c[1:]]}),
            "not strictly increasing at row 102",
        ),
        (
            lambda log: _text(log, edit={100: lambda c: [f"{float(c[0]) + 5e-4:.10g}", *c[1:]]}),
            "irregular sampling",
        ),
        (lambda log: _text(_log(n=500)), "too short: 500 samples over 0.499 s"),
        (lambda log: "", "empty file"),
    ],
)
def test_malformed_logs_are_refused_naming_the_problem(tmp_path, make, message):
    with pytest.raises(LogError) as exc:
        read_log(_csv(tmp_path, make(_log())))
    assert message in str(exc.value)
    assert "log.csv" in str(exc.value)
