"""The mapping-design benchmarks (Figs 3.8-3.9 and 3.11) run with --quick, write finite JSON
and a PNG, and print an outcome line per claim."""

import json
import os
import subprocess
import sys

from _helpers import all_finite, check_claims

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600)


def check_quick_run(tmp_path, script):
    j, p = tmp_path / "out.json", tmp_path / "out.png"
    out = run([os.path.join("benchmarks", script), "--quick", "--json", str(j), "--plot", str(p)])
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[-1] == f"wrote {j}" and lines[-2].startswith("outcome:")
    result = json.loads(j.read_text())
    assert all_finite(result) and result["params"]["quick"] is True
    check_claims(result, lines)
    assert isinstance(result["outcome_held"], bool)
    assert p.read_bytes()[:4] == b"\x89PNG"
    return result


def test_fig3_11_quick(tmp_path):
    result = check_quick_run(tmp_path, "fig3_11.py")
    # two values per sweep: no trend is tested at --quick size
    assert {c["verdict"] for c in result["claims"]} == {"not tested"}
    assert result["sweep_a"] and result["sweep_E"] and result["sweep_P"]
    for setting in result["sweep_a"] + result["sweep_E"] + result["sweep_P"]:
        assert 0.0 <= setting["annotator"]["failure_rate"] <= 1.0
        assert setting["given_sets"]["mean"] > 0.0
    # with the true rigid sets the pivot solve is more accurate at a wider swing
    a = {(s["sigma_a_deg"], s["sigma_n_px"]): s for s in result["sweep_a"]}
    for sn in result["params"]["sigma_n_px"]:
        lo, hi = min(result["params"]["sigma_a_deg"]), max(result["params"]["sigma_a_deg"])
        assert a[(hi, sn)]["given_sets"]["mean"] < a[(lo, sn)]["given_sets"]["mean"]


def test_fig3_8_9_quick(tmp_path, shared_data):
    result = check_quick_run(tmp_path, "fig3_8_9.py")
    # --quick runs on the same 40 hands: every finding is tested
    assert len(result["claims"]) == len(result["flags"])
    assert all(c["verdict"] != "not tested" for c in result["claims"])
    assert result["compacter"]["base_set_size"] >= 3
    assert len(result["annotator"]["rigid_sets"]) >= 3
    assert result["compacter"]["eigenvalue_sum"] < result["compacter"]["pdm_eigenvalue_sum"]


def test_fig3_8_9_without_data_says_so(tmp_path):
    env_dir = tmp_path / "nothing"
    out = subprocess.run([sys.executable, os.path.join("benchmarks", "fig3_8_9.py"), "--quick"],
                         capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "JAXSHAPE_DATA": str(env_dir)})
    assert out.returncode != 0
    assert "IMM hand data are missing" in out.stderr
