"""The documentation runs: the Python blocks of docs/engine.md and README.md, and the
docstring examples of the loop engine and its rollouts."""

import doctest
import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import loop, rollout

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_engine_page_snippets_run_and_mean_what_they_say():
    blocks = python_blocks(ROOT / "docs" / "engine.md")
    assert len(blocks) == 2
    ns: dict = {}
    exec(blocks[0], ns)  # the reducer example
    out = lj.simulate(ns["arm"], ns["gains"], ns["ref"])
    np.testing.assert_allclose(ns["peak"], np.abs(np.asarray(out.u)).max(axis=0), rtol=1e-12)
    exec(blocks[1], ns)  # the replay controller: plays a logged torque back
    ctrl = ns["replay"](1e-3, "zoh")
    u_log = jnp.asarray(out.u)
    params, k = ctrl.init(ns["Replay"](u_log), jnp.zeros(2))
    for i in range(3):
        k, u, _ = ctrl.step(params, k, jnp.zeros(2), None, lambda c: (c, False))
        np.testing.assert_array_equal(u, u_log[i])


@pytest.mark.parametrize("module", [loop, rollout], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.slow  # 9.5 s rollouts and 256 of them; the engine page covers the same calls
def test_readme_quickstart_runs():
    blocks = python_blocks(ROOT / "README.md")
    ns: dict = {}
    exec(blocks[0], ns)
    assert np.all(np.isfinite(np.asarray(ns["rms"]))) and ns["rms"].shape == (256,)


def test_layout_lists_every_module_once():
    """docs/engine.md, "Layout": one line per module of ladrc_jax/ and tuning/, no stale one."""
    text = (ROOT / "docs" / "engine.md").read_text().split("## Layout", 1)[1]
    for package in ("ladrc_jax", "tuning"):
        part = text.split(f"`{package}/`", 1)[1].split("\n`", 1)[0]
        listed = re.findall(r"^- `(\w+\.py)`:", part, flags=re.M)
        files = sorted(p.name for p in (ROOT / package).glob("*.py"))
        assert sorted(listed) == files, package


def test_every_module_has_its_test_file():
    """docs/engine.md, "Layout": the tests of ``<package>/<module>.py`` live in
    ``tests/test_<module>.py``."""
    modules = [p.stem for package in ("ladrc_jax", "tuning")
               for p in (ROOT / package).glob("*.py") if p.stem != "__init__"]
    assert [m for m in modules if not (ROOT / "tests" / f"test_{m}.py").is_file()] == []
