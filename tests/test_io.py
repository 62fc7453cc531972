import json
import math
import os

import pytest

from ladrc_jax.io import atomic_write, json_safe, text_value, write_json


def test_write_json_is_strict_and_atomic(tmp_path):
    p = write_json(tmp_path / "a" / "m.json", {"x": math.inf, "y": [1.0, math.nan], "z": 2})
    assert json.loads(p.read_text()) == {"x": None, "y": [1.0, None], "z": 2}
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(p).st_mode & 0o777 == 0o666 & ~umask  # as open() would, not mkstemp's 0600
    assert [f.name for f in p.parent.iterdir()] == ["m.json"]


def test_failed_write_leaves_nothing(tmp_path):
    def boom(f):
        f.write("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "out.txt", boom)
    assert list(tmp_path.iterdir()) == []


def test_json_safe_converts_numpy():
    import numpy as np

    assert json_safe({"a": np.array([1.0, np.inf])}) == {"a": [1.0, None]}


def test_text_value_follows_the_json_convention():
    import numpy as np

    for v in (True, False, None, math.inf, math.nan, np.bool_(True), np.float32(np.inf)):
        expected = {True: "true", False: "false"}.get(json_safe(v), "—")
        assert text_value(v) == expected, v
    assert text_value(0.12345, ".2f") == "0.12" and text_value("pid") == "pid"


def test_save_figure_writes_a_small_palette_png_that_looks_the_same(tmp_path):
    import io as _io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image

    from ladrc_jax.io import save_figure

    fig, ax = plt.subplots()
    t = np.linspace(0, 10, 2000)
    for k in range(4):
        ax.plot(t, np.sin(t * (k + 1)), label=str(k))
    ax.legend()
    path = save_figure(fig, tmp_path / "f.png", dpi=80)
    direct = _io.BytesIO()
    fig.savefig(direct, format="png", dpi=80)
    plt.close(fig)
    saved = Image.open(path)
    assert saved.mode == "P" and path.stat().st_size < len(direct.getvalue())
    a = np.asarray(saved.convert("RGB"), float)
    b = np.asarray(Image.open(direct).convert("RGB"), float)
    assert a.shape == b.shape and np.mean(np.abs(a - b)) < 1.0  # of 255
