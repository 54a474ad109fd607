"""The notebooks in notebooks/ are committed executed, and run top to bottom without a cell error.

The committed notebooks carry their outputs (the plots and tables show where the repository is
browsed), made by ``python -m experiments.notebooks``: the fast test checks that every code cell
was executed, in order, without an error, and that a cell that prints or plots has its output.
The slow test executes an in-memory copy of each notebook from scratch (nbclient; the committed
file is never written). The notebooks check their own numbers against independent references
(Bayes' rule by hand, a direct GP solve, the subset method recomputed from the score terms,
central finite differences, a grid search, a float64 Kalman filter and a wildfire loss recomputed
from the counters); a failed check is a cell error here. What the fresh run prints must match the
committed outputs up to the numbers in it, so committed outputs that no longer match the code fail.
"""

from __future__ import annotations

import copy
import re

import nbformat
import pytest

from experiments.notebooks import execute, notebook_paths

NOTEBOOKS = notebook_paths()
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _regenerate(path):
    return f"{path.name}: regenerate it with `python -m experiments.notebooks --only {path.stem}`"


def _code_cells(nb):
    return [cell for cell in nb.cells if cell.cell_type == "code"]


def _printed(cell):
    """What a cell showed, its numbers masked: (kind, text) per output; stderr left out (warnings vary by machine)."""
    shown = []
    for output in cell.outputs:
        if output.output_type == "stream":
            if output.name == "stdout":
                shown.append(("stdout", " ".join(NUMBER.sub("#", output.text).split())))
        else:
            shown.append((output.output_type, tuple(sorted(output.get("data", {})))))
    return shown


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
def test_notebook_is_committed_executed(path):
    nb = nbformat.read(path, as_version=4)
    cells = _code_cells(nb)
    counts = [cell.execution_count for cell in cells]
    assert counts == list(range(1, len(cells) + 1)), f"execution counts {counts}; {_regenerate(path)}"
    for number, cell in enumerate(cells, 1):
        where = f"code cell {number} ({cell.source.splitlines()[0]!r})"
        kinds = [o.output_type for o in cell.outputs]
        assert "error" not in kinds, f"{where} has an error output; {_regenerate(path)}"
        if "print(" in cell.source:
            assert any(o.get("name") == "stdout" for o in cell.outputs), f"{where} prints nothing; {_regenerate(path)}"
        images = sum("image/png" in o.get("data", {}) for o in cell.outputs)
        assert images >= cell.source.count("plt.show()"), f"{where}: {images} PNG figures; {_regenerate(path)}"
        assert "execution" not in cell.metadata, f"{where} carries execution timings; {_regenerate(path)}"
    assert "version" not in nb.metadata.get("language_info", {}), f"kernel metadata left; {_regenerate(path)}"


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path):
    committed = nbformat.read(path, as_version=4)
    pytest.importorskip("nbclient")
    first = committed.cells[0] if committed.cells[0].cell_type == "code" else committed.cells[1]
    assert "SEED = 0" in first.source and "import" in first.source
    nb = copy.deepcopy(committed)  # executed in memory: the committed file stays as it is
    for cell in _code_cells(nb):
        cell.outputs, cell.execution_count = [], None
    execute(nb)  # raises CellExecutionError naming the failing cell
    errors = [o for cell in _code_cells(nb) for o in cell.outputs if o.output_type == "error"]
    assert not errors
    for number, (fresh, kept) in enumerate(zip(_code_cells(nb), _code_cells(committed)), 1):
        assert _printed(fresh) == _printed(kept), f"code cell {number} prints otherwise now; {_regenerate(path)}"
