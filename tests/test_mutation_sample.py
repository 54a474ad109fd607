"""The random mutant sample of experiments/mutation_sample.py: draw, interval, verdict rules."""

import numpy as np
import pytest

from experiments import mutation_sample as ms


def _records(sizes):
    """Synthetic mutmut records: sizes[g] mutants in each group's first file."""
    return [{"mutant": f"{m.replace('/', '.')}.x_f__mutmut_{i}", "file": f"{m}/a.py", "line": 1,
             "status": "not checked"} for m, size in zip(ms.MODULES, sizes) for i in range(size)]


def test_draw_is_a_seeded_permutation_prefix_per_group():
    records = _records((30, 20, 25, 40))
    a, b = ms.draw(records, 7, 5, 10), ms.draw(records, 7, 8, 10)
    assert a["groups"] == b["groups"]  # n does not change the shuffled lists: a larger n extends
    small, large = ms.sampled(a, 5), ms.sampled(a, 8)
    for m in ms.MODULES:
        assert large[m][:5] == small[m]
        assert len(set(large[m])) == 8 and all(x.startswith(m.replace("/", ".")) for x in large[m])
    rng = np.random.default_rng(7)
    names = sorted(r["mutant"] for r in records if r["file"].startswith(ms.MODULES[0]))
    assert a["groups"][ms.MODULES[0]]["order"] == [names[i] for i in rng.permutation(30)[:10]]
    assert ms.draw(records, 8, 5, 10)["groups"] != a["groups"]
    with pytest.raises(ValueError, match="n must lie in"):
        ms.draw(records, 7, 11, 10)


def test_draw_is_uniform_over_a_group():
    records = _records((12, 3, 3, 3))
    hits = np.zeros(12)
    for seed in range(3000):
        for name in ms.sampled(ms.draw(records, seed, 3, 3))[ms.MODULES[0]]:
            hits[int(name.rpartition("_")[2])] += 1
    expected = 3000 * 3 / 12
    assert np.sum((hits - expected) ** 2 / expected) < 31.3  # chi-square, 11 dof, p = 0.001


@pytest.mark.parametrize("k,n", [(0, 40), (3, 40), (40, 40), (7, 155)])
def test_clopper_pearson_matches_the_binomial_tails(k, n):
    from scipy.stats import binom

    lo, hi = ms.clopper_pearson(k, n)
    if k == 0:
        assert lo == 0 and hi == pytest.approx(1 - 0.025 ** (1 / n))
    else:
        assert binom.sf(k - 1, n, lo) == pytest.approx(0.025)  # P(X >= k | lo) = 2.5 %
    if k < n:
        assert binom.cdf(k, n, hi) == pytest.approx(0.025)  # P(X <= k | hi) = 2.5 %
    else:
        assert hi == 1


def test_summary_counts_equivalent_out_and_no_tests_and_timeouts_in():
    statuses = ["killed", "timeout", "suspicious", "survived", "no tests", "survived", "survived", "killed"]
    records = _records((8, 8, 8, 8))
    for r, s in zip(records, statuses + ["killed"] * 24):
        r["status"] = s
    sample = ms.draw(records, 0, 8, 8)
    first = [r["mutant"] for r in records[:8]]
    sample["groups"][ms.MODULES[0]]["order"] = first
    summary = ms.summarize(sample, ms.record(sample, records, 8, {}, "run"), {first[5]: "why"}, {first[6]: "t"})
    out = summary["groups"][ms.MODULES[0]]
    assert (out["killed"], out["timeout"], out["suspicious"], out["equivalent"], out["killed later"]) == (2, 1, 1, 1, 1)
    assert out["non_equivalent"] == 7
    assert out["run"]["survivors"] == 3 and out["after_new_tests"]["survivors"] == 2  # survived + no tests
    assert summary["groups"][ms.MODULES[1]]["run"]["survivors"] == 0
    assert summary["pooled"]["run"]["survivors"] == 3 and summary["pooled"]["non_equivalent"] == 31
    weighted = summary["population_weighted"]["run"]
    assert weighted["fraction"] == pytest.approx(3 / 7 / 4)  # equal populations
    assert weighted["ci95"][0] < weighted["fraction"] < weighted["ci95"][1]


def test_summary_rejects_unjudged_or_misfiled_mutants():
    records = _records((2, 1, 1, 1))
    sample = ms.draw(records, 0, 1, 1)
    with pytest.raises(ValueError, match="no recorded verdict"):
        ms.summarize(sample, ms.record(sample, records, 1, {}, "run"), {}, {})
    for r in records:
        r["status"] = "killed"
    recorded = ms.record(sample, records, 1, {}, "run")
    name = sample["groups"][ms.MODULES[0]]["order"][0]
    with pytest.raises(ValueError, match="listed as equivalent but mutmut says killed"):
        ms.summarize(sample, recorded, {name: "why"}, {})


def test_mutants_not_run_are_an_error_or_the_worst_case():
    records = _records((4, 4, 4, 4))
    for r in records:
        r["status"] = "killed"
    sample = ms.draw(records, 0, 4, 4)
    missing = sample["groups"][ms.MODULES[2]]["order"][:2]
    for r in records:
        if r["mutant"] in missing:
            r["status"] = "not checked"
    recorded = ms.record(sample, records, 4, {}, "run")
    with pytest.raises(ValueError, match="no recorded verdict"):
        ms.summarize(sample, recorded, {}, {})
    row = ms.summarize(sample, recorded, {}, {}, allow_missing=True)["groups"][ms.MODULES[2]]
    assert (row["not run"], row["non_equivalent"], row["run"]["survivors"]) == (2, 2, 0)
    assert (row["worst_case"]["survivors"], row["worst_case"]["n"]) == (2, 4)


_DRAWN = """\
def f(x):
    return x + 1


def k(x):
    z = x * 3
    return z


def u(x):
    return x * 2


def h(x):
    return x - 1
"""

_RUN = """\
def f(x):
    y = 2
    return x + y


def k(x):
    z = x * 3
    w = 0
    return z + w


def u(x):
    return x * 2
"""


def test_drift_tells_which_names_still_denote_the_drawn_mutant():
    pytest.importorskip("mutmut", reason="drift regenerates mutants with mutmut (the 'mutation' extra)")
    files = {("pajax/search/fake_a/__init__.py", "drawn"): _DRAWN, ("pajax/search/fake_a/__init__.py", "run"): _RUN,
             ("pajax/search/fake_b/__init__.py", "drawn"): _DRAWN, ("pajax/search/fake_b/__init__.py", "run"): _DRAWN}
    names = [f"pajax.search.fake_a.x_{f}__mutmut_1" for f in "fkuh"] + ["pajax.search.fake_b.x_h__mutmut_1"]
    out = ms.drift(names, "drawn", "run", lambda path, commit: files[path, commit])
    assert [out[x]["drift"] for x in names] == ["other edit", "same edit", "same", "absent", "same"]
    f = out[names[0]]
    assert f["drawn"] == "`return x + 1` -> `return x - 1`" and f["run"] != f["drawn"]
    assert out[names[1]]["drawn"] == out[names[1]]["run"] and out[names[3]]["run"] is None


def test_names_pending_leaves_out_the_judged(tmp_path, capsys):
    import json

    records = _records((3, 3, 3, 3))
    sample = ms.draw(records, 0, 2, 3)
    (tmp_path / "sample.json").write_text(json.dumps(sample))
    judged = sample["groups"][ms.MODULES[1]]["order"][0]
    (tmp_path / "sample_run.json").write_text(json.dumps({"run": {judged: {"status": "killed"}}}))
    ms.main(["names", "--out", str(tmp_path), "--n", "2", "--pending"])
    pending = capsys.readouterr().out.split()
    assert pending == [x for m in ms.MODULES for x in sample["groups"][m]["order"][:2] if x != judged]


def test_summary_names_its_own_sample_file_and_draw_commit(tmp_path):
    pytest.importorskip("mutmut", reason="write reads mutmut's version (the 'mutation' extra)")
    records = _records((1, 1, 1, 1))
    for r in records:
        r["status"] = "killed"
    sample = {**ms.draw(records, 0, 1, 1), "commit": "abcdef0123456789"}
    summary = ms.summarize(sample, ms.record(sample, records, 1, {}, "run"), {}, {})
    out = tmp_path / "batch"
    out.mkdir()
    ms.write(summary, sample, {}, "cmd", out)
    text = (out / "sample_summary.md").read_text()
    assert f"(`{out / 'sample.json'}`, drawn at `abcdef0`)" in text
    assert f"`python -m experiments.mutation_sample summary --out {out}`" in text


def test_mutmut_selection_is_the_union_of_the_per_module_test_files():
    """mutmut runs only ``pytest_add_cli_args_test_selection`` (pyproject.toml), and
    conftest.py narrows each mutant to its module's files: a file in one list and not the
    other is a test a mutant never meets (or a selected file no module uses)."""
    import pathlib
    import tomllib

    from conftest import _MUTATION_TESTS

    root = pathlib.Path(__file__).resolve().parents[1]
    selection = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["mutmut"]
    selected = {pathlib.Path(f).name for f in selection["pytest_add_cli_args_test_selection"]}
    assert selected == {f for files in _MUTATION_TESTS.values() for f in files}
