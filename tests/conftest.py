"""Test-wide settings: strict dtype promotion, four fake CPU devices (so sharded code is tested
on CPU), a fast compile, jaxtyping runtime checks on the package (all but `jaxshape.fit`), a
seeded `getkey` fixture, one compilation cache for the whole run, and the longest files
collected first."""

import os
import shutil
import tempfile

from _helpers import FAST_COMPILE  # plain Python: imports no JAX

# The suite compiles with `--xla_backend_optimization_level=0`, without LLVM's optimisation
# passes, and compiling is most of the suite's time: `benchmarks/fig4_13.py --quick` took 59 s
# at XLA's default, 29 s with this flag and 14 s with every program already in a compilation
# cache (back to back on the 2-core VM, 2026-12-17). The kernels run slower but
# compute the same operations; results agree to rounding (last bits; an iterative fit such
# as EM can move further, as it can between machines). The workers and the benchmark, CLI
# and notebook processes they start inherit it; a run whose time is spent running asks for
# XLA's default (`_helpers.subprocess_env(optimised=True)`). Benchmarks, the demo and users
# get XLA's default. A user's own XLA_FLAGS are left alone.
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count=4 {FAST_COMPILE}")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent compilation cache for this run, made by the process that starts pytest and
# inherited by its xdist workers and by the benchmark, CLI and notebook processes they start:
# many of them compile the same programs (the lamp models, the fitness, the searches), which
# is most of a quick benchmark's time on 2 cores. The cache is keyed on the program, the
# compile options and the jaxlib version, so a hit runs the very executable a compile would
# give; it starts empty and is removed when the run ends. A user's own
# JAX_COMPILATION_CACHE_DIR is left alone.
_RUN_CACHE = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _RUN_CACHE = tempfile.mkdtemp(prefix="jaxshape-test-compile-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _RUN_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402
import pytest  # noqa: E402
from jaxtyping import install_import_hook  # noqa: E402

jax.config.update("jax_numpy_dtype_promotion", "strict")

with install_import_hook("jaxshape", "_typechecker.check"):
    import jaxshape.data  # noqa: F401
    import jaxshape.eval  # noqa: F401
    import jaxshape.geometry  # noqa: F401
    import jaxshape.io  # noqa: F401
    import jaxshape.models  # noqa: F401
# jaxshape.fit is imported here without the checks, so that every run sees it the same way
# whatever test file is collected first. Its entry points check their arguments themselves
# and raise the ValueError naming the argument that the tests look for (a runtime type
# checker would raise its own TypeError first, for a pose given as a tuple, say).
import jaxshape.fit  # noqa: E402, F401


@pytest.fixture
def getkey():
    """A function returning fresh, deterministic keys: the same sequence in every test."""
    state = {"key": jax.random.key(1998)}

    def _getkey():
        state["key"], sub = jax.random.split(state["key"])
        return sub

    return _getkey


SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "shared")
DATA = os.path.normpath(os.path.join(SHARED, "data"))


@pytest.fixture
def shared_data():
    """Path to ../shared/data, the real landmark data the project is tested on. Its absence
    is a broken set-up, so it fails the test (naming the folder) rather than skipping it."""
    if not os.path.isdir(DATA):
        pytest.fail(f"these tests read the real landmark data in {DATA}, which must sit beside "
                    "the project (it is never downloaded at run time)")
    return DATA


# `make test` runs one file per xdist worker (`--dist loadfile --no-loadscope-reorder`),
# handed out in collection order as workers free up, so a long file collected last leaves the
# other workers idle while it runs. (xdist's own reordering puts the files with the most tests
# first, which sent the one-test notebooks to the end.) These files and the notebooks take
# from a third of a minute to seven minutes each on 2 cores (the `--durations` table of a
# full run); they go first, so the run ends on short files.
_LONGEST_FIRST = ("test_hpdm_bench.py", "test_scale.py", "test_pivots_bench.py", "test_cli.py",
                  ".ipynb", "test_hpdm.py", "test_pivots.py", "test_robustness_bench.py")


def pytest_collection_modifyitems(config, items):
    def rank(item):
        name = item.path.name
        return next((i for i, end in enumerate(_LONGEST_FIRST) if name.endswith(end)),
                    len(_LONGEST_FIRST))

    items[:] = sorted(items, key=rank)  # stable: a file's tests keep their order


def pytest_unconfigure(config):
    if _RUN_CACHE is not None:
        shutil.rmtree(_RUN_CACHE, ignore_errors=True)
