"""Regenerate the committed outputs of the notebooks in notebooks/.

    python -m experiments.notebooks              # every notebook, in order
    python -m experiments.notebooks --only 04    # one notebook (a name, a stem or its number)

Each notebook runs top to bottom in a fresh ``python3`` kernel (this interpreter) started in
notebooks/, with this checkout first on the kernel's path, the matplotlib inline backend and
PNG figures at a fixed dpi. The outputs are written back in place; the notebook's metadata
stays as committed (no kernel or Python version) and no execution timings are recorded, so
rerunning it on unchanged code changes only what the notebooks print that depends on the
machine (elapsed times). A cell error stops the run and leaves that notebook's file as it was.
``tests/test_notebooks.py`` uses the same execution on an in-memory copy.
"""

from __future__ import annotations

import argparse
import copy
import os
import pathlib
import sys
import time

import nbformat

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
CELL_TIMEOUT_S = 600  # per cell; the longest cell (05's training) takes a few minutes on a loaded 2-core machine
FIGURE_DPI = 100
# PNG figures at FIGURE_DPI (IPython saves an inline figure at the figure's own dpi)
KERNEL_ARGS = ["--InlineBackend.figure_formats=png", f"--InlineBackend.rc=figure.dpi={FIGURE_DPI}"]


def notebook_paths() -> list[pathlib.Path]:
    """The numbered notebooks, in order."""
    return sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def kernel_manager():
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


def kernel_env() -> dict[str, str]:
    """The kernel's environment: this checkout first on the path, inline figures, a fixed hash seed."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    env["PYTHONHASHSEED"] = "0"
    return env


def execute(nb: nbformat.NotebookNode, timeout: int = CELL_TIMEOUT_S) -> nbformat.NotebookNode:
    """Run ``nb`` in place from a fresh kernel in notebooks/; raises CellExecutionError on a cell error."""
    import nbclient

    client = nbclient.NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        km=kernel_manager(),
        extra_arguments=list(KERNEL_ARGS),
        record_timing=False,
        coalesce_streams=True,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    client.execute(env=kernel_env())
    return nb


def strip_volatile(nb: nbformat.NotebookNode, metadata: dict) -> nbformat.NotebookNode:
    """Put back the committed notebook metadata and drop per-cell execution records."""
    nb.metadata = metadata
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type == "code":
            for output in cell.outputs:
                output.get("metadata", {}).pop("execution", None)
    return nb


def regenerate(path: pathlib.Path, timeout: int = CELL_TIMEOUT_S) -> float:
    """Execute the notebook at ``path`` and write it back with its outputs; returns the seconds taken."""
    start = time.perf_counter()
    nb = nbformat.read(path, as_version=4)
    metadata = copy.deepcopy(nb.metadata)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    strip_volatile(execute(nb, timeout), metadata)
    nbformat.validate(nb)
    nbformat.write(nb, path)
    return time.perf_counter() - start


def select(only: str | None) -> list[pathlib.Path]:
    paths = notebook_paths()
    if only is None:
        return paths
    chosen = [p for p in paths if only in (p.name, p.stem, p.stem.split("_", 1)[0])]
    if not chosen:
        raise SystemExit(f"no notebook {only!r}; there are: {', '.join(p.stem for p in paths)}")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", metavar="NAME", help="one notebook: 04, 04_wildfire or 04_wildfire.ipynb")
    parser.add_argument("--timeout", type=int, default=CELL_TIMEOUT_S, help="seconds per cell (default %(default)s)")
    args = parser.parse_args(argv)
    for path in select(args.only):
        print(f"{path.relative_to(ROOT)}: running", flush=True)
        seconds = regenerate(path, args.timeout)
        size = path.stat().st_size / 1e6
        print(f"{path.relative_to(ROOT)}: written in {seconds:.0f} s, {size:.2f} MB", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
