"""Every notebook runs top to bottom from a fresh kernel and produces at least one figure."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_notebooks_exist():
    assert {p.name[:2] for p in NOTEBOOKS} >= {"01", "02", "03"}


def _execute(path, tmp_path, monkeypatch, quick: bool):
    monkeypatch.setenv("LADRC_JAX_QUICK", "1" if quick else "0")
    # the kernel runs in tmp_path; notebooks find the repository's files through this
    monkeypatch.setenv("LADRC_JAX_ROOT", str(Path(__file__).parent.parent))
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={
        "metadata": {"path": str(tmp_path)}}).execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert images, f"{path.name} produced no figure"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    """Every cell, with the notebooks' short settings (LADRC_JAX_QUICK=1: fewer iterations
    and sweep points, the same code)."""
    _execute(path, tmp_path, monkeypatch, quick=True)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes_in_full(path, tmp_path, monkeypatch):
    _execute(path, tmp_path, monkeypatch, quick=False)
