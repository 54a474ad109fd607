"""A uniform random sample of mutmut's mutants per module group, and its survival figures.

Steps (see docs/test_mutations.md)::

    python -m experiments.mutation_sample draw [--seed 20261221] [--n 40]
    nice -n 15 mutmut run --max-children 1 $(python -m experiments.mutation_sample names)
    python -m experiments.mutation_sample record            # mutmut's verdicts -> sample_run.json
    python -m experiments.mutation_sample drift             # same mutants as drawn? -> sample_drift.json
    python -m experiments.mutation_sample summary

``draw`` reads every generated mutant name from ``mutants/**/*.py.meta`` (after mutmut's
generation step), shuffles each group's sorted names with ``numpy.random.default_rng(seed)``
(groups in the order of ``MODULES``) and writes ``results/mutation/sample.json``: the seed,
each group's population and its first ``--reserve`` names in shuffled order. The sample is
the first ``n`` of each shuffled list, so a larger ``n`` extends it and stays uniform
(``n`` in sample.json: the sample size so far, the default of the other steps; a batch
that extends the sample raises it). ``names`` prints the sample (``--start k``: each
group's names k to n, one batch of an extension; ``--pending``: only those without a
recorded verdict, to resume a batch). ``record`` copies mutmut's verdicts for the sample
into ``sample_run.json``, with the mutation as it read (``--as recheck``: a later ``mutmut
run`` of the survivors against the new tests), so that later runs, which reset verdicts
when tests change, cannot alter them. ``drift`` checks, for a batch run at a later commit
than the draw (``--commit``), whether each name still denotes the mutant that was drawn
(mutmut numbers a function's mutants in order, so an edited function renumbers them).
``summary`` applies the reviewed lists (``equivalent.csv``: excluded; ``new_kills.csv``:
survivors killed by tests written after the run) and writes ``sample_summary.{md,json}``
with Clopper-Pearson 95 % intervals for the surviving fraction, survivors over
non-equivalent mutants, per group and overall. Timeouts and segfaults count as killed
(mutmut's convention: the mutant's tests did not pass); a mutant that no selected test
reaches (``no tests``) counts as a survivor.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np

from experiments.mutation_summary import (
    MODULES,
    OUT,
    edit_text,
    load_mutants,
    load_named,
    mutation_text,
    status_sections,
)
from pajax.checks import check

SEED = 20261221
SAMPLE = OUT / "sample.json"
RECORD = OUT / "sample_run.json"
DRIFT = OUT / "sample_drift.json"
KILLED = ("killed", "timeout", "suspicious")
COUNTED = ("killed", "timeout", "suspicious", "survived", "no tests", "killed later", "equivalent", "not run")


def group_of(path: str) -> str:
    """The module group (an entry of ``MODULES``) of a source path."""
    return next(m for m in MODULES if path.startswith(m))


def draw(records: list[dict], seed: int, n: int, reserve: int) -> dict:
    """Per group: population size and the first ``reserve`` names of a seeded shuffle."""
    check(0 < n <= reserve, "n", f"must lie in (0, reserve]; got n={n}, reserve={reserve}")
    rng = np.random.default_rng(seed)
    groups = {}
    for module in MODULES:
        names = sorted(r["mutant"] for r in records if group_of(r["file"]) == module)
        order = rng.permutation(len(names))[:reserve]
        groups[module] = {"population": len(names), "order": [names[i] for i in order]}
    return {"seed": seed, "rng": "numpy.random.default_rng(seed).permutation per group, in this order",
            "population": "every mutant name in mutants/**/*.py.meta after generation", "n": n, "groups": groups}


def sampled(sample: dict, n: int | None = None) -> dict[str, list[str]]:
    """``{group: the first n names of its shuffled list}`` (n from sample.json by default)."""
    n = sample["n"] if n is None else n
    check(0 < n <= min(len(g["order"]) for g in sample["groups"].values()), "n", f"must lie in (0, reserve]; got n={n}")
    return {m: g["order"][:n] for m, g in sample["groups"].items()}


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for k successes in n trials."""
    from scipy.stats import beta

    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def record(sample: dict, records: list[dict], n: int | None, previous: dict, label: str) -> dict:
    """``previous`` with ``label``'s verdicts of the judged sampled mutants added (not replaced)."""
    names = {x for group in sampled(sample, n).values() for x in group}
    got = {r["mutant"]: {k: r[k] for k in ("file", "line", "status")} for r in records
           if r["mutant"] in names and r["status"] != "not checked"}
    out = {k: dict(v) for k, v in previous.items()}
    kept = out.setdefault(label, {})
    for name, r in got.items():
        kept.setdefault(name, r)
    out[label] = dict(sorted(kept.items()))
    return out


_GENERATED: dict = {}  # source text -> the module (libcst) that mutmut generates from it


def _json_or_empty(path: Path) -> dict:
    """``path``'s JSON, or {} if there is no such file yet."""
    return json.loads(path.read_text()) if path.exists() else {}


def _source_at(path: str, commit: str) -> str | None:
    """``path``'s text at ``commit`` (None if it did not exist there)."""
    shown = subprocess.run(["git", "show", f"{commit}:{path}"], capture_output=True, text=True)
    return shown.stdout if shown.returncode == 0 else None


def _mutated_functions(name: str, path: str, code: str | None) -> tuple[str, str] | None:
    """``(original, mutant)`` source of mutant ``name``'s function as mutmut generates it from
    ``code``; None if ``code`` has no such mutant."""
    try:
        import libcst as cst
        from mutmut.mutation.diff_apply import read_mutant_function, read_original_function
        from mutmut.mutation.file_mutation import mutate_file_contents
    except ModuleNotFoundError as err:
        raise SystemExit(f"drift regenerates the mutants with mutmut: pip install -e '.[mutation]' ({err})")

    if code is None:
        return None
    if code not in _GENERATED:
        _GENERATED[code] = cst.parse_module(mutate_file_contents(path, code).code)
    try:
        functions = [read(_GENERATED[code], name) for read in (read_original_function, read_mutant_function)]
    except FileNotFoundError:
        return None
    orig, mutant = (cst.Module([f]).code.strip() for f in functions)
    return orig, mutant


def _edit(functions: tuple[str, str] | None) -> str | None:
    """``old -> new`` of an ``(original, mutant)`` pair."""
    from difflib import unified_diff

    if functions is None:
        return None
    orig, mutant = (f.split("\n") for f in functions)
    return edit_text("\n".join(unified_diff(orig, mutant, lineterm="")))


def drift(names: list[str], drawn: str, run: str, source_at=_source_at) -> dict[str, dict]:
    """Per mutant name: is it the same mutant at commit ``run`` as at ``drawn``, where it was drawn?

    mutmut numbers the mutants of each function in order, so a name denotes the same mutant
    wherever its function is unchanged. ``same``: the file or the function is unchanged;
    ``same edit``: the function changed but the mutated lines read the same; ``other edit``:
    the name now denotes another mutation of the function; ``absent``: no such mutant at
    ``run``. ``source_at(path, commit)``: a file's text (None if absent).
    """
    out = {}
    for name in names:
        path = _source_path(name)
        then, now = (source_at(path, commit) for commit in (drawn, run))
        if then == now:
            out[name] = {"file": path, "drift": "same"}
            continue
        old, new = (_mutated_functions(name, path, code) for code in (then, now))
        edits = _edit(old), _edit(new)
        kind = ("absent" if new is None else "same" if old is not None and old[0] == new[0]
                else "same edit" if edits[0] == edits[1] else "other edit")
        out[name] = {"file": path, "drift": kind, "drawn": edits[0], "run": edits[1]}
    return out


def _verdicts(groups: dict[str, list[str]], recorded: dict, equivalent: dict, new_kills: dict,
              allow_missing: bool = False) -> dict:
    """``{name: record}`` for the sample, with the reviewed lists applied. A mutant without a
    verdict is an error, or ``not run`` with ``allow_missing``."""
    run, recheck = recorded.get("run", {}), recorded.get("recheck", {})
    out = {}
    for name in (x for names in groups.values() for x in names):
        if name not in run:
            if not allow_missing:
                raise ValueError(f"{name} has no recorded verdict: run mutmut on the sample, then `record`")
            out[name] = {"mutant": name, "status": "not run"}
            continue
        r = {"mutant": name, **run[name]}
        for listed, status in ((equivalent, "equivalent"), (new_kills, "killed later")):
            if name in listed:
                if r["status"] not in ("survived", "no tests"):
                    raise ValueError(f"{name} is listed as {status} but mutmut says {r['status']}")
                r["run_status"], r["status"] = r["status"], status
        if name in recheck:
            r["recheck_status"] = recheck[name]["status"]
            if r["status"] == "killed later" and r["recheck_status"] not in KILLED:
                raise ValueError(f"{name} is in new_kills.csv but its recheck says {r['recheck_status']}")
        if r["status"] in ("survived", "no tests") and r.get("recheck_status") in KILLED:
            raise ValueError(f"{name} was killed on recheck: name its test in new_kills.csv")
        out[name] = r
    return out


def _figures(counts: Counter) -> dict:
    """Counts, and the surviving fraction with its interval: as run, after the new tests, and
    after the new tests with every mutant not run counted as a survivor (worst case)."""
    row = {s: counts.get(s, 0) for s in COUNTED}
    judged = sum(row.values()) - row["equivalent"] - row["not run"]
    after = row["survived"] + row["no tests"]
    row.update(sampled=sum(row.values()), non_equivalent=judged)
    for key, k, n in (("run", after + row["killed later"], judged), ("after_new_tests", after, judged),
                      ("worst_case", after + row["not run"], judged + row["not run"])):
        lo, hi = clopper_pearson(k, n)
        row[key] = {"survivors": k, "n": n, "fraction": k / n, "ci95": [lo, hi]}
    return row


def stratified(rows: dict[str, dict], sample: dict, key: str) -> dict:
    """Population-weighted surviving fraction, with a conservative 95 % interval.

    Each group's Clopper-Pearson interval at level 1 - 0.05 / G (Bonferroni: all G hold
    together with probability >= 95 %), combined with the weights N_g / N. The weights are
    the groups' mutant counts, equivalent ones included (their share is small and unknown
    outside the sample)."""
    pops = {m: sample["groups"][m]["population"] for m in rows}
    total = sum(pops.values())
    level = 1 - 0.05 / len(rows)
    frac, lo, hi = 0.0, 0.0, 0.0
    for m, row in rows.items():
        w = pops[m] / total
        k, n = row[key]["survivors"], row[key]["n"]
        a, b = clopper_pearson(k, n, level)
        frac, lo, hi = frac + w * k / n, lo + w * a, hi + w * b
    return {"fraction": frac, "ci95": [lo, hi], "method": f"Bonferroni: per-group Clopper-Pearson at {level}"}


def summarize(sample: dict, recorded: dict, equivalent: dict, new_kills: dict, n: int | None = None,
              allow_missing: bool = False) -> dict:
    """Per-group, pooled and population-weighted figures, and every sampled mutant's verdict."""
    groups = sampled(sample, n)
    verdicts = _verdicts(groups, recorded, equivalent, new_kills, allow_missing)
    rows = {m: _figures(Counter(verdicts[x]["status"] for x in names)) for m, names in groups.items()}
    pooled = _figures(Counter(v["status"] for v in verdicts.values()))
    weighted = {key: stratified(rows, sample, key) for key in ("run", "after_new_tests", "worst_case")}
    return {"seed": sample["seed"], "n_per_group": len(next(iter(groups.values()))), "groups": rows,
            "pooled": pooled, "population_weighted": weighted, "mutants": verdicts}


def _source_path(name: str) -> str:
    """``pajax/a/b.py`` (or ``.../__init__.py``) of a mutant name ``pajax.a.b.x_f__mutmut_1``."""
    module = name.split(".x", 1)[0] if ".x_" in name else name.split(".xǁ", 1)[0]
    path = Path(module.replace(".", "/") + ".py")
    return str(path if path.exists() else path.with_suffix("") / "__init__.py")


def _pct(f: dict) -> str:
    lo, hi = f["ci95"]
    return f"{100 * f['fraction']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _listed_text(r: dict, moved: dict) -> str:
    """The mutation of a listed mutant: as recorded when it ran, else as generated now."""
    if "mutation" in r:
        return r["mutation"]
    if moved["drift"] == "absent":
        return f"(no such mutant at this commit; drawn as {moved['drawn']})"
    return mutation_text(r["mutant"], r["file"])


def write(summary: dict, sample: dict, notes: dict[str, str], command: str, out: Path,
          drifts: dict | None = None) -> None:
    """``sample_summary.{md,json}``; ``drifts``: ``drift``'s verdicts (sample_drift.json), noted per mutant."""
    from importlib.metadata import version

    drifts = drifts or {}
    for name, v in summary["mutants"].items():
        if name in drifts:
            v["drift"] = drifts[name]["drift"]
    listed = [v for v in summary["mutants"].values() if v["status"] not in KILLED]
    for r in listed:
        r.setdefault("file", _source_path(r["mutant"]))
        moved = drifts.get(r["mutant"], {"drift": "same"})
        r["mutation"] = _listed_text(r, moved)
        drifted = "" if moved["drift"] == "same" else f"drift: {moved['drift']}; drawn as {moved['drawn']}"
        r["why"] = notes.get(r["mutant"], drifted)
    meta = {"command": command, "mutmut": version("mutmut")}
    (out / "sample_summary.json").write_text(json.dumps({**meta, **summary}, indent=1, ensure_ascii=False) + "\n")
    drawn_at = f", drawn at `{sample['commit'][:7]}`" if "commit" in sample else ""
    out_arg = "" if Path(out) == OUT else f" --out {out}"
    cols = ("sampled", *COUNTED)
    head = ("| group | population | " + " | ".join(cols)
            + " | survived, run [95 % CI] | after new tests [95 % CI] | worst case: not run = survived |")
    lines = ["# Mutation testing on a random sample (mutmut)", "",
             f"Sample: the first {summary['n_per_group']} of each group's mutants shuffled by "
             f"`numpy.random.default_rng({summary['seed']})` (`{out / SAMPLE.name}`{drawn_at}). "
             f"Command: `{command}` (mutmut {meta['mutmut']}); generated by "
             f"`python -m experiments.mutation_sample summary{out_arg}`.", "",
             "Surviving fraction = (survived + no tests) / (sampled - equivalent - not run); timeouts and "
             "segfaults (suspicious) count as killed; the worst case counts every sampled mutant that "
             "was not run as a survivor: (survived + no tests + not run) / (sampled - equivalent). "
             "Intervals: Clopper-Pearson 95 %.", "",
             head, "|---" * (len(cols) + 4) + "|"]
    for name, row in {**summary["groups"], "pooled": summary["pooled"]}.items():
        pop = sample["groups"][name]["population"] if name in sample["groups"] else sum(
            g["population"] for g in sample["groups"].values())
        lines.append(f"| `{name}` | {pop} | " + " | ".join(str(row[c]) for c in cols)
                     + f" | {_pct(row['run'])} | {_pct(row['after_new_tests'])} | {_pct(row['worst_case'])} |")
    w = summary["population_weighted"]
    lines += ["", f"Population-weighted over the groups (weights N_g / N; {w['run']['method']}, "
              f"so >= 95 %): run {_pct(w['run'])}, after the new tests {_pct(w['after_new_tests'])}, "
              f"worst case {_pct(w['worst_case'])}.", ""]
    lines += status_sections(listed, ("survived", "no tests", "killed later", "equivalent", "not run"))
    (out / "sample_summary.md").write_text("\n".join(lines))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=("draw", "names", "record", "drift", "summary"))
    parser.add_argument("--as", dest="label", choices=("run", "recheck"), default="run", help="record: which run")
    parser.add_argument("--mutants", type=Path, default=Path("mutants"))
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--n", type=int, default=None, help="mutants per group (default: sample.json's n)")
    parser.add_argument("--start", type=int, default=0, help="names: skip each group's first START (a batch)")
    parser.add_argument("--pending", action="store_true", help="names: only those without a recorded verdict")
    parser.add_argument("--commit", default="HEAD", help="drift: the commit the mutants were run at")
    parser.add_argument("--reserve", type=int, default=200, help="shuffled names kept per group")
    parser.add_argument("--allow-missing", action="store_true",
                        help="summary: count sampled mutants without a verdict as `not run` (and give the worst case)")
    parser.add_argument("--command", default="nice -n 15 mutmut run --max-children 1 <the sample's names>")
    args = parser.parse_args(argv)
    if args.step == "draw":
        sample = draw(load_mutants(args.mutants), args.seed, args.n or 40, args.reserve)
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        sample = {**sample, "commit": commit}
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / SAMPLE.name).write_text(json.dumps(sample, indent=1, ensure_ascii=False) + "\n")
        return
    sample = json.loads((args.out / SAMPLE.name).read_text())
    if args.step == "names":
        done = json.loads((args.out / RECORD.name).read_text()).get("run", {}) if args.pending else {}
        print("\n".join(x for names in sampled(sample, args.n).values() for x in names[args.start:] if x not in done))
        return
    if args.step == "drift":
        names = [x for group in sampled(sample, args.n).values() for x in group[args.start:]]
        path = args.out / DRIFT.name
        found = _json_or_empty(path)
        found.update(drift(names, sample["commit"], args.commit))
        path.write_text(json.dumps(dict(sorted(found.items())), indent=1, ensure_ascii=False) + "\n")
        print(json.dumps(Counter(found[x]["drift"] for x in names)))
        return
    path = args.out / RECORD.name
    recorded = _json_or_empty(path)
    if args.step == "record":
        recorded = record(sample, load_mutants(args.mutants), args.n, recorded, args.label)
        for name, r in recorded[args.label].items():  # the mutation as it read when run (code changes later)
            if r["status"] not in KILLED and "mutation" not in r:
                r["mutation"] = mutation_text(name, r["file"])
        path.write_text(json.dumps(recorded, indent=1, ensure_ascii=False) + "\n")
        print(json.dumps(Counter(r["status"] for r in recorded[args.label].values())))
        return
    equivalent = load_named(args.out / "equivalent.csv", "why")
    new_kills = load_named(args.out / "new_kills.csv", "test")
    summary = summarize(sample, recorded, equivalent, new_kills, args.n, args.allow_missing)
    drifts = _json_or_empty(args.out / DRIFT.name)
    write(summary, sample, {**equivalent, **new_kills}, args.command, args.out, drifts)
    print(json.dumps({m: r["run"] for m, r in summary["groups"].items()}))


if __name__ == "__main__":
    main()
