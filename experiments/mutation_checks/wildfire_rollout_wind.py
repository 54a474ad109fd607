"""Equivalence check of Wildfire.rollout_given 26 (the rollout cell gets wind=None): run from a
copy of mutants/ with MUTANT_UNDER_TEST set to the mutant, then to "", and compare the hashes.

Returns of rollout_given for the random and the Expert rollout policy, both clear timings,
6 states (reset, then 0-5 random steps) x 16 noises x 3 step limits; prints a sha256 of
their float32 bytes and the count.
Mutation batch 5's check of that mutant (results/mutation/batch5/equivalent.csv)."""
import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from pajax.tasks import Wildfire

SMALL = {"height": 16, "width": 16, "zone_size": 3, "fire_size": 2, "noise_range": 8.0}
out = []
for policy in ("random", "expert"):
    for timing in ("after", "before"):
        problem = Wildfire(**SMALL, rollout_policy=policy, clear_timing=timing)
        given = jax.jit(problem.rollout_given)
        noise_of = jax.jit(problem.rollout_noise, static_argnums=1)
        env, belief = jax.jit(problem.reset)(jax.random.key(3))
        step = jax.jit(problem.step)
        state = env
        for s in range(6):
            for i in range(16):
                noise = noise_of(jax.random.key(1000 * s + i), 19)
                for steps in (1, 5, 19):
                    out.append(np.float32(given(noise, state, jnp.int32(steps))))
            state = step(jax.random.key(50 + s), belief, state, jnp.int32(17 * s + 5)).state
vals = np.asarray(out, np.float32)
print(len(vals), "returns, nonzero:", int(np.sum(vals != 0)), "sha256:", hashlib.sha256(vals.tobytes()).hexdigest())
