"""`benchmarks/robustness.py --quick`: its table's claims hold (every bad input rejected
clearly, no fault run or long run with a NaN, the reseeding tracker back on the object after
every fault)."""

from _helpers import run_quick


def test_robustness_quick(tmp_path):
    result, _ = run_quick("robustness.py", tmp_path, timeout=600)
    bad = result["bad_inputs"]
    assert bad["tried"] >= 90 and bad["rejected_clearly"] == bad["tried"]
    assert {"geometry", "models", "image", "fit", "track", "io", "cli"} <= set(bad["per_layer"])
    assert all(f["non_finite"] == 0 for f in result["faults"].values())
    assert result["long_run"]["non_finite"] == 0
    assert all(result["held"].values()), result["held"]
    # The thesis's tracker alone does not come back after the object left the image.
    assert not result["faults"]["exit and re-entry / CONDENSATION"]["recovered"]
