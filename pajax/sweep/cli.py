"""Resumable seed sweeps: a grid of (task, planner, budget) x seeds -> JSONL.

Command line (also the ``pajax-sweep`` script)::

    python -m pajax.sweep run SPEC [--output PATH] [--backend local|ray]
        [--address ADDR] [--batch-size B] [--only FIELD=VALUE ...]
        [--max-points N] [--no-progress]
    python -m pajax.sweep status SPEC [--output PATH] [--only ...] [--max-points N]

Exit codes: 0 done, 1 a runner failed, 2 bad spec or arguments (nothing ran),
3 the output is locked by another running sweep, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pajax.sweep.backends import BACKENDS
from pajax.sweep.run import PointStatus, run_sweep, sweep_status
from pajax.sweep.spec import SpecError, SweepSpec, load_spec
from pajax.sweep.store import OutputLockedError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pajax-sweep", description=__doc__.split("\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run the missing episodes of a sweep")
    status = commands.add_parser("status", help="done/total episodes per point")
    for sub in (run, status):
        sub.add_argument("spec", help="sweep spec, .json or .toml")
        sub.add_argument("--output", help="JSONL output (overrides the spec)")
        sub.add_argument(
            "--only",
            action="append",
            default=[],
            metavar="FIELD=VALUE",
            help="keep matching points (task=, planner=, budget=, "
            "point=, task.KEY=, planner.KEY=); repeatable",
        )
        sub.add_argument("--max-points", type=int, help="at most this many points")
    run.add_argument("--backend", choices=BACKENDS, default="local")
    run.add_argument("--address", help="Ray cluster address (ray backend)")
    run.add_argument("--batch-size", type=int, help="episodes per runner call (B)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _spec_from_args(args: argparse.Namespace) -> SweepSpec:
    overrides = {"output": args.output, "batch_size": getattr(args, "batch_size", None)}
    return load_spec(args.spec, {k: v for k, v in overrides.items() if v is not None})


def _print_status(statuses: Sequence[PointStatus]) -> None:
    print(f"{'point':16}  {'task':20}  {'planner':20}  {'budget':>8}  done/total")
    for point, done, total in statuses:
        print(
            f"{point.point_id:16}  {point.task['name']:20}  "
            f"{point.planner['name']:20}  {point.budget:>8}  {done}/{total}"
        )
    print(f"total {sum(s.done for s in statuses)}/{sum(s.total for s in statuses)}")


def _command(args: argparse.Namespace) -> None:
    spec = _spec_from_args(args)
    if args.command == "status":
        _print_status(sweep_status(spec, args.only, args.max_points))
        return
    if args.address is not None and args.backend != "ray":
        raise SpecError("--address needs --backend ray")
    summary = run_sweep(
        spec,
        backend=args.backend,
        address=args.address,
        only=args.only,
        max_points=args.max_points,
        progress=not args.no_progress,
    )
    print(
        f"sweep {spec.name!r}: ran {summary.ran} episodes, {summary.done_before} "
        f"were done, {summary.total} in all -> {summary.output}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    try:
        _command(args)
    except SpecError as err:
        print(f"pajax-sweep: error: {err}", file=sys.stderr)
        return 2
    except OutputLockedError as err:
        print(f"pajax-sweep: error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("pajax-sweep: interrupted; run again to resume", file=sys.stderr)
        return 130
    return 0
