"""Summary of a mutmut run: per-module counts, every surviving mutant, the equivalent ones.

Reads mutmut's state (``mutants/**/*.py.meta``, written by ``mutmut run``, see
``[tool.mutmut]`` in ``pyproject.toml``) and the reviewed list of equivalent mutants
(``results/mutation/equivalent.csv``: ``mutant,why``) and the survivors killed by tests
written after the run (``results/mutation/new_kills.csv``: ``mutant,test``; each was rerun
against its test, which failed), and writes
``results/mutation/summary.md`` and ``summary.json``::

    python -m experiments.mutation_summary [--command "..."]

Statuses are mutmut's (exit code of the mutant's test run); a survivor named in
``equivalent.csv`` counts as ``equivalent``, one in ``new_kills.csv`` as ``killed later``.
The survival rate is ``survived / (killed + killed later + survived + timeout +
suspicious)``: equivalent mutants, mutants no selected test reaches (``no tests``) and those
not yet run are left out of it.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
from collections import Counter
from pathlib import Path

MODULES = ("pajax/search", "pajax/scoring", "pajax/beliefs", "pajax/tasks")
STATUSES = ("killed", "killed later", "survived", "equivalent", "timeout", "suspicious", "no tests", "not checked")
OUT = Path("results/mutation")
DEFAULT_COMMAND = "nice -n 15 mutmut run --max-children 1"


def _status(exit_code) -> str:
    from mutmut.stats import status_by_exit_code

    status = status_by_exit_code[exit_code]
    return {"segfault": "suspicious", "skipped": "not checked", "caught by type check": "killed",
            "check was interrupted by user": "not checked"}.get(status, status)


def load_mutants(mutants_dir: Path) -> list[dict]:
    """One record per mutant: name, file, line, status (equivalent not applied yet)."""
    records = []
    for meta in sorted(mutants_dir.glob("pajax/**/*.py.meta")):
        path = str(meta.relative_to(mutants_dir))[: -len(".meta")]
        if not path.startswith(MODULES):
            continue
        data = json.loads(meta.read_text())
        spans = data.get("source_span_by_key", {})
        for name, code in data["exit_code_by_key"].items():
            records.append({"mutant": name, "file": path, "line": spans.get(name, [None])[0],
                            "status": _status(code)})
    return records


def load_named(path: Path, column: str) -> dict[str, str]:
    """``{mutant: column}`` of a reviewed CSV list (empty if the file does not exist)."""
    if not path.exists():
        return {}
    with path.open(newline="") as f:
        return {row["mutant"]: row[column] for row in csv.DictReader(f)}


def mutation_text(name: str, path: str) -> str:
    """The mutated line as ``old -> new`` (from mutmut's diff of the function)."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    return edit_text(get_diff_for_mutant(name, path=path))


def edit_text(diff: str) -> str:
    """``old -> new`` from a unified diff of a function and its mutant."""
    lines = diff.splitlines()[2:]
    old = " / ".join(x[1:].strip() for x in lines if x.startswith("-"))
    new = " / ".join(x[1:].strip() for x in lines if x.startswith("+"))
    return f"`{old}` -> `{new}`"


def summarize(records: list[dict], equivalent: dict[str, str], new_kills: dict[str, str]) -> dict:
    """Counts per module and per file, survival rates, and the named survivors."""
    for name, listed, status in (("equivalent.csv", equivalent, "equivalent"), ("new_kills.csv", new_kills,
                                                                             "killed later")):
        unknown = sorted(set(listed) - {r["mutant"] for r in records})
        if unknown:
            raise ValueError(f"{name}: mutants not in mutants/: {unknown}")
        for r in records:
            if r["mutant"] in listed and r["status"] != "not checked":  # the lists span runs
                if r["status"] not in ("survived", "no tests"):
                    raise ValueError(f"{name}: {r['mutant']} is {r['status']}, not a survivor")
                r["status"] = status
    by_module = {m: Counter() for m in MODULES}
    by_file: dict[str, Counter] = {}
    for r in records:
        module = next(m for m in MODULES if r["file"].startswith(m))
        by_module[module][r["status"]] += 1
        by_file.setdefault(r["file"], Counter())[r["status"]] += 1
    total = sum(by_module.values(), Counter())
    return {"modules": {m: _row(c) for m, c in by_module.items()},
            "files": {f: _row(c) for f, c in sorted(by_file.items())}, "total": _row(total)}


def _row(counts: Counter) -> dict:
    row = {s: counts.get(s, 0) for s in STATUSES}
    judged = row["killed"] + row["killed later"] + row["survived"] + row["timeout"] + row["suspicious"]
    row["survival_rate"] = row["survived"] / judged if judged else None
    return row


def _table(rows: dict[str, dict]) -> list[str]:
    head = "| | " + " | ".join(STATUSES) + " | survived / run |"
    lines = [head, "|---" * (len(STATUSES) + 2) + "|"]
    for name, row in rows.items():
        rate = "—" if row["survival_rate"] is None else f"{100 * row['survival_rate']:.1f} %"
        lines.append(f"| `{name}` | " + " | ".join(str(row[s]) for s in STATUSES) + f" | {rate} |")
    return lines


def write(summary: dict, records: list[dict], notes: dict[str, str], command: str, out: Path) -> None:
    from importlib.metadata import version

    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    meta = {"command": command, "mutmut": version("mutmut"), "commit": commit}
    listed = [r for r in records if r["status"] in ("survived", "killed later", "equivalent", "timeout", "suspicious")]
    for r in listed:
        r["mutation"] = mutation_text(r["mutant"], r["file"])
        r["why"] = notes.get(r["mutant"], "")
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps({**meta, **summary, "listed": listed}, indent=1) + "\n")
    lines = ["# Mutation testing summary (mutmut)", "",
             f"Command: `{command}` (mutmut {meta['mutmut']}, commit `{commit}`); "
             "generated by `python -m experiments.mutation_summary`.", "",
             "## Per module", "", *_table({**summary["modules"], "all": summary["total"]}), "",
             "## Per file", "", *_table(summary["files"]), ""]
    lines += status_sections(listed, ("survived", "timeout", "suspicious", "equivalent", "killed later"))
    (out / "summary.md").write_text("\n".join(lines))


def status_sections(listed: list[dict], statuses: tuple[str, ...]) -> list[str]:
    """Markdown lines: per status, a heading with its count and a table of its mutants."""
    lines: list[str] = []
    for status in statuses:
        rows = [r for r in listed if r["status"] == status]
        lines += [f"## {status.capitalize()} ({len(rows)})", ""]
        if rows:
            why = "killed by (the mutant rerun against it fails)" if status == "killed later" else "why"
            lines += [f"| mutant | file:line | mutation | {why} |", "|---|---|---|---|"]
            lines += [f"| `{r['mutant'].rpartition('.')[2]}` | `{r['file']}:{r.get('line', '?')}` | {r['mutation']} | "
                      f"{r['why']} |" for r in rows]
        lines.append("")
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mutants", type=Path, default=Path("mutants"))
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--command", default=DEFAULT_COMMAND, help="the mutmut command that produced the state")
    args = parser.parse_args(argv)
    records = load_mutants(args.mutants)
    equivalent = load_named(args.out / "equivalent.csv", "why")
    new_kills = load_named(args.out / "new_kills.csv", "test")
    summary = summarize(records, equivalent, new_kills)
    write(summary, records, {**equivalent, **new_kills}, args.command, args.out)
    print(json.dumps(summary["total"]))


if __name__ == "__main__":
    main()
