"""Grid GP belief against float64 NumPy solves, Monte Carlo and looped references."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pajax.beliefs import gp as gpm
from pajax.kernels import grid_coords

NAMES = ["exponential", "squared_exponential", "authors"]


def numpy_prior(gp):
    """[N, N] float64 prior covariance of a GridGP, by brute force."""
    x = np.asarray(grid_coords(gp.height, gp.width), np.float64)
    sq = ((x[:, None] - x[None]) ** 2).sum(-1)
    if gp.kernel == "exponential":
        return gp.variance * np.exp(-np.sqrt(sq) / gp.length_scale)
    if gp.kernel == "squared_exponential":
        return gp.variance * np.exp(-sq / (2 * gp.length_scale**2))
    return gp.variance * np.exp(-sq / gp.length_scale)


def numpy_posterior(gp, cells, values):
    """Float64 posterior mean [N], covariance [N, N] given noisy observations."""
    cov = numpy_prior(gp)
    cells = np.asarray(cells)
    noise = gp.noise_var + gpm.JITTER * gp.variance
    gram = cov[np.ix_(cells, cells)] + noise * np.eye(len(cells))
    cross = cov[:, cells]
    mean = cross @ np.linalg.solve(gram, np.asarray(values, np.float64))
    return mean, cov - cross @ np.linalg.solve(gram, cross.T)


def random_data(seed, num_cells, n):
    rng = np.random.default_rng(seed)
    return rng.integers(0, num_cells, n).astype(np.int32), rng.normal(size=n).astype(
        np.float32
    )


@pytest.fixture(scope="module")
def gp():
    return gpm.grid_gp(
        "exponential", height=12, width=9, length_scale=3.0, noise_std=0.1
    )


def test_predict_names_a_bad_cell(gp):
    belief = gpm.init_belief(gp, 5)
    n = gp.num_cells
    with pytest.raises(ValueError, match=rf"^cell must lie in \[0, {n}\), got {n}$"):
        gpm.predict(belief, jnp.int32(n))
    with pytest.raises(ValueError, match=r"^cell must have 0 dimension\(s\), got shape \(1,\)$"):
        gpm.predict(belief, jnp.zeros(1, jnp.int32))


@pytest.mark.parametrize("name", NAMES)
def test_posterior_mean_var_matches_numpy_solve(name):
    gp = gpm.grid_gp(
        name, height=10, width=8, length_scale=2.5, variance=1.5, noise_std=0.2
    )
    cells, values = random_data(1, 80, 12)
    mask = np.ones(12, bool)
    mask[[3, 7]] = False
    mean, var = gpm.posterior_mean_var(gp, cells, values, mask)
    want_mean, want_cov = numpy_posterior(gp, cells[mask], values[mask])
    np.testing.assert_allclose(mean, want_mean, atol=2e-5)
    np.testing.assert_allclose(var, np.diag(want_cov), atol=2e-5)


def test_sixty_rank_one_updates_match_fresh_posterior():
    gp = gpm.grid_gp(
        "exponential", height=30, width=30, length_scale=8.0, noise_std=0.05
    )
    cells, values = random_data(2, 900, 60)
    step = jax.jit(gpm.condition)
    belief = gpm.init_belief(gp, 64)
    for cell, value in zip(cells, values, strict=True):
        belief = step(belief, jnp.int32(cell), jnp.float32(value))
    want_mean, want_cov = numpy_posterior(gp, cells, values)
    np.testing.assert_allclose(belief.mean, want_mean, atol=5e-4)
    np.testing.assert_allclose(belief.var, np.diag(want_cov), atol=5e-4)
    assert int(belief.count) == 60 and not bool(belief.overflowed)
    np.testing.assert_array_equal(belief.cells[:60], cells)
    np.testing.assert_array_equal(belief.mask, np.arange(64) < 60)
    # The stored factors reproduce the posterior covariance: Sigma = K - F^T F.
    factors = np.asarray(belief.factors, np.float64)
    np.testing.assert_allclose(
        numpy_prior(gp) - factors.T @ factors, want_cov, atol=5e-4
    )


def test_condition_many_matches_sequential_condition(gp):
    cells, values = random_data(3, gp.num_cells, 9)
    mask = np.array([1, 1, 0, 1, 1, 1, 0, 1, 1], bool)
    many = gpm.condition_many(gpm.init_belief(gp, 10), cells, values, mask)
    seq = gpm.init_belief(gp, 10)
    for cell, value in zip(cells[mask], values[mask], strict=True):
        seq = gpm.condition(seq, jnp.int32(cell), jnp.float32(value))
    chex.assert_trees_all_close(many, seq, atol=1e-6)


def test_predict_reads_the_posterior(gp):
    cells, values = random_data(4, gp.num_cells, 5)
    belief = gpm.condition_many(gpm.init_belief(gp, 5), cells, values)
    want_mean, want_cov = numpy_posterior(gp, cells, values)
    for cell in (0, 17, int(cells[2])):
        mean, var = gpm.predict(belief, jnp.int32(cell))
        np.testing.assert_allclose(
            [mean, var], [want_mean[cell], want_cov[cell, cell]], atol=1e-5
        )


@pytest.mark.parametrize("name", NAMES)
def test_condition_path_matches_posterior_with_all_points(name):
    gp = gpm.grid_gp(name, height=14, width=11, length_scale=4.0, noise_std=0.1)
    cells, values = random_data(5, gp.num_cells, 20)
    cells[15] = cells[14]  # a repeated path cell
    root = gpm.condition_many(gpm.init_belief(gp, 12), cells[:10], values[:10])
    path_mask = np.ones(10, bool)
    path_mask[[2, 6]] = False
    mean, var = gpm.condition_path(root, cells[10:], values[10:], path_mask)
    keep = np.concatenate([np.ones(10, bool), path_mask])
    want_mean, want_cov = numpy_posterior(gp, cells[keep], values[keep])
    np.testing.assert_allclose(mean, want_mean, atol=2e-4)
    np.testing.assert_allclose(var, np.diag(want_cov), atol=2e-4)


@pytest.mark.parametrize("name", NAMES)
def test_path_mean_matches_posterior_mean_everywhere(name):
    """The O(N (C + K)) mean of a path factor = the float64 posterior mean at every cell,
    with a masked gap and a repeated cell in the path."""
    gp = gpm.grid_gp(name, height=13, width=10, length_scale=3.0, noise_std=0.1)
    cells, values = random_data(8, gp.num_cells, 19)
    cells[14] = cells[13]
    root = gpm.condition_many(gpm.init_belief(gp, 10), cells[:9], values[:9])
    path_mask = np.array([1, 1, 0, 1, 1, 1, 0, 1, 0, 0], bool)
    factor = gpm.path_factor(root, cells[9:], values[9:], path_mask)
    mean = gpm.path_mean(root, factor, cells[9:], path_mask)
    keep = np.concatenate([np.ones(9, bool), path_mask])
    want_mean, _ = numpy_posterior(gp, cells[keep], values[keep])
    np.testing.assert_allclose(mean, want_mean, atol=2e-4)
    assert np.abs(want_mean - numpy_posterior(gp, cells[:9], values[:9])[0]).max() > 0.1  # the path matters
    empty = gpm.path_factor(root, cells[9:], values[9:], np.zeros(10, bool))
    np.testing.assert_allclose(gpm.path_mean(root, empty, cells[9:], np.zeros(10, bool)), root.mean, atol=1e-6)


def test_path_conditional_matches_posterior_at_one_cell(gp):
    cells, values = random_data(6, gp.num_cells, 14)
    root = gpm.condition_many(gpm.init_belief(gp, 8), cells[:8], values[:8])
    path_mask = np.array([1, 1, 0, 1, 1, 1], bool)
    keep = np.concatenate([np.ones(8, bool), path_mask])
    want_mean, want_cov = numpy_posterior(gp, cells[keep], values[keep])
    for cell in (0, 55, int(cells[9]), gp.num_cells - 1):
        mean, var = gpm.path_conditional(
            root, cells[8:], values[8:], path_mask, jnp.int32(cell)
        )
        np.testing.assert_allclose(
            [mean, var], [want_mean[cell], want_cov[cell, cell]], atol=2e-5
        )


def test_path_factor_gives_the_path_conditional(gp):
    """Conditioning through the path factor equals the float64 posterior at any cell."""
    cells, values = random_data(6, gp.num_cells, 14)
    root = gpm.condition_many(gpm.init_belief(gp, 8), cells[:8], values[:8])
    path_mask = np.array([1, 1, 1, 1, 0, 0], bool)  # a prefix, as simulations fill it
    inv_chol, whitened, proj = gpm.path_factor(root, cells[8:], values[8:], path_mask)
    keep = np.concatenate([np.ones(8, bool), path_mask])
    want_mean, want_cov = numpy_posterior(gp, cells[keep], values[keep])
    rows, cols = np.divmod(np.asarray(cells[8:]), gp.width)
    for cell in (0, 37, gp.num_cells - 1):
        r, c = divmod(cell, gp.width)
        prior = np.asarray(gp.table)[rows - r + gp.height - 1, cols - c + gp.width - 1]
        cross = np.where(path_mask, prior - np.asarray(root.factors[:, cell]) @ np.asarray(proj), 0)
        gain = np.asarray(inv_chol) @ cross
        mean = float(root.mean[cell]) + gain @ np.asarray(whitened)
        var = float(root.var[cell]) - gain @ gain
        np.testing.assert_allclose([mean, var], [want_mean[cell], want_cov[cell, cell]], atol=3e-5)


def test_path_predict_and_extend_grow_the_factor(gp):
    """Predicting a cell and appending it point by point = the float64 posterior, and the
    grown factor equals the factor of the longer path; inactive or full: unchanged."""
    cells, values = random_data(7, gp.num_cells, 14)
    root = gpm.condition_many(gpm.init_belief(gp, 8), cells[:8], values[:8])
    path_cells, path_values = cells[8:], values[8:]
    noise = gpm.path_noise_var(root)
    factor = gpm.path_factor(root, path_cells, path_values, np.zeros(6, bool))
    for count in range(6):
        mask = np.arange(6) < count
        keep = np.concatenate([np.ones(8, bool), mask])
        want_mean, want_cov = numpy_posterior(gp, cells[keep], values[keep])
        cell = int(path_cells[count])
        point = gpm.path_predict(root, factor, path_cells, mask, jnp.int32(cell), noise)
        np.testing.assert_allclose(
            [point.mean, point.var], [want_mean[cell], want_cov[cell, cell]], atol=3e-5
        )
        np.testing.assert_allclose(point.std, np.sqrt(point.var + noise), rtol=1e-6)
        unchanged = gpm.path_factor_extend(
            factor, point, path_values[count], count=jnp.int32(count), mask=mask,
            active=jnp.bool_(False),
        )
        chex.assert_trees_all_equal(unchanged, factor)
        factor = gpm.path_factor_extend(
            factor, point, path_values[count], count=jnp.int32(count), mask=mask,
            active=jnp.bool_(True),
        )
        want = gpm.path_factor(root, path_cells, path_values, np.arange(6) <= count)
        chex.assert_trees_all_close(factor, want, atol=2e-4)
    full = gpm.path_factor_extend(
        factor, point, 0.0, count=jnp.int32(6), mask=np.ones(6, bool), active=jnp.bool_(True)
    )
    chex.assert_trees_all_equal(full, factor)


def test_lazy_draws_match_the_joint_gaussian():
    """Drawing cells one by one, each given the earlier draws, = one joint draw."""
    gp = gpm.grid_gp(
        "squared_exponential", height=6, width=5, length_scale=2.0, noise_std=0.3
    )
    data_cells, data_values = random_data(7, gp.num_cells, 3)
    root = gpm.condition_many(gpm.init_belief(gp, 4), data_cells, data_values)
    query = jnp.array([4, 11, 4, 23], jnp.int32)  # cell 4 twice: two noisy observations

    def draw_sequence(key):
        values = jnp.zeros(4, jnp.float32)
        for t, sub in enumerate(jax.random.split(key, 4)):
            mask = jnp.arange(4) < t
            if t == 0:
                y = gpm.sample_at(sub, root, query[0])
            else:
                y = gpm.sample_path_at(sub, root, query, values, mask, query[t])
            values = values.at[t].set(y)
        return values

    num = 4000
    draws = np.asarray(
        jax.jit(jax.vmap(draw_sequence))(jax.random.split(jax.random.key(0), num))
    )
    mean, cov = numpy_posterior(gp, data_cells, data_values)
    q = np.asarray(query)
    want_mean = mean[q]
    want_cov = cov[np.ix_(q, q)] + gp.noise_var * np.eye(4)
    std = np.sqrt(np.diag(want_cov))
    np.testing.assert_array_less(
        np.abs(draws.mean(0) - want_mean), 4 * std / np.sqrt(num)
    )
    emp_cov = np.cov(draws, rowvar=False)
    cov_se = np.sqrt((want_cov**2 + np.outer(std**2, std**2)) / num)
    np.testing.assert_array_less(np.abs(emp_cov - want_cov), 4.5 * cov_se)


def test_vmapped_condition_matches_loop(gp):
    cells, values = random_data(8, gp.num_cells, 6)
    beliefs = [
        gpm.condition_many(gpm.init_belief(gp, 6), cells[:k], values[:k])
        for k in (2, 4, 5)
    ]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *beliefs)
    new_cells, new_values = jnp.array([3, 60, 99]), jnp.array([0.4, -1.0, 2.0])
    batched = jax.jit(jax.vmap(gpm.condition))(stacked, new_cells, new_values)
    for b, belief in enumerate(beliefs):
        looped = gpm.condition(belief, new_cells[b], new_values[b])
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, b=b: x[b], batched), looped, atol=1e-6
        )


def test_second_call_does_not_retrace(gp):
    chex.clear_trace_counter()
    belief = gpm.init_belief(gp, 8)
    step = jax.jit(chex.assert_max_traces(gpm.condition, n=1), donate_argnums=0)
    path = jax.jit(chex.assert_max_traces(gpm.condition_path, n=1))
    conditional = jax.jit(chex.assert_max_traces(gpm.path_conditional, n=1))
    cells, values = jnp.array([1, 5, 9]), jnp.array([0.1, 0.2, 0.3])
    for t in range(3):
        belief = step(belief, cells[t], values[t])
        mask = jnp.arange(3) <= t
        path(belief, cells, values, mask)[0].block_until_ready()
        conditional(belief, cells, values, mask, cells[t])[0].block_until_ready()


def test_full_buffer_raises_eagerly_and_flags_under_jit(gp):
    belief = gpm.condition_many(
        gpm.init_belief(gp, 2), jnp.array([1, 2]), jnp.array([0.5, 0.5])
    )
    with pytest.raises(ValueError, match="^belief has no room: observation buffer full"):
        gpm.condition(belief, 3, 1.0)
    with pytest.raises(ValueError, match="^belief has no room: observation buffer full"):
        gpm.condition_many(gpm.init_belief(gp, 2), jnp.array([1, 2, 3]), jnp.zeros(3))
    dropped = jax.jit(gpm.condition)(belief, jnp.int32(3), jnp.float32(1.0))
    assert bool(dropped.overflowed) and not bool(belief.overflowed)
    chex.assert_trees_all_equal(dropped.replace(overflowed=belief.overflowed), belief)


def test_noise_free_repeated_cell_is_finite_and_interpolates():
    gp = gpm.grid_gp(
        "squared_exponential", height=5, width=5, length_scale=2.0, noise_std=0.0
    )
    cells = jnp.array([7, 7, 12, 7], jnp.int32)
    values = jnp.array([1.0, 1.0, -0.5, 1.0], jnp.float32)
    belief = gpm.condition_many(gpm.init_belief(gp, 4), cells, values)
    mean, var = gpm.condition_path(belief, cells, values, jnp.ones(4, bool))
    for arr in (belief.mean, belief.var, belief.factors, mean, var):
        assert np.all(np.isfinite(np.asarray(arr)))
    np.testing.assert_allclose(belief.mean[jnp.array([7, 12])], [1.0, -0.5], atol=1e-3)
    np.testing.assert_allclose(belief.var[jnp.array([7, 12])], 0.0, atol=1e-4)


def test_ten_thousand_random_conditionings_stay_finite_and_bounded():
    """500 fresh beliefs x 20 conditionings on a 2 x 3 grid (many repeats, noise 0)."""
    gp = gpm.grid_gp("exponential", height=2, width=3, length_scale=5.0, noise_std=0.0)

    def run(key):
        cell_key, value_key = jax.random.split(key)
        cells = jax.random.randint(cell_key, (20,), 0, 6)
        values = 3.0 * jax.random.normal(value_key, (20,))
        return gpm.condition_many(gpm.init_belief(gp, 20), cells, values)

    beliefs = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(1), 500))
    for arr in (beliefs.mean, beliefs.var, beliefs.factors):
        assert np.all(np.isfinite(np.asarray(arr)))
    assert np.all(np.asarray(beliefs.var) >= 0.0)
    assert np.all(np.asarray(beliefs.var) <= gp.variance * (1 + 1e-6))


_random_update = jax.jit(
    lambda belief, cells, values, mask: gpm.condition_many(belief, cells, values, mask)
)


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    noise_std=st.sampled_from([0.0, 0.05, 1.0]),
    length_scale=st.floats(0.3, 30.0),
    cells=st.lists(st.integers(0, 11), min_size=12, max_size=12),
    values=st.lists(st.floats(-5.0, 5.0), min_size=12, max_size=12),
    num_used=st.integers(0, 12),
)
def test_variance_stays_between_zero_and_prior(
    name, noise_std, length_scale, cells, values, num_used
):
    gp = gpm.grid_gp(
        name, height=3, width=4, length_scale=length_scale, noise_std=noise_std
    )
    mask = jnp.arange(12) < num_used
    belief = _random_update(
        gpm.init_belief(gp, 12), jnp.array(cells), jnp.array(values), mask
    )
    var = np.asarray(belief.var)
    assert np.all(np.isfinite(var)) and np.all(np.isfinite(np.asarray(belief.mean)))
    assert np.all(var >= 0.0) and np.all(var <= gp.variance * (1 + 1e-6))
    assert int(belief.count) == num_used


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"length_scale": -1.0}, "length_scale"),
        ({"length_scale": float("nan")}, "length_scale"),
        ({"variance": 0.0}, "variance"),
        ({"noise_std": -0.1}, "noise_std"),
        ({"height": 0}, "height"),
        ({"kernel": "matern"}, "kernel"),
    ],
)
def test_grid_gp_rejects_bad_config(kwargs, field):
    config = dict(
        kernel="exponential", height=4, width=4, length_scale=1.0, noise_std=0.1
    )
    config.update(kwargs)
    with pytest.raises(ValueError, match=field):
        gpm.grid_gp(**config)


def test_bad_observations_raise_naming_the_argument(gp):
    belief = gpm.init_belief(gp, 4)
    cells, values, mask = jnp.array([1, 2]), jnp.array([0.1, 0.2]), jnp.ones(2, bool)
    with pytest.raises(ValueError, match="capacity"):
        gpm.init_belief(gp, 0)
    with pytest.raises(ValueError, match="value"):
        gpm.condition(belief, 3, jnp.nan)
    with pytest.raises(ValueError, match="cell"):
        gpm.condition(belief, gp.num_cells, 1.0)
    with pytest.raises(ValueError, match="cell"):
        gpm.condition(belief, 1.5, 1.0)
    with pytest.raises(ValueError, match="values"):
        gpm.condition_many(belief, cells, jnp.array([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match="values"):
        gpm.condition_path(belief, cells, jnp.array([0.1, jnp.inf]), mask)
    with pytest.raises(ValueError, match="mask"):
        gpm.condition_path(belief, cells, values, jnp.ones(3, bool))
    with pytest.raises(ValueError, match="cells"):
        gpm.posterior_mean_var(gp, jnp.array([[1, 2]]), values, mask)
    with pytest.raises(ValueError, match=r"^values must have shape \(2,\), got \(3,\)$"):
        gpm.posterior_mean_var(gp, cells, jnp.array([0.1, 0.2, 0.3]), mask)
    with pytest.raises(ValueError, match="cell"):
        gpm.path_conditional(belief, cells, values, mask, -1)


def test_condition_under_jit_marks_only_cells_outside_the_grid(gp):
    """Traced cells cannot raise: a cell outside [0, N) marks the belief (its values NaN),
    the first and the last cell do not. A batched belief is refused eagerly."""
    belief = gpm.init_belief(gp, 4)
    condition = jax.jit(gpm.condition)
    for cell in (0, gp.num_cells - 1):
        assert not np.any(np.isnan(np.asarray(condition(belief, cell, 0.5).values))), cell
    for cell in (-1, gp.num_cells):
        assert np.all(np.isnan(np.asarray(condition(belief, cell, 0.5).values))), cell
    batched = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), belief)
    with pytest.raises(ValueError, match=r"^belief must be one \(unbatched\) belief; vmap the call instead$"):
        gpm.condition(batched, 0, 0.5)


def test_fft_size_is_the_smallest_5_smooth_integer_at_least_n():
    from pajax.beliefs.gp.field import _fft_size

    def smooth(m):
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        return m == 1

    for n in range(0, 130):
        assert _fft_size(n) == min(m for m in range(1, 2 * n + 2) if m >= n and smooth(m)), n


@pytest.mark.parametrize("height,width", [(5, 4), (4, 5), (6, 7)])
def test_circulant_embedding_reproduces_the_kernel_at_every_grid_offset(height, width):
    """The torus must be at least 2 (side - 1) wide, or offsets wrap: its covariance of cell
    (0, 0) with (i, j), from the stored eigenvalues, equals the kernel at (i, j) on the grid."""
    from pajax.beliefs.gp.field import _circulant_embedding, _kernel_float64

    embedding = _circulant_embedding("squared_exponential", 1.0, 2.0, height, width)
    eigenvalues = embedding.sqrt_eigenvalues.astype(np.float64) ** 2 * embedding.sqrt_eigenvalues.size
    torus = np.fft.ifft2(eigenvalues).real  # [m1, m2]: cov((0, 0), (i, j)) on the torus
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    want = _kernel_float64("squared_exponential", 1.0, 2.0, np.stack([rows, cols], -1).reshape(-1, 2))
    np.testing.assert_allclose(torus[:height, :width], want.reshape(height, width),
                               atol=2e-6 + embedding.error_bound)
