"""Every notebook in notebooks/ runs top to bottom without a cell error (nbclient).

The notebooks check their own numbers against independent references (Bayes' rule by
hand, a direct GP solve, the subset method recomputed from the score terms, central
finite differences, a grid search, a float64 Kalman filter and a wildfire loss recomputed
from the counters); a failed check is a cell error here. The committed notebooks carry no
outputs.
"""

from __future__ import annotations

import pathlib
import sys

import nbformat
import pytest

nbclient = pytest.importorskip("nbclient")

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def _kernel_manager():
    """A kernel manager that starts ``python3`` with this interpreter (the venv)."""
    from jupyter_client.manager import KernelManager

    manager = KernelManager(kernel_name="python3")
    try:
        manager.kernel_spec  # noqa: B018  (raises when no spec is installed)
    except Exception:  # no kernelspec: launch ipykernel from this interpreter directly
        manager = KernelManager(
            kernel_cmd=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
        )
    return manager


def test_the_notebooks_exist():
    names = [p.name for p in NOTEBOOKS]
    assert names == [
        "01_tiger_and_planners.ipynb",
        "02_sensor_placement.ipynb",
        "03_differentiable_scores.ipynb",
        "04_wildfire.ipynb",
        "05_learned_scores.ipynb",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stripped(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: outputs left"


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path):
    nb = nbformat.read(path, as_version=4)
    first = nb.cells[0] if nb.cells[0].cell_type == "code" else nb.cells[1]
    assert "SEED = 0" in first.source and "import" in first.source
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        km=_kernel_manager(),
        resources={"metadata": {"path": str(ROOT)}},
    )
    client.execute()  # raises CellExecutionError naming the failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
