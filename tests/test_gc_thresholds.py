"""The collector's thresholds: set for a block, restored after it, and around the command line."""

import gc

import pytest

from ladrc_jax import cli
from ladrc_jax.gc_thresholds import THRESHOLDS, fewer_collections


@pytest.fixture
def default_thresholds():
    """Python's default thresholds for the test (the suite runs with ``THRESHOLDS``)."""
    before = gc.get_threshold()
    gc.set_threshold(700, 10, 10)
    yield (700, 10, 10)
    gc.set_threshold(*before)


def test_the_block_runs_with_the_thresholds_and_restores_the_ones_before(default_thresholds):
    with fewer_collections() as inside:
        assert gc.get_threshold() == inside == THRESHOLDS
        with fewer_collections((5000, 20, 30)):
            assert gc.get_threshold() == (5000, 20, 30)
        assert gc.get_threshold() == THRESHOLDS
    assert gc.get_threshold() == default_thresholds


def test_the_thresholds_are_restored_when_the_block_raises(default_thresholds):
    with pytest.raises(RuntimeError, match="inside"):
        with fewer_collections():
            raise RuntimeError("inside")
    assert gc.get_threshold() == default_thresholds


def test_a_command_runs_with_the_thresholds_and_leaves_the_process_as_it_was(
    default_thresholds, monkeypatch
):
    seen = []
    monkeypatch.setattr(cli, "_main", lambda argv: seen.append(gc.get_threshold()) or 7)
    assert cli.main(["demo"]) == 7
    assert seen == [THRESHOLDS]
    assert gc.get_threshold() == default_thresholds
    # a real command refused by its parser (exit status 2): the thresholds restored too
    monkeypatch.undo()
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--dt", "-1"])
    assert exc.value.code == 2
    assert gc.get_threshold() == default_thresholds
