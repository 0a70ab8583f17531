"""Every public entry point rejects bad input with a `ValueError` that names the argument, what
was expected and what came, and a rejected write leaves no file behind.

The cases themselves live in `benchmarks/_bad_inputs.py`, which `benchmarks/robustness.py`
also counts, so the reliability table (docs/reliability.md) and this test see the same list.
"""

import collections
import importlib.util
import os

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location(
    "_bad_inputs", os.path.join(HERE, "..", "benchmarks", "_bad_inputs.py"))
bad_inputs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bad_inputs)

FX = bad_inputs.Fixtures(None)  # its folder is set per run by the fixture below
CASES = bad_inputs.cases(FX)


@pytest.fixture(scope="module", autouse=True)
def _folder(tmp_path_factory):
    FX.folder = str(tmp_path_factory.mktemp("bad_inputs"))


@pytest.mark.parametrize(
    "case", CASES, ids=[f"{c.entry}-{c.argument}-{i}" for i, c in enumerate(CASES)])
def test_bad_input_is_rejected_naming_the_argument(case):
    ok, message = bad_inputs.verdict(case)
    assert ok, f"{case.entry}({case.argument}: {case.what}): {message}"


def test_catalogue_covers_every_layer():
    per_layer = collections.Counter(c.layer for c in CASES)
    for layer in ("geometry", "models", "image", "fit", "track", "io", "eval", "mesh"):
        assert per_layer[layer] >= 2, per_layer


def test_verdict_fails_a_vague_or_missing_error():
    """The judge itself: an accepted input, a TypeError and a message that does not name the
    argument all fail."""
    def raise_(exc):
        raise exc

    make = lambda call, arg="x": bad_inputs.Case("t", "f", arg, "w", call)  # noqa: E731
    assert not bad_inputs.verdict(make(lambda: None))[0]
    assert not bad_inputs.verdict(make(lambda: raise_(TypeError("x: expected 1, got 2"))))[0]
    assert not bad_inputs.verdict(make(lambda: raise_(ValueError("bad shape"))))[0]
    assert not bad_inputs.verdict(make(lambda: raise_(ValueError("x is wrong"))))[0]
    assert bad_inputs.verdict(make(lambda: raise_(ValueError("x: expected 1, got 2"))))[0]


def test_rejected_writes_leave_nothing(tmp_path):
    from jaxshape import io

    out = tmp_path / "shape.pts"
    with pytest.raises(ValueError, match="points:"):
        io.write_pts(out, np.full((4, 2), np.nan))
    with pytest.raises(ValueError, match="model:"):
        io.save(tmp_path / "model.npz", np.zeros(3))
    assert list(tmp_path.iterdir()) == []
    # A failed overwrite keeps the old file intact.
    io.write_pts(out, np.ones((3, 2)))
    before = out.read_bytes()
    with pytest.raises(ValueError, match="points:"):
        io.write_pts(out, np.zeros((3, 3)))
    assert out.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["shape.pts"]
