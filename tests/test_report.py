"""pajax.experiment.report against NumPy means and standard errors of synthetic records."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from pajax.experiment import report


def _records(rng):
    records = []
    for planner, budget, shift in (("pa_pomcpow", 100, 2.0), ("pomcp", 100, 0.0),
                                   ("greedy", 1, 1.0)):
        for seed in range(7):
            records.append({
                "task": {"name": "sensor_placement", "grid": 25},
                "planner": {"name": planner}, "budget": budget, "seed": seed,
                "total_reward": float(shift + rng.normal()),
                "planning_time_s": [0.5, 0.25], "simulations": [budget, budget],
                "first_step": {"max_depth": int(rng.integers(1, 9))},
            })
    return records


GRIDS, BUDGETS = (25, 50), (100, 1000)
SEARCHERS = ("pa_pomcpow", "pomcpow", "pomcp")
MISSING = ("pomcpow", 50, 1000)  # a grid point without records: its cell is "–"
LABELS = {"pa_pomcpow": "PA-POMCPOW", "pomcpow": "POMCPOW", "pomcp": "POMCP", "greedy": "Greedy"}


def _grid_records(rng):
    """Every (grid, planner, budget) but MISSING, 3-6 seeds each, with distinct means."""
    records = []
    for g, grid in enumerate(GRIDS):
        points = [(p, b) for p in SEARCHERS for b in BUDGETS] + [("greedy", 1)]
        for i, (planner, budget) in enumerate(points):
            if (planner, grid, budget) == MISSING:
                continue
            for seed in range(int(rng.integers(3, 7))):
                steps = int(rng.integers(1, 4))
                records.append({
                    "task": {"name": "sensor_placement", "grid": grid},
                    "planner": {"name": planner}, "budget": budget, "seed": seed,
                    "total_reward": float(10 * g + i + rng.normal()),
                    "planning_time_s": rng.uniform(0.1, 1.0, steps).tolist(),
                    "simulations": [budget] * steps,
                    "first_step": {"max_depth": int(rng.integers(1, 9))},
                })
    return [records[k] for k in rng.permutation(len(records))]


def parse_table(text):
    """A markdown table as {row label: {column: cell}}; the row label joins the cells
    before the planner columns (e.g. "25×25 | 100")."""
    lines = [line for line in text.strip().splitlines() if line.startswith("|")]
    split = [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines]
    header, rows = split[0], split[2:]
    assert set(lines[1].replace("|", "")) == {"-"}
    first = next(k for k, name in enumerate(header) if name in LABELS.values())
    table = {}
    for row in rows:
        assert len(row) == len(header)
        label = " | ".join(row[:first])
        assert label not in table
        table[label] = dict(zip(header[first:], row[first:]))
    return table


def _expected(values):
    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.2f} (n=1)"
    return f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f} (n={len(values)})"


def _pool(records, planner, grid, budget=None):
    return [r for r in records if r["planner"]["name"] == planner and r["task"]["grid"] == grid
            and (budget is None or r["budget"] == budget)]


def test_score_table_cells_in_their_row_and_column():
    records = _grid_records(np.random.default_rng(0))
    text = report.score_table(records)
    assert text.splitlines()[0].split("|")[3:7] == [" PA-POMCPOW ", " POMCPOW ", " POMCP ", " Greedy "]
    table = parse_table(text)
    assert list(table) == [f"{g}×{g} | {b}" for g in GRIDS for b in BUDGETS]  # rows in order
    for grid in GRIDS:
        greedy = _expected([r["total_reward"] for r in _pool(records, "greedy", grid)])
        for budget in BUDGETS:
            row = table[f"{grid}×{grid} | {budget}"]
            assert set(row) == {LABELS[p] for p in (*SEARCHERS, "greedy")}
            for planner in SEARCHERS:
                values = [r["total_reward"] for r in _pool(records, planner, grid, budget)]
                assert row[LABELS[planner]] == _expected(values), (grid, budget, planner)
            assert row["Greedy"] == greedy  # one figure per grid, repeated on each budget row
    assert table["50×50 | 1000"]["POMCPOW"] == "–"


def test_depth_and_timing_tables_cells_in_their_row_and_column():
    rng = np.random.default_rng(4)
    episodes = _grid_records(rng)
    first = []
    for r in episodes:
        if r["planner"]["name"] != "greedy" and r["budget"] == 1000:
            first.append({**r, "scope": "first_step", "budget": 500,
                          "first_step": {"max_depth": int(rng.integers(1, 30))}})
    sections = report.full_report(episodes + first).split("## ")
    titles = [part.splitlines()[0] for part in sections[1:]]
    assert [t.split(" (")[0] for t in titles] == ["Scores", "Max tree depth of the first planning step",
                                                  "Planning time per simulation", "Records of every cell"]
    depth, timing = parse_table(sections[2]), parse_table(sections[3])
    assert list(depth) == list(timing) == [f"{g}×{g}" for g in GRIDS]
    for grid in GRIDS:
        assert set(depth[f"{grid}×{grid}"]) == set(timing[f"{grid}×{grid}"]) == {LABELS[p] for p in SEARCHERS}
        for planner in SEARCHERS:
            depths = [r["first_step"]["max_depth"] for r in _pool(first, planner, grid)]
            assert depth[f"{grid}×{grid}"][LABELS[planner]] == _expected(depths), (grid, planner)
            pool = _pool(episodes, planner, grid)
            per_sim = 1e3 * sum(sum(r["planning_time_s"]) for r in pool) / sum(sum(r["simulations"]) for r in pool)
            assert timing[f"{grid}×{grid}"][LABELS[planner]] == f"{per_sim:.3f}", (grid, planner)


def test_timing_and_mean_se():
    records = _records(np.random.default_rng(1))
    timing = report.timing_table(records)
    assert f"{1e3 * 0.75 / 200:.3f}" in timing  # PA row: 0.75 s over 200 simulations
    mean, se, n = report.mean_se([1.0, 2.0, 4.0])
    assert n == 3 and np.isclose(mean, 7 / 3)
    assert np.isclose(se, np.std([1.0, 2.0, 4.0], ddof=1) / np.sqrt(3))


def test_first_step_records_feed_only_the_depth_table():
    episodes = _records(np.random.default_rng(2))
    first = [{**r, "scope": "first_step", "total_reward": 1e6, "budget": 500,
              "first_step": {"max_depth": 40}}
             for r in episodes if r["planner"]["name"] != "greedy"]
    text = report.full_report(episodes + first)
    assert "1000000" not in text  # first-step records stay out of the score table
    depth = text.split("Max tree depth")[1].split("Planning time")[0]
    assert "40.00 ± 0.00 (n=7)" in depth
    assert f"{1e3 * 0.75 / 200:.3f}" in text.split("Planning time")[1]


def test_planner_overrides_are_separate_columns():
    records = _records(np.random.default_rng(3))
    tuned = [{**r, "planner": {"name": "pomcp", "c": 2.0}, "total_reward": 100.0 + i}
             for i, r in enumerate(records) if r["planner"]["name"] == "pomcp"]
    table = report.score_table(records + tuned)
    assert "pomcp (c=2.0)" in table.splitlines()[0]
    values = np.array([r["total_reward"] for r in tuned])
    assert f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f}" in table


def test_score_option_reads_the_named_field():
    records = _records(np.random.default_rng(4))
    for i, r in enumerate(records):
        r["discounted_return"] = 0.5 * r["total_reward"] - i
    values = np.array([r["discounted_return"] for r in records if r["planner"]["name"] == "pomcp"])
    expected = f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f} (n=7)"
    text = report.full_report(records, score="discounted_return")
    assert "discounted_return" in text.splitlines()[0] and expected in text
    assert expected not in report.full_report(records)
    assert "total_reward" in report.full_report(records).splitlines()[0]
    with pytest.raises(ValueError, match="score"):
        report.score_table(records, score="reward")


def test_depth_measures_and_agreement_tables():
    rng = np.random.default_rng(5)
    task = {"name": "sensor_placement", "grid": 50, "preset": "authors_trees"}
    depth_records, agree_records = [], []
    for planner in ("pa_pomcpow", "pomcp"):
        for seed in range(6):
            failed = planner == "pomcp" and seed % 2 == 0
            depth_records.append({
                "scope": "first_step", "task": task, "planner": {"name": planner}, "budget": 500, "seed": seed,
                "first_step": {"max_depth": 2}, "total_reward": 0.0,
                "depth": {"true_depth": int(rng.integers(1, 4)), "levels": int(rng.integers(3, 9)),
                          "authors_height": None if failed else int(rng.integers(2, 9)),
                          "authors_error": ("cycle" if seed == 0 else "bounds") if failed else None},
            })
            agree_records.append({
                "scope": "agreement", "task": task, "planner": {"name": planner}, "budget": 100, "seed": seed,
                "agree": bool(seed % 3 == 0), "rank_correlation": None if seed == 5 else float(rng.normal()),
                "shared_actions": float(rng.integers(0, 10)), "root_entropy": [float(rng.random()), None],
            })
    text = report.full_report(depth_records + agree_records)
    assert "Scores" not in text  # neither kind is a whole episode
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert [h.split(" (")[0].split(" of")[0] for h in headings] == ["## Max tree depth", "## Depth measures",
                                                                     "## Agreement", "## Records"]
    table = report.depth_measures_table(depth_records)
    pomcp = [line for line in table.splitlines() if "| POMCP |" in line][0]
    heights = [r["depth"]["authors_height"] for r in depth_records
               if r["planner"]["name"] == "pomcp" and r["depth"]["authors_height"] is not None]
    mean, se = np.mean(heights), np.std(heights, ddof=1) / np.sqrt(len(heights))
    assert f"{mean:.2f} ± {se:.2f} (n=3)" in pomcp and "1 / 2 of 6" in pomcp
    agreement = report.agreement_table(agree_records)
    pa = [line for line in agreement.splitlines() if "PA-POMCPOW" in line][0]
    rhos = [r["rank_correlation"] for r in agree_records if r["planner"]["name"] == "pa_pomcpow"][:5]
    assert "0.33 (n=6)" in pa
    assert f"{np.mean(rhos):.2f} ± {np.std(rhos, ddof=1) / np.sqrt(5):.2f} (n=5)" in pa
    entropy = np.mean([r["root_entropy"][0] for r in agree_records if r["planner"]["name"] == "pa_pomcpow"])
    assert f"{entropy:.2f}" in pa.split("|")[-2]


def test_loss_table_negates_the_total_reward_and_names_it():
    records = _records(np.random.default_rng(4))
    default = report.full_report(records)
    assert default.startswith("## Scores (total reward, `total_reward`, mean ± SE)")
    assert report.full_report(records, "total_reward") == default
    loss = report.full_report(records, "loss")
    assert loss.startswith("## Scores (loss = −total reward, mean ± SE)")
    for planner in ("pa_pomcpow", "pomcp", "greedy"):
        values = -np.array([r["total_reward"] for r in records if r["planner"]["name"] == planner])
        assert f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f} (n=7)" in loss
    assert loss.split("Planning time")[1] == default.split("Planning time")[1]
    with pytest.raises(ValueError, match="^score"):
        report.score_table(records, "regret")


def test_report_command_line_score_option(tmp_path, capsys):
    import json

    path = tmp_path / "records.jsonl"
    records = _records(np.random.default_rng(5))
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    assert report.main([str(path), "--score", "loss", "--out", str(tmp_path / "t.md")]) == 0
    printed = capsys.readouterr().out
    assert "loss = −total reward" in printed and (tmp_path / "t.md").read_text().strip() == printed.strip()


# ---------------------------------------------------------------------- what adds up
def _write_jsonl(path, records, tail=b""):
    with open(path, "wb") as f:
        f.write(b"".join(json.dumps(r).encode() + b"\n" for r in records) + tail)
    return str(path)


def _point_records(n, **task):
    return [{"sweep": "s", "runner": "pajax.experiment.runner:run",
             "task": {"name": "sensor_placement", "grid": 25, **task}, "planner": {"name": "pomcp"},
             "budget": 100, "seed": seed, "total_reward": float(seed),
             "planning_time_s": [0.1], "simulations": [100], "first_step": {"max_depth": 1}}
            for seed in range(n)]


def test_a_file_given_twice_counts_each_episode_once(tmp_path, capsys):
    """It used to double n and shrink the SE."""
    path = _write_jsonl(tmp_path / "a.jsonl", _point_records(5))
    once = report.full_report(report.load_records([path]))
    assert "| 25×25 | 100 | 2.00 ± 0.71 (n=5) |" in once and capsys.readouterr().err == ""
    assert report.full_report(report.load_records([path, path])) == once
    assert re.search(rf"counted 5 repeated record\(s\) once .*{re.escape(path)} line 1 and {re.escape(path)} line 1",
                     capsys.readouterr().err)


def test_a_point_and_seed_with_two_different_episodes_is_refused(tmp_path):
    one = _write_jsonl(tmp_path / "a.jsonl", _point_records(3))
    other = _write_jsonl(tmp_path / "b.jsonl", [{**r, "total_reward": r["total_reward"] + 1.0}
                                                for r in _point_records(1)])
    with pytest.raises(ValueError, match=rf"^point [0-9a-f]{{16}} seed 0 has two different episodes, in "
                                         rf"{re.escape(one)} line 1 and {re.escape(other)} line 1"):
        report.full_report(report.load_records([one, other]))
    assert report.main([one, other]) == 2


def test_the_same_seed_of_another_runner_or_scope_is_not_a_repeat():
    whole = _point_records(2)
    first = [{**r, "runner": "pajax.experiment.runner:run_first_step", "scope": "first_step"} for r in whole]
    assert len(report.drop_duplicates(whole + first)) == 4


def test_a_torn_last_line_is_skipped_as_the_sweep_skips_it(tmp_path, capsys):
    path = _write_jsonl(tmp_path / "a.jsonl", _point_records(4), tail=b'{"sweep": "s", "task": {"na')
    records = report.load_records([path])
    assert [r["seed"] for r in records] == [0, 1, 2, 3]
    assert f"skipped the partial last line 5 of {path}" in capsys.readouterr().err
    broken = tmp_path / "b.jsonl"
    broken.write_bytes(open(path, "rb").read().replace(b"\n", b"\nnot json\n", 1))
    with pytest.raises(ValueError, match=rf"{re.escape(str(broken))}: line 2 is not a JSON object"):
        report.load_records([str(broken)])


def test_a_cell_of_mixed_resolved_settings_is_refused_and_legacy_records_join():
    """Records of one task dict run under two defaults (two reward definitions) shared a cell."""
    settings = {"task": {"place_cost": 1.0}, "planner": {"c": 1.0}}
    a = [{**r, "settings": settings} for r in _point_records(3)]
    b = [{**r, "seed": r["seed"] + 3, "settings": {**settings, "task": {"place_cost": 0.0}}} for r in _point_records(3)]
    legacy = [{**r, "seed": r["seed"] + 6} for r in _point_records(3)]
    text = report.full_report(a + legacy)
    assert "(n=6)" in text
    with pytest.raises(ValueError, match=r"the cell \(25×25, POMCP, 100\) mixes records of different resolved settings "
                                         r"\(a given record and a given record: task\.place_cost 1\.0 vs 0\.0\)"):
        report.full_report(a + b + legacy)


def test_a_repeat_of_the_same_figures_under_other_settings_is_refused(tmp_path, capsys):
    """b repeats a's episodes (same figures) under other resolved settings: the repeats
    were dropped first ("counted 2 repeated record(s) once", n = 2) and the conflict never seen."""
    settings = {"task": {"place_cost": 1.0}, "planner": {"c": 1.0}}
    a = _write_jsonl(tmp_path / "a.jsonl", [{**r, "settings": settings} for r in _point_records(2)])
    b = _write_jsonl(tmp_path / "b.jsonl", [{**r, "settings": {"task": {"place_cost": 0.0}, "planner": {"c": 2.0}}}
                                            for r in _point_records(2)])
    with pytest.raises(ValueError, match=rf"^the cell \(25×25, POMCP, 100\) mixes records of different resolved "
                                         rf"settings \({re.escape(a)} line 1 and {re.escape(b)} line 1: "):
        report.full_report(report.load_records([a, b]))
    assert report.main([a, b]) == 2
    assert "repeated" not in capsys.readouterr().err  # refused before any repeat is dropped


def test_a_closed_output_pipe_ends_the_report_quietly(tmp_path):
    """`report ... | head` ended in a BrokenPipeError traceback."""
    path = _write_jsonl(tmp_path / "a.jsonl", _point_records(3))
    child = subprocess.Popen([sys.executable, "-m", "experiments.report", path], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    child.stdout.close()  # the reader is gone before the report prints
    err = child.stderr.read().decode()
    assert child.wait(timeout=120) == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_different_task_settings_are_different_rows():
    """The full point identity: task settings, planner settings, budget."""
    records = _point_records(3) + [{**r, "task": {**r["task"], "place_cost": 0.0}, "total_reward": 10.0 + r["seed"]}
                                   for r in _point_records(4)]
    table = parse_table(report.score_table(records))
    assert table["25×25 | 100"]["POMCP"] == _expected([0.0, 1.0, 2.0])
    assert table["25×25, place_cost=0.0 | 100"]["POMCP"] == _expected([10.0, 11.0, 12.0, 13.0])


def test_the_report_names_the_files_and_counts_of_every_cell(tmp_path):
    one = _write_jsonl(tmp_path / "one.jsonl", _point_records(3))
    two = _write_jsonl(tmp_path / "two.jsonl", [{**r, "seed": r["seed"] + 3} for r in _point_records(2)]
                       + [{**r, "planner": {"name": "greedy"}, "budget": 1} for r in _point_records(4)])
    text = report.full_report(report.load_records([one, two]))
    section = text[text.index("## Records of every cell"):].splitlines()
    assert section[1] == "| Records | Task | Planner | Calls | n | Files |"
    assert section[3:] == [f"| episodes | 25×25 | POMCP | 100 | 5 | {one} (3), {two} (2) |",
                           f"| episodes | 25×25 | Greedy | – | 4 | {two} (4) |"]


# ------------------------------------------------------------ probes beyond the reported defects
@pytest.mark.parametrize("change, score, message", [
    ({"total_reward": float("nan")}, "total_reward", "total_reward must be a finite number, got nan"),  # was "–"
    ({"total_reward": True}, "loss", "total_reward must be a finite number, got True"),  # was counted as 1
    ({"total_reward": "1.0"}, "total_reward", "total_reward must be a finite number, got '1.0'"),  # a TypeError
    ({"total_reward": None}, "discounted_return", "has no 'discounted_return' (the score 'discounted_return')"),
])
def test_a_score_that_is_not_a_finite_number_is_refused_naming_the_record(tmp_path, change, score, message):
    records = _point_records(3)
    records[1] = {**records[1], **change}
    if score == "discounted_return":
        records = [{**r, "discounted_return": 0.5} for r in records[:1]] + records[1:2]
    path = _write_jsonl(tmp_path / "a.jsonl", records)
    with pytest.raises(ValueError, match=re.escape(f"{path} line 2") + ".*" + re.escape(message)):
        report.full_report(report.load_records([path]), score=score)
    assert report.main([path, "--score", score]) == 2


def test_a_line_without_its_point_and_files_without_records_are_refused(tmp_path):
    """A record without a seed was 'seed None has two different episodes'; empty files
    printed an empty report with exit 0."""
    path = _write_jsonl(tmp_path / "a.jsonl", [{k: v for k, v in r.items() if k != "seed"} for r in _point_records(2)])
    with pytest.raises(ValueError, match=re.escape(f"{path}: line 1 has no seed (not a sweep record)")):
        report.load_records([path])
    empty = _write_jsonl(tmp_path / "empty.jsonl", [])
    with pytest.raises(ValueError, match=re.escape(f"no records in {empty}")):
        report.load_records([empty])
    assert report.main([empty]) == 2


def test_a_setting_only_newer_records_carry_joins_the_cell_and_a_changed_one_does_not():
    """A field added later (at its default, which keeps the old behaviour) is absent from
    older records; it must not split their cell. A value both record differently must."""
    old = {"task": {"place_cost": 1.0}, "planner": {"c": 1.0}}
    new = {"task": {"place_cost": 1.0}, "planner": {"c": 1.0, "tree_parallel": 1, "score": {"type": "PaperScore"}}}
    a = [{**r, "settings": old} for r in _point_records(3)]
    b = [{**r, "seed": r["seed"] + 3, "settings": new} for r in _point_records(3)]
    assert "(n=6)" in report.full_report(a + b)
    c = [{**r, "seed": r["seed"] + 6, "settings": {**new, "planner": {**new["planner"], "tree_parallel": 4}}}
         for r in _point_records(3)]
    with pytest.raises(ValueError, match=r"planner\.tree_parallel 1 vs 4"):
        report.full_report(a + b + c)


def test_paired_differences_over_common_seeds_against_numpy(tmp_path, capsys):
    rng = np.random.default_rng(11)
    records = []
    planners = (({"name": "pa_pomcpow"}, range(9)), ({"name": "pa_pomcpow", "tree_parallel": 8}, range(3, 12)),
                ({"name": "pomcp"}, range(9)))
    for planner, seeds in planners:
        for budget in (100, 1000):
            for seed in seeds:
                records.append({"task": {"name": "sensor_placement", "grid": 25}, "planner": planner,
                                "budget": budget, "seed": seed, "total_reward": float(seed + rng.normal()),
                                "planning_time_s": [0.1], "simulations": [budget]})
    variant = "pa_pomcpow (tree_parallel=8)"
    table = report.paired_table(records, [(variant, "pa_pomcpow"), ("pomcp", "pa_pomcpow")])
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]
    rows = {tuple(row[:2]): row[2:] for row in cells}
    assert set(rows) == {("25×25", "100"), ("25×25", "1000")}
    for budget in (100, 1000):
        def scores(name, b=budget):
            return {r["seed"]: r["total_reward"] for r in records
                    if report._planner(r) == name and r["budget"] == b}
        for column, (a, b) in enumerate(((variant, "pa_pomcpow"), ("pomcp", "pa_pomcpow"))):
            sa, sb = scores(a), scores(b)
            d = np.array([sa[k] - sb[k] for k in sorted(set(sa) & set(sb))])
            assert len(d) == (6 if a == variant else 9)  # only the common seeds
            expected = f"{d.mean():.2f} ± {d.std(ddof=1) / np.sqrt(len(d)):.2f} (n={len(d)})"
            assert rows[("25×25", str(budget))][column] == expected
    with pytest.raises(ValueError, match=r"no planner 'pomcpow'"):
        report.paired_table(records, [("pomcpow", "pa_pomcpow")])
    # A policy pairs with every budget's episodes of the same seeds (its budget is 1).
    expert = [{"task": {"name": "sensor_placement", "grid": 25}, "planner": {"name": "greedy"}, "budget": 1,
               "seed": seed, "total_reward": float(2 * seed), "planning_time_s": [0.0], "simulations": [0]}
              for seed in range(4, 20)]
    with_policy = report.paired_table(records + expert, [("pa_pomcpow", "greedy")])
    cells = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line.strip("|").split("|")[2].strip()
             for line in with_policy.splitlines()[2:]}
    for budget in (100, 1000):
        pa = {r["seed"]: r["total_reward"] for r in records if report._planner(r) == "pa_pomcpow"
              and r["budget"] == budget}
        d = np.array([pa[k] - 2.0 * k for k in sorted(set(pa) & set(range(4, 20)))])
        assert len(d) == 5 and cells[("25×25", str(budget))] == \
            f"{d.mean():.2f} ± {d.std(ddof=1) / np.sqrt(len(d)):.2f} (n={len(d)})"
    path = tmp_path / "r.jsonl"
    _write_jsonl(path, records)
    assert report.main([str(path), "--paired", variant, "pa_pomcpow"]) == 0
    out = capsys.readouterr().out
    assert "## Paired differences" in out and f"| {variant} − pa_pomcpow |" in out


def test_agreement_table_class_columns_read_old_and_new_records():
    """Records without the class fields (written before them) show "–"; new ones their mean
    ± SE over the seeds where the class rho is defined; two rounding steps in a cell are refused."""
    rng = np.random.default_rng(8)
    task = {"name": "sensor_placement", "grid": 25, "preset": "recommended"}

    def record(planner, seed, **extra):
        return {"scope": "agreement", "task": task, "planner": {"name": planner}, "budget": 1000, "seed": seed,
                "agree": False, "rank_correlation": float(rng.normal()), "shared_actions": 10.0,
                "root_entropy": [1.0, 1.0], **extra}

    old = [record("pomcp", seed) for seed in range(4)]
    new = [record("pa_pomcpow", seed, class_rank_correlation=None if seed == 0 else float(rng.normal()),
                  shared_classes=float(seed + 1), root_classes=[seed + 2, seed + 2], class_resolution=1e-3)
           for seed in range(5)]
    table = report.agreement_table(old + new)
    pomcp = [line for line in table.splitlines() if "| POMCP |" in line][0].split(" | ")
    assert pomcp[5] == "–" and pomcp[7] == "–"
    pa = [line for line in table.splitlines() if "PA-POMCPOW" in line][0].split(" | ")
    rhos = [r["class_rank_correlation"] for r in new[1:]]
    assert pa[5] == f"{np.mean(rhos):.2f} ± {np.std(rhos, ddof=1) / 2:.2f} (n=4)" and pa[7] == "3.0"
    assert "multiples of 0.001" in table
    assert "multiples" not in report.agreement_table(old)
    with pytest.raises(ValueError, match="class_resolution"):
        report.agreement_table(new + [record("pa_pomcpow", 9, class_rank_correlation=0.5, shared_classes=3.0,
                                             root_classes=[3, 3], class_resolution=1e-2)])
