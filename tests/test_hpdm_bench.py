"""The Chapter 4 reproduction scripts (Figs 4.12-4.15): each runs with --quick, prints a
table ending in an outcome line per claim, writes finite JSON holding those claims, and a
PNG."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from _helpers import ROOT, all_finite, run_quick


@pytest.mark.parametrize("script", ["fig4_12.py", "fig4_13.py", "fig4_14.py", "fig4_15.py"])
def test_chapter4_benchmark_quick(tmp_path, script):
    result, _ = run_quick(script, tmp_path)
    params = result["params"]
    verdicts = [c["verdict"] for c in result["claims"]]
    if script == "fig4_15.py":   # the same bands and patches at --quick size: all tested
        assert "not tested" not in verdicts
    elif script == "fig4_13.py":   # only the linear PDM's accuracy is tested at --quick size
        assert verdicts[0] != "not tested" and set(verdicts[1:]) == {"not tested"}
    else:
        assert set(verdicts) == {"not tested"}
    if script == "fig4_12.py":
        acc = np.asarray(result["accuracy_percent"]["all"])
        spec = np.asarray(result["specificity"]["all"])
        assert acc.shape == (params["n_sets"], len(params["overlaps"]), len(params["ks"]))
        assert spec.shape == acc.shape
        assert np.all(acc >= 0) and np.all(spec > 0)
        assert 0 < result["specificity_floor"] < spec.min()
    elif script == "fig4_13.py":
        acc = result["accuracy_percent"]
        assert acc["linear PDM"]["mean"][0] < acc["nearest training example"]["mean"][0]
        assert result["ratio_hpdm_to_constraint_surface_k20"] > 0
        assert result["ratio_hpdm_to_linear_pdm_k20"] > 0
        for name in result["summary"]:
            assert len(acc[name]["mean"]) == len(params["ks"])
    elif script == "fig4_14.py":
        acc = np.asarray(result["accuracy_percent"]["all"])
        assert acc.shape == (params["n_sets"], len(params["es"]))
        assert np.all(acc >= 0)
    else:
        for case, scores in result["scores"].items():
            assert scores["training points"]["inside"] == 1.0, case
            for s in scores.values():
                assert 0.0 <= s["inside"] <= 1.0 and s["thickness"] >= 0.0
        assert "beyond_ends_p99" in result["scores"]["U-15"]["training points"]


def test_select_k_quick(tmp_path):
    j = tmp_path / "out.json"
    out = subprocess.run([sys.executable, os.path.join("benchmarks", "select_k.py"), "--quick",
                          "--json", str(j)], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(j.read_text())
    assert all_finite(result) and result["outcome"].startswith("outcome:")
    ks = result["params"]["ks"]
    scores = result["holdout_scores"]
    assert result["results"]["held-out accuracy"]["k"] == ks[int(np.argmin(scores))]
    assert result["results"]["mixture BIC"]["k"] in ks
