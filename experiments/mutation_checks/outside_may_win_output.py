"""Output check of select._outside_may_win 15 (a test gap: the flag differs, the picks must not):
run from a copy of mutants/ with MUTANT_UNDER_TEST set to the mutant, then to "", and compare the
hashes. select_subset on 6 instances (A = 4,000-5,500 > 4 x pool_size, one with ties) equals
select_subset_exact; prints a sha256 of the picks.
Mutation batch 5's check of that mutant (results/mutation/batch5/new_kills.csv)."""
import hashlib

import jax.numpy as jnp
import numpy as np

from pajax import scoring as sc
from pajax.scoring import ScoreTerms

out = []
rng = np.random.default_rng(0)
for i in range(6):
    A = 4000 + 300 * i
    r, f = rng.random(A).astype(np.float32), rng.random(A).astype(np.float32)
    if i == 5:
        r, f = np.round(r, 1), np.round(f, 1)
    t = ScoreTerms(jnp.asarray(r), jnp.asarray(f), jnp.asarray(rng.random(A) > 0.1))
    lam = jnp.asarray([0.0, 0.3, 0.7, 1.0, 2.0], jnp.float32)
    got = np.asarray(sc.select_subset(t, lam))
    assert (got == np.asarray(sc.select_subset_exact(t, lam))).all()
    out.append(got)
print(hashlib.sha256(np.concatenate(out).tobytes()).hexdigest())
