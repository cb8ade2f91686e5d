import os
import sys

import jax

# Design numerics and thesis numbers are checked in float64; float32 is covered explicitly
# by the tests that promise it.
jax.config.update("jax_enable_x64", True)

# The test process runs on XLA's default CPU setup (one device): start the backend now, so that
# a CLI command called in-process (`jaxmrac tune` calls `jaxmrac.configure_cpu` when it can)
# cannot change the flags, the device count or the numerics of the tests that follow. The
# multi-device paths are tested in subprocesses of their own.
jax.devices()

sys.path.insert(0, os.path.dirname(__file__))  # `import helpers`

# The persistent compilation cache (`jaxmrac.enable_compilation_cache`, called by the CLI and
# the notebooks the tests run) stays off in the test process: each test compiles what it
# runs. `tests/test_xla.py` checks the cache in subprocesses of its own.
os.environ.setdefault("JAXMRAC_NO_CACHE", "1")


import pytest  # noqa: E402

# The test modules that take longest (seconds on the 2-core CI machine, measured with
# `--durations=0`), heaviest first. `pytest -n 2 --dist loadscope` (the README's command) sends
# each module to one worker in the order collected (`pytest_configure` turns xdist's reordering
# off: it would order modules by their number of tests, and a module of four long figure tests
# started last leaves the other worker idle for minutes); the longest first is the classic
# greedy schedule. Modules not listed follow in their usual order.
HEAVIEST_FIRST = (
    "test_tuning.py",
    "test_notebooks.py",
    "test_figures_uav.py",
    "test_sim_batch.py",
    "test_sim_simulate.py",
    "test_figures_spacecraft.py",
    "test_montecarlo.py",
    "test_sim_bad_input.py",
    "test_cli_tune.py",
    "test_docs.py",
    "test_sim_metrics.py",
)


def pytest_configure(config):
    if hasattr(config.option, "loadscopereorder"):  # pytest-xdist >= 3.8 (--no-loadscope-reorder)
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # (stable)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop JAX's compiled programs after each test module. Each XLA:CPU executable holds
    memory mappings of its own, and the whole suite in one process compiles thousands of
    them: without this it passes Linux's default limit of 65 530 mappings per process
    (`vm.max_map_count`) near the end, where LLVM's JIT then fails to map code and the process
    dies with a segmentation fault. Modules share no programs worth keeping (their fixtures
    are module-scoped)."""
    yield
    jax.clear_caches()


@pytest.fixture(autouse=True)
def _figures_follow_the_conventions():
    """Every figure a test writes through `jaxmrac.figures._plot.save` (the thesis figures and
    the reproductions' maps and curves, as `jaxmrac reproduce` writes them) follows the paper
    conventions that `_plot.conventions` checks: no title naming the figure, a unit on every
    axis with tick labels, no overlapping labels. (`jaxmrac.plotting`, the Monte Carlo plots
    of a user's study, labels sampled names by their names: the user gives their units.)"""
    from jaxmrac.figures import _plot

    _plot.PROBLEMS = {}
    yield
    bad = {p.name: v for p, v in _plot.PROBLEMS.items() if v}
    _plot.PROBLEMS = None
    assert not bad, f"figures that break the conventions of jaxmrac.figures._plot: {bad}"
