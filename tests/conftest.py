"""Test-wide settings: strict dtype promotion, four fake CPU devices (so sharded code is tested
on CPU), jaxtyping runtime checks on the package, and a seeded `getkey` fixture."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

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
    """Path to ../shared/data; skips (with the reason) when the checkout has none beside it."""
    if not os.path.isdir(DATA):
        pytest.skip(f"real data folder {DATA} is missing (it lives beside the project)")
    return DATA
