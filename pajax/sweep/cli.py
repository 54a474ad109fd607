"""Resumable seed sweeps: a grid of (task, planner, budget) x seeds -> JSONL.

Command line (also the ``pajax-sweep`` script)::

    python -m pajax.sweep run SPEC [--output PATH] [--backend local|ray]
        [--address ADDR] [--batch-size B] [--only FIELD=VALUE ...]
        [--max-points N] [--no-progress] [--allow-mixed]
    python -m pajax.sweep status SPEC [--output PATH] [--only ...] [--max-points N]

Exit codes: 0 done; 1 a runner failed (its traceback, then one line); 2 the spec, an
argument, the output or the backend cannot be used (one line naming the cause; nothing
ran, or, for a failed write, the batches before it are kept); 3 the output is locked by
another running sweep; 130 interrupted (SIGINT, Ctrl-C); 143 terminated (SIGTERM). After
1, 130 or 143, run again to resume.
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from collections.abc import Sequence

from pajax.sweep.backends import BACKENDS
from pajax.sweep.run import PointStatus, run_sweep, sweep_status
from pajax.sweep.spec import SpecError, SweepSpec, load_spec
from pajax.sweep.store import OutputLockedError

__all__ = ["main"]

EPILOG = """\
spec (JSON or TOML):
  name        the sweep's name, written into every record
  runner      "module:function": runner(task, planner, budget, seeds) -> one record (a
              JSON object) per seed, in order; a runner taking a keyword `progress` is
              given progress(steps_done, steps_total) for the bar within a batch
  validate    optional "module:function" (default: the runner's `validate` attribute or
              its module's `validate`): validate(task, planner, budget) raises ValueError
              for a point that cannot run and may return its resolved settings (JSON)
  tasks, planners   lists of objects with a "name" and overrides
  budgets     integers in [1, 10**6] (simulator calls per planning step)
  seeds       a list, or {"start": S, "count": N}; integers in [0, 2**32 - 1]; at most
              10**6 episodes (points x seeds) per sweep
  batch_size  B, episodes per runner call (run in lockstep), in [1, 4096]; default 1
  output      the JSONL file; relative: to the spec's root, the nearest folder at or
              above the spec file holding pyproject.toml or .git (else the spec's
              folder); ~ is the home folder; --output PATH is relative to the
              current directory

sizes: a runner with an `estimate(task, planner, budget)` (attribute or module function,
  returning bytes_per_episode, bytes_shared, simulations_per_episode, field) has one batch
  of every point sized first: over half the machine's memory ($PAJAX_SWEEP_MEMORY bytes
  replace the machine's) or 10**9 simulator calls is refused (exit 2, naming the field).
  A runner's `aliases` (import paths it had before) count those records as its own, as
  do a moved runner module's former paths (MOVED_RUNNERS in pajax/sweep/backends.py);
  another runner's records are not done and are not resumed onto.

records: one JSON object per line: the runner's figures plus sweep, point, runner, task,
  planner, budget, seed, settings (the validator's resolved settings), code (git commit,
  dirty, diff hash, versions), pajax_version, timestamp, host (allow_mixed: see below).

resuming: killed at any moment (even SIGKILL) and run again, a sweep repairs a partial last
  line and runs only the missing (point, seed) episodes. It adds to a point only if its
  records were made by the same code and settings; records without provenance (legacy)
  or of other code or settings stop it with exit 2, unless --allow-mixed, which every new
  record then carries as "allow_mixed": true. One sweep at a time holds a lock on the
  output file itself (any path to it); a second exits 3.

exit codes: 0 done; 1 a runner failed (traceback, then one line); 2 the spec, an argument,
  the output (a folder, no permission, a corrupt line, a failed write) or the backend
  (nobody at the Ray address) cannot be used: one line naming the cause (nothing ran, or,
  for a failed write, the batches before it are kept); 3 locked; 130 interrupted
  (SIGINT); 143 terminated (SIGTERM). After 1, 130, 143: run again to resume.
"""


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread so the output is closed on the way out."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pajax-sweep", description=__doc__.split("\n")[0], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run the missing episodes of a sweep", epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    status = commands.add_parser("status", help="done/total episodes per point", epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    for sub in (run, status):
        sub.add_argument("spec", help="sweep spec, .json or .toml")
        sub.add_argument("--output", help="JSONL output (overrides the spec; relative to the current directory)")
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
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    run.add_argument("--allow-mixed", action="store_true",
                     help="add records to points whose records other code or settings (or no provenance: "
                          "legacy records) made; the new records carry allow_mixed: true")
    return parser


def _spec_from_args(args: argparse.Namespace) -> SweepSpec:
    overrides = {"output": args.output, "batch_size": getattr(args, "batch_size", None)}
    return load_spec(args.spec, {k: v for k, v in overrides.items() if v is not None})


def _print_status(statuses: Sequence[PointStatus], output: str) -> None:
    print(f"output {output}")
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
        _print_status(sweep_status(spec, args.only, args.max_points), spec.output)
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
        allow_mixed=args.allow_mixed,
    )
    print(
        f"sweep {spec.name!r}: ran {summary.ran} episodes, {summary.done_before} "
        f"were done, {summary.total} in all -> {summary.output}"
    )


def _on_sigterm(signum, frame) -> None:
    raise _Terminated()


def _install_handlers() -> dict:
    """SIGTERM raises ``_Terminated``; SIGINT raises ``KeyboardInterrupt`` even where the
    process inherited it ignored (a job started with ``&`` from a script, or under nohup:
    ``kill -INT`` still interrupts as documented). Returns the previous handlers ({} off the
    main thread, where the handlers stay as they are)."""
    previous = {}
    try:
        for sig, handler in ((signal.SIGTERM, _on_sigterm), (signal.SIGINT, signal.default_int_handler)):
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread
        pass
    return previous


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    previous = _install_handlers()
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
    except _Terminated:
        print("pajax-sweep: terminated (SIGTERM); run again to resume", file=sys.stderr)
        return 143
    except Exception as err:  # the runner (or a backend's worker) failed
        traceback.print_exc()
        print(f"pajax-sweep: error: the runner failed: {type(err).__name__}: {err}; "
              f"finished batches are kept, run again to resume", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
