"""Table 1 of the paper: sensor-placement scores of PA-POMCPOW, POMCPOW, POMCP and Greedy.

    python -m experiments.table1            # the full table: specs/table1*.json, resumable
    python -m experiments.table1 --quick    # the README's main job: a small version

The full run is two resumable sweeps (``experiments/specs/table1.json`` for the three
planners x grids x budgets, ``table1_greedy.json`` for Greedy, which does not search) into
``results/table1/``; killed and restarted, it continues where it stopped. ``--quick``
runs grid 25, 100 simulator calls per step and ``--seeds`` seeds (default 4) of all four
planners and prints the same table; its records go to ``--out-dir`` (kept) or to a
temporary folder that is removed afterwards. After the sweeps, it prints the report of
:mod:`pajax.experiment.report` (scores, first-step tree depth when the budget 500 is present,
and time per simulation) and where the records are.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import shutil
import sys
import tempfile

from pajax.experiment import report
from pajax.sweep import parse_spec, run_sweep, spec_root

__all__ = ["main", "quick_specs", "full_specs"]

SPEC_DIR = os.path.join(os.path.dirname(__file__), "specs")
ROOT = spec_root(os.path.join(SPEC_DIR, "table1.json"))  # where the specs' relative outputs live


def _load(name: str) -> dict:
    with open(os.path.join(SPEC_DIR, name)) as f:
        return json.load(f)


def full_specs() -> list[dict]:
    return [_load("table1.json"), _load("table1_greedy.json")]


def quick_specs(out_dir: str, seeds: int, grid: int = 25, budget: int = 100) -> list[dict]:
    """The full specs cut down to one grid, one budget and a few seeds."""
    specs = []
    for spec in full_specs():
        spec = copy.deepcopy(spec)
        spec["name"] += "_quick"
        spec["tasks"] = [{"name": "sensor_placement", "grid": grid}]
        if spec["budgets"] != [1]:
            spec["budgets"] = [budget]
        spec["seeds"] = {"start": 0, "count": seeds}
        spec["batch_size"] = seeds
        spec["output"] = os.path.join(out_dir, os.path.basename(spec["output"]))
        specs.append(spec)
    return specs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small version (main job)")
    parser.add_argument("--seeds", type=int, default=4, help="seeds of --quick")
    parser.add_argument("--out-dir", help="--quick: where to write (default: a temp dir)")
    parser.add_argument("--backend", default="local", choices=("local", "ray"))
    parser.add_argument("--address", help="Ray cluster address")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    temporary = args.quick and not args.out_dir
    if args.quick:
        out_dir = args.out_dir or tempfile.mkdtemp(prefix="pajax-table1-")
        specs = [parse_spec(raw) for raw in quick_specs(out_dir, args.seeds)]
    else:
        specs = [parse_spec(raw, root=ROOT) for raw in full_specs()]
    try:
        for spec in specs:
            run_sweep(spec, backend=args.backend, address=args.address, progress=not args.no_progress)
        print(report.full_report(report.load_records(spec.output for spec in specs)))
    finally:
        if temporary:
            shutil.rmtree(out_dir, ignore_errors=True)
    if temporary:
        print(f"\nThe records were written to a temporary folder, {out_dir}, now removed "
              f"(--out-dir DIR keeps them).")
    else:
        print("\nRecords: " + ", ".join(spec.output for spec in specs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
