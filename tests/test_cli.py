"""The `jaxshape` command, the demo, and the benchmark scripts' --quick runs."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from _helpers import all_finite

from jaxshape import cli, io, models

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600, **kw)


def test_help_lists_commands_without_importing_jax():
    out = run(["-c", "import sys, jaxshape.cli as c; c.build_parser().print_help(); "
                     "print('JAX' if 'jax' in sys.modules else 'NOJAX')"])
    assert out.returncode == 0, out.stderr
    assert "demo" in out.stdout and out.stdout.strip().endswith("NOJAX")
    assert run(["-m", "jaxshape.cli", "--help"]).returncode == 0


def test_no_command_and_bad_arguments_exit_non_zero(capsys):
    assert cli.main([]) == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "--seed", "not-a-number"])
    assert exc.value.code != 0
    assert cli.main(["demo", "--seed", "-3", "--out", "unused"]) == 1
    assert "seed: expected a non-negative integer" in capsys.readouterr().err


def test_demo_quick_writes_every_file(tmp_path):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--quick", "--out", str(out)]) == 0
    expected = {"report.md", "report.json", "modes.png", "variance.png", "PDM.npz",
                "quadratic_PRPDM.npz", "cubic_PRPDM.npz", "hybrid_PDM.npz"}
    assert expected <= set(os.listdir(out))
    report = json.loads((out / "report.json").read_text())
    assert set(report["models"]) == {"PDM", "quadratic PRPDM", "cubic PRPDM", "hybrid PDM"}
    assert all_finite(report)
    for r in report["models"].values():
        assert 0 <= r["accuracy_percent"] < 100 and r["specificity_error"] > 0
    pdm = io.load(out / "PDM.npz", expected_type=models.PDM)
    assert pdm.n_params == report["models"]["PDM"]["n_params"]
    hybrid = io.load(out / "hybrid_PDM.npz", expected_type=models.HybridPDM)
    assert hybrid.mapping.levels == ((0, 1, 2), (3, 4), (5, 6), (7, 8, 9))
    assert (out / "modes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]


@pytest.mark.parametrize("script", ["table3_1.py", "fig3_6.py"])
def test_benchmark_quick_writes_json_and_plot(tmp_path, script):
    j, p = tmp_path / "out.json", tmp_path / "out.png"
    out = run([os.path.join("benchmarks", script), "--quick", "--json", str(j), "--plot", str(p)])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-2].startswith("outcome:")
    result = json.loads(j.read_text())
    assert all_finite(result) and result["params"]["quick"] is True
    assert p.read_bytes()[:4] == b"\x89PNG"
    if script == "table3_1.py":
        ratios = [r["batch_ratio"] for r in result["results"].values()]
        assert np.isclose(result["results"]["Standard PDM"]["batch_ratio"], 1.0)
        assert all(r > 0 for r in ratios)
    else:
        for curve in result["mean"].values():
            assert np.isclose(curve[-1], 1.0, atol=0.01) or curve[-1] <= 1.0 + 1e-6
            assert np.all(np.diff(curve) >= -1e-9)
