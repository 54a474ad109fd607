"""Adding a selection rule as docs/architecture.md describes it: one new module (here the
rule class below stands for it) and one registration line, then a spec names it and
PA-POMCPOW plans with it; nothing else is edited."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _rules import OneShotRule

from pajax.experiment import registry
from pajax.search import plan
from pajax.search.jsonform import JsonForm
from pajax.search.selection import SELECTION_RULES


# ---- the new module: a toy rule, E(h) = the k valid actions of lowest id ----
@dataclasses.dataclass(frozen=True)
class LowestIds(OneShotRule, JsonForm):
    """Toy selection rule: the ``k`` valid actions of lowest id, in id order, once (the
    members every one-scoring plain rule shares come from ``OneShotRule``)."""

    k: int = 2

    def size(self, num_lambdas):
        return int(self.k)

    def select(self, terms, lambdas, cursor, salt):
        del lambdas, cursor, salt
        ids = jnp.arange(terms.valid.shape[0])
        order = jnp.argsort(jnp.where(terms.valid, ids, ids.shape[0] + ids))[: self.k].astype(jnp.int32)
        return order, terms.valid[order], terms.reward[order]


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setattr(SELECTION_RULES, "members", dict(SELECTION_RULES.members))  # undone after the test
    SELECTION_RULES.register("lowest_ids", LowestIds)  # ---- the one registration line ----
    return LowestIds


def test_a_registered_rule_is_named_by_a_spec_and_plans(registered):
    entry, problem, config = registry.build({"name": "tiger"},
                                            {"name": "pa_pomcpow", "selection": {"name": "lowest_ids", "k": 2}}, 60)
    assert config.selection == LowestIds(k=2)
    # its record form reads back to the same config
    assert type(config).from_dict(config.to_dict()) == config
    keys = jax.random.split(jax.random.key(3), 2)
    beliefs = jax.tree.map(lambda x: jnp.stack([x, x]), problem.reset(jax.random.key(0))[1])
    actions, stats = plan(problem, config, keys, beliefs)
    valid = np.flatnonzero(np.asarray(problem.root_valid_actions(jax.tree.map(lambda x: x[0], beliefs))))
    for a, s in zip(np.asarray(actions), stats):
        # the root's children are exactly E(root) = the two valid actions of lowest id
        assert sorted(s.root_actions.tolist()) == sorted(valid[:2].tolist())
        assert int(a) in valid[:2]


def test_a_taken_name_is_refused(registered):
    with pytest.raises(ValueError, match="name: 'subset' is already registered"):
        SELECTION_RULES.register("subset", LowestIds)
