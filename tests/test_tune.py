"""The steps of a tuning run (``tuning.tune``): the feasible start is kept on disk."""

import numpy as np
from helpers import TUNING_SHORT_PLAN

import ladrc_jax as lj
from ladrc_jax import value_cache as vc
from tuning import tune as tn
from tuning.constraints import Constraints
from tuning.objective import ObjectiveConfig


def _problem():
    return tn.make_problem(
        lj.ArmParams(), ["nominal@0.5"], seed=0, plan=TUNING_SHORT_PLAN,
        config=ObjectiveConfig(), constraints=Constraints(), source="test_tune",
        reference=lambda: lj.octagon_reference(plan=TUNING_SHORT_PLAN))


def test_a_later_run_reads_the_feasible_start_instead_of_restoring_again(tmp_path, monkeypatch):
    import sys

    tp = sys.modules["tuning.parameterization"]  # the package exports a function of that name

    calls = []
    real = tp.check_start

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(tp, "check_start", counted)
    lad, _ = lj.paper_gains()
    before = vc.value_cache_dir()
    vc.enable_value_cache(tmp_path)
    try:
        problem = _problem()
        first = tn.feasible_start(problem, "ladrc", lad, "refuse", "simulation").gains
        problem.cache.clear()  # as a new process would start
        second = tn.feasible_start(problem, "ladrc", lad, "refuse", "simulation").gains
    finally:
        vc.enable_value_cache(before) if before is not None else vc.disable_value_cache()
    assert len(calls) == 1 and len(list(tmp_path.glob("feasible_start-*.npz"))) == 1
    assert not np.array_equal(np.asarray(first.wc), np.asarray(lad.wc))  # it was restored
    for f in first._fields:
        assert np.asarray(getattr(first, f)).tobytes() == np.asarray(getattr(second, f)).tobytes()
