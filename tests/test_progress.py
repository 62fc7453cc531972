"""The progress display: stages at once, refreshes while nothing happens, lines off a tty."""

import io
import time

import pytest

from tuning.progress import Progress


def test_stages_are_shown_at_once_and_refreshed_in_a_log():
    s = io.StringIO()
    with Progress(20, "tune x", stream=s, tty=False, interval=0.05) as p:
        p.stage("compiling the forward gradient")
        time.sleep(0.4)  # a compilation: no update comes
        p.update(1, "J=1")
        time.sleep(0.1)
        p.update(11, "J=0.5")
    lines = s.getvalue().splitlines()
    assert lines[0].startswith("tune x: compiling the forward gradient (")
    assert sum("compiling" in ln for ln in lines) >= 3  # refreshed while compiling
    first = next(ln for ln in lines if "iterating" in ln)
    assert "1/20" in first and "J=1" in first and "it/s" not in first
    assert "11/20" in lines[-1] and "it/s" in lines[-1] and "J=0.5" in lines[-1]
    rate = float(lines[-1].split(", ")[1].split(" it/s")[0])
    assert 0 < rate < 10 / 0.1  # 10 iterations in at least 0.1 s


def test_nothing_is_printed_by_a_command_that_fails_at_once():
    s = io.StringIO()
    with pytest.raises(RuntimeError):
        with Progress(5, "tune x", stream=s, tty=False, interval=10.0):
            raise RuntimeError("bad argument")
    assert s.getvalue() == ""


def test_terminal_line_is_rewritten_in_place_and_ended():
    s = io.StringIO()
    p = Progress(3, "tune x", stream=s, tty=True, interval=10.0)
    p.stage("timing the objective")
    p.update(1)
    p.close()
    p.close()  # twice: nothing more
    out = s.getvalue()
    assert out.count("\r") == 3 and out.endswith("\n") and out.count("\n") == 1


def test_interval_must_be_positive():
    with pytest.raises(ValueError, match="interval"):
        Progress(3, "x", stream=io.StringIO(), interval=0.0)


def test_quiet_stages_stay_off_a_log_and_an_error_clears_the_terminal_line():
    log, term = io.StringIO(), io.StringIO()
    with pytest.raises(ValueError):
        with Progress(5, "tune x", stream=log, tty=False, interval=0.01) as p:
            p.stage("building the objective", quiet=True)
            time.sleep(0.1)
            raise ValueError("bogus scenario")
    assert log.getvalue() == ""
    with pytest.raises(ValueError):
        with Progress(5, "tune x", stream=term, tty=True, interval=10.0) as p:
            p.stage("building the objective", quiet=True)
            raise ValueError("bogus scenario")
    assert "building" in term.getvalue() and term.getvalue().endswith("\r\x1b[K")


def test_a_quiet_stage_that_lasts_is_printed_in_a_log_too():
    s = io.StringIO()
    with Progress(5, "tune x", stream=s, tty=False, interval=10.0, quiet_after=0.2) as p:
        p.stage("building the objective", quiet=True)
        time.sleep(0.05)
        p.stage("checking the start against the loop constraints", quiet=True)
        time.sleep(0.6)  # a cold start compiles its check for seconds
        assert s.getvalue().startswith("tune x: checking the start")  # before it ends
        p.stage("compiling the reverse gradient")
    lines = s.getvalue().splitlines()
    assert [ln.split(" (")[0] for ln in lines] == [
        "tune x: checking the start against the loop constraints",
        "tune x: compiling the reverse gradient", "tune x: compiling the reverse gradient"]
    assert not any("building" in ln for ln in lines)  # it ended within quiet_after
    assert float(lines[0].split("(")[1].split(" s)")[0]) >= 0.2


def test_stages_after_the_iterations_keep_the_count_and_the_rate_of_the_iterations():
    s = io.StringIO()
    with Progress(3, "tune x", stream=s, tty=False, interval=0.05) as p:
        p.update(1)
        time.sleep(0.1)
        p.update(3)
        p.stage("figures")
        time.sleep(0.3)  # refreshed while the figures are drawn
    after = [ln for ln in s.getvalue().splitlines() if ln.startswith("tune x: figures")]
    assert len(after) >= 3 and all("3/3" in ln for ln in after)
    rates = {ln.split(", ")[1].split(" it/s")[0] for ln in after}
    assert len(rates) == 1 and 0 < float(rates.pop()) <= 2 / 0.1  # 2 iterations in >= 0.1 s
