import os
import shutil
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

# JAX's persistent compilation cache, shared by this test session's processes: the pytest
# process makes a temporary folder (never the user's cache or home) and removes it at the
# end; pytest-xdist workers and the subprocesses that tests start inherit it through the
# environment, so one problem compiled by one worker is read from disk by the others. The
# cache is keyed by the compiled program itself, so it never serves another program.
# Mutation testing runs without it (each mutant's process compiles afresh).
_CACHE_OWNER = False
if os.environ.get("MUTANT_UNDER_TEST") is None:
    if "PAJAX_TEST_JAX_CACHE" not in os.environ:
        os.environ["PAJAX_TEST_JAX_CACHE"] = tempfile.mkdtemp(prefix="pajax-test-jax-cache-")
        _CACHE_OWNER = True
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ["PAJAX_TEST_JAX_CACHE"]
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")


# Mutation testing (mutmut; [tool.mutmut] in pyproject.toml, docs/test_mutations.md). mutmut
# runs the suite once with MUTANT_UNDER_TEST=stats to learn which tests call each function,
# then one process per mutant (MUTANT_UNDER_TEST=<module>.<mutant>), forked from a server
# that has imported the libraries but run no JAX code. Code under jit runs only while it is
# traced, so compiled functions must not outlive a test in the stats run (a test that hits
# the compile cache would not be recorded as a caller), nor reach a mutant's process (a
# compiled original would hide the mutant).
_MUTMUT_MODES = {"", "stats", "fail", "list_all_tests", "mutant_generation"}

# The tests a mutant of each module is run against: the files that test that module (mutmut
# picks, among them, the tests that call the mutated function, fastest first, and stops at
# the first failure). Long end-to-end tests elsewhere would make every surviving mutant cost
# minutes; first match wins.
_RULES = ("test_dynamic_subset.py", "test_stochastic_selection.py")  # E(h) rules, learned scores
_MUTATION_TESTS = {
    "pajax.search.tree.": ("test_tree.py", "test_search_whitebox.py", "test_search.py", "test_tree_parallel.py"),
    "pajax.search.prioritized.": ("test_pa_widening.py", "test_search.py", "test_params.py", "test_parts.py",
                                  *_RULES, "test_learned_scores.py", "test_per_episode_params.py"),
    "pajax.search.protocols.": ("test_protocols.py", "test_parts.py"),
    "pajax.search.jsonform.": ("test_jsonform.py",),
    "pajax.search.selection.": ("test_pa_widening.py", "test_search.py", "test_params.py", "test_parts.py", *_RULES),
    "pajax.search.": ("test_search_whitebox.py", "test_search.py", "test_tree.py", "test_search_light_dark.py",
                      "test_parts.py", "test_params.py", "test_pa_widening.py", *_RULES, "test_learned_scores.py",
                      "test_tree_parallel.py", "test_per_episode_params.py"),
    "pajax.scoring.": ("test_scoring.py", "test_pa_widening.py", "test_stochastic_selection.py"),
    "pajax.beliefs.": ("test_gp.py", "test_gp_fit.py", "test_gaussian.py", "test_kernels.py"),
    "pajax.tasks.": ("test_sensor_placement.py", "test_wildfire.py", "test_learned_scores.py"),
}


def _clear_compiled():
    """Forget every compiled function and every cache that holds a result of pajax code."""
    import functools
    import gc

    import _shared

    from pajax.beliefs.gp import field
    from pajax.search import device
    from pajax.tasks import SensorPlacement, Wildfire

    jax.clear_caches()
    _shared.clear_caches()
    device._CACHE.clear()
    field._cached_embedding.cache_clear()
    for obj in gc.get_objects():
        if isinstance(obj, (SensorPlacement, Wildfire)):
            for name, attr in vars(type(obj)).items():
                if isinstance(attr, functools.cached_property):
                    obj.__dict__.pop(name, None)


def pytest_sessionstart(session):
    mutant = os.environ.get("MUTANT_UNDER_TEST", "")
    if mutant not in _MUTMUT_MODES:
        _clear_compiled()


def pytest_runtest_setup(item):
    if os.environ.get("MUTANT_UNDER_TEST") == "stats":
        _clear_compiled()


def pytest_collection_modifyitems(config, items):
    mutant = os.environ.get("MUTANT_UNDER_TEST", "")
    if mutant in _MUTMUT_MODES:
        return
    files = next((f for prefix, f in _MUTATION_TESTS.items() if mutant.startswith(prefix)), None)
    if files is None:
        return
    keep = [item for item in items if item.path.name in files]
    config.hook.pytest_deselected(items=[item for item in items if item.path.name not in files])
    items[:] = keep


def pytest_unconfigure(config):
    if _CACHE_OWNER:
        shutil.rmtree(os.environ["PAJAX_TEST_JAX_CACHE"], ignore_errors=True)
