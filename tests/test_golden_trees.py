"""Golden tiny trees, bit for bit (see :mod:`experiments.golden_trees`): problems whose
action values and scores have no exact ties, so a refactor that keeps the search keeps
these trees exactly. Regenerate after a deliberate change:
``python -m experiments.golden_trees --write``."""

import json

import numpy as np
import pytest

from experiments import golden_trees

STORED = json.loads(golden_trees.GOLDEN.read_text())


def test_every_case_is_stored():
    assert sorted(STORED) == sorted(golden_trees.CASES)


@pytest.mark.parametrize("case", golden_trees.CASES)
def test_tree_is_the_golden_one(case):
    tree = golden_trees.case_tree(case)
    stored = STORED[case]
    assert set(tree) == set(stored)
    for field in sorted(stored):
        assert tree[field] == stored[field], field
    assert len(stored["obs_total_n"]) > 3 and sum(stored["act_n"]) > 0  # a real tree, not an empty one


def test_the_sensor_case_has_no_near_score_ties():
    """At the root, PA-POMCPOW's scores (min-max normalised terms, as the paper's score)
    of any two valid actions differ by far more than float32 rounding, for every lambda."""
    import jax

    problem = golden_trees._sensor()
    # compiled (op by op every operation compiles on its own)
    _, belief = jax.jit(problem.reset)(jax.random.PRNGKey(0))
    terms = jax.jit(lambda b: problem.score_terms(b, problem.root_node_belief(b)))(belief)
    valid = np.asarray(terms.valid)
    reward, info = (np.asarray(t, np.float64)[valid] for t in (terms.reward, terms.info))
    assert valid.sum() > 20

    def unit(x):
        return (x - x.min()) / (x.max() - x.min())

    for lam in golden_trees._LAMBDAS["sensor"]:
        score = np.sort(unit(reward) + lam * unit(info))
        assert np.min(np.diff(score)) > 1e-6, lam
