"""Small helpers shared by the test modules."""

import json
import math
import os
import subprocess
import sys


def all_finite(obj) -> bool:
    """Whether every float in a nested JSON-like structure (dicts, lists) is finite."""
    if isinstance(obj, dict):
        return all(all_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return all(all_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PNG = b"\x89PNG\r\n\x1a\n"

# The suite compiles without LLVM's optimisation passes (set in conftest.py; see there).
FAST_COMPILE = "--xla_backend_optimization_level=0"


def subprocess_env(*, device_count: int | None = None, optimised: bool = False, **extra):
    """The environment for a Python subprocess: this process's, with its XLA flags kept but
    for `--xla_force_host_platform_device_count` set to `device_count` (when given), and,
    with `optimised`, XLA's default optimisation level instead of the suite's fast compile
    (for a run whose time is spent running, not compiling); plus `extra` variables."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    if device_count is not None:
        flags = [f for f in flags if not f.startswith("--xla_force_host_platform_device_count")]
        flags.append(f"--xla_force_host_platform_device_count={device_count}")
    if optimised:
        flags = [f for f in flags if f != FAST_COMPILE]
    return {**os.environ, "XLA_FLAGS": " ".join(flags), **extra}


VERDICTS = ("held", "not held", "not tested")
CLAIM_KEYS = {"claim", "thesis", "measured", "interval", "verdict", "note"}


def check_claims(result: dict, lines: list[str]) -> None:
    """A benchmark's JSON `claims` (`benchmarks/_claims.py`): well formed, one printed
    `outcome:` line each, in order, and the same lines under `outcome`."""
    claims = result["claims"]
    assert claims and isinstance(result["quick"], bool)
    printed = [line for line in lines if line.startswith("outcome:")]
    assert len(printed) == len(claims)
    for c, line in zip(claims, printed):
        assert set(c) == CLAIM_KEYS and c["verdict"] in VERDICTS, c
        assert line.startswith(f"outcome: {c['claim']}: {c['verdict']} (thesis "), line
        assert c["interval"] is None or len(c["interval"]) == 2
    if "outcome" in result:
        assert result["outcome"] == "\n".join(printed)


def run_quick(script, tmp_path, timeout=400):
    """Run `benchmarks/<script> --quick` with JSON and PNG output into `tmp_path`; check it
    ends with its outcome lines, writes finite JSON holding them (and its claims, where it
    has them) and a PNG; return `(json payload, png path)`."""
    j, p = tmp_path / "out.json", tmp_path / "out.png"
    out = subprocess.run(
        [sys.executable, os.path.join("benchmarks", script), "--quick", "--json", str(j),
         "--plot", str(p)], capture_output=True, text=True, cwd=ROOT, timeout=timeout)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[-1].startswith("wrote ")
    assert lines[-2].startswith("outcome:")
    result = json.loads(j.read_text())
    if "claims" in result:
        check_claims(result, lines)
    else:
        assert result["outcome"] == lines[-2]
    assert result["params"]["quick"] is True
    assert all_finite(result)
    assert all(isinstance(v, bool) for v in result["held"].values())
    assert p.read_bytes()[:8] == PNG
    return result, p
