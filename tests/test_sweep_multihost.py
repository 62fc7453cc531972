"""The multi-process path of the sweep: 2 processes joined by jax.distributed on 127.0.0.1
(one CPU device each) give results bit-identical to one process."""

import numpy as np

from tuning import sweep_multihost as mh


def test_two_processes_match_one_bit_for_bit(tmp_path):
    many, one = tmp_path / "many.npz", tmp_path / "one.npz"
    mh.launch(2, many)
    mh.launch(1, one)
    assert mh.identical(many, one)
    with np.load(one) as r:  # a real result: 4 points, finite metrics
        assert r["rms_error_m"].shape == (2, 2) and np.all(np.isfinite(r["rms_error_m"]))


def test_identical_detects_a_one_bit_change(tmp_path):
    a = np.linspace(0.0, 1.0, 5, dtype=np.float32)
    b = a.copy()
    b.view(np.int32)[2] ^= 1
    np.savez(tmp_path / "a.npz", x=a)
    np.savez(tmp_path / "b.npz", x=b)
    assert mh.identical(tmp_path / "a.npz", tmp_path / "a.npz")
    assert not mh.identical(tmp_path / "a.npz", tmp_path / "b.npz")
