"""Bit for bit: committed Table-1 and tree-depth records rerun with today's code.

A refactor keeps results. These slow tests rerun a fixed selection of the committed records
(:func:`experiments.reproduce.selection`: 45 records, 15 per grid) through the sweep runner
and compare every figure that depends only on the seed (actions, rewards, steps,
simulations, node counts, depths, PA scorings); timings are left out.

XLA compiles for the host CPU, and the last bits of float results differ between CPU types;
PA-POMCPOW decides exact score ties by them. Where this machine type has a fixture
(``tests/data/reproduce/<fingerprint>.jsonl``, made by ``python -m experiments.reproduce``
from the code that made the records), every record is compared with it, exactly. Elsewhere
the committed records themselves are the reference: POMCP's and POMCPOW's must match exactly,
PA-POMCPOW's are expected to (xfail, not strict, where they do not: the records' machine type
is unknown, so a difference there cannot tell a change of code from a change of CPU).

Select one grid with ``-k g25`` etc.
"""

from __future__ import annotations

import pytest

from experiments import reproduce
from pajax.sweep.provenance import machine

SELECTION = reproduce.selection()
FIXTURE = reproduce.load_fixture()


def test_selection_covers_every_grid_planner_and_budget():
    table1 = [r for r in SELECTION if r.get("scope") != "first_step"]
    assert len(table1) == 30 and len(SELECTION) == 45
    combos = {(r["task"]["grid"], r["planner"]["name"], r["budget"]) for r in table1}
    assert len(combos) == 27


def test_a_fixture_covers_the_selection_with_the_records_fields():
    fixtures = sorted(reproduce.FIXTURES.glob("*.jsonl"))
    assert fixtures, "no fixture committed"
    ids = {reproduce.record_id(r) for r in SELECTION}
    for path in fixtures:
        fixture = reproduce.load_fixture(path.stem)
        assert set(fixture) <= ids and fixture, path.name
        for rec in SELECTION:
            figures = fixture.get(reproduce.record_id(rec))
            if figures is not None:
                assert set(figures) == set(reproduce.compared(rec)), path.name


def test_machine_fingerprint_follows_cpu_model_and_isa():
    base = "model name\t: Some CPU\nflags\t\t: sse4_2 avx avx2 fma\n"
    assert machine(base)["isa"] == ["sse4_2", "avx", "avx2", "fma"]
    assert machine(base) == machine(base)
    assert machine(base)["fingerprint"] != machine(base.replace("fma", "fma avx512f"))["fingerprint"]
    assert machine(base)["fingerprint"] != machine(base.replace("Some", "Other"))["fingerprint"]
    assert machine(base.replace("fma", "fma pni ssse3"))["fingerprint"] == machine(base)["fingerprint"]


@pytest.mark.slow
@pytest.mark.parametrize("record", SELECTION, ids=reproduce.record_id)
def test_committed_record_reproduces(record):
    fresh = reproduce.rerun(record)
    rid = reproduce.record_id(record)
    if FIXTURE is not None and rid in FIXTURE:
        for field, value in FIXTURE[rid].items():
            assert fresh[field] == value, f"{field} (against this machine's fixture)"
        return
    expected = reproduce.compared(record)
    same = all(fresh[field] == value for field, value in expected.items())
    if not same and record["planner"]["name"] == "pa_pomcpow":
        pytest.xfail(f"differs from the record, and this machine ({machine()['fingerprint']}) has no "
                     "fixture: PA-POMCPOW's score ties fall by the CPU's last bits")
    for field, value in expected.items():
        assert fresh[field] == value, field
