"""A benchmark's verdicts on the thesis's claims, computed from its measured numbers.

Each script that tests a claim of the thesis builds one `claim(...)` per claim from its
results (a pure function of the numbers, so a test can feed it numbers that contradict the
claim), prints them with `report` (one `outcome:` line each) and writes the same list under
`"claims"` in its JSON, in the form of `REPRODUCTION.md`:

    {"claim": ..., "thesis": ..., "measured": ..., "interval": [lo, hi] or null,
     "verdict": "held" | "not held" | "not tested", "note": ...}

A claim whose test needs more than the run's sizes give (a `--quick` run) is `"not tested"`
with the reason, never a verdict; `benchmarks/table.py` makes the reproduction table from
these files.
"""

from __future__ import annotations

import math

import numpy as np

VERDICTS = ("held", "not held", "not tested")
QUICK = "not tested at --quick size"


def claim(text: str, thesis: str, measured, *, held: bool | None, interval=None,
          tested: bool = True, note: str = "") -> dict:
    """One claim's record. `held`: whether the measured numbers satisfy the claim (None
    where the run cannot decide it); `tested=False` marks a run too small to test it, and
    its verdict is then "not tested" whatever `held` says. `measured` is a number or a short
    string; `interval` a 95% interval `(lo, hi)` or None."""
    if not tested:
        verdict, note = "not tested", QUICK + (f"; {note}" if note else "")
    elif held is None:
        verdict = "not tested"
    else:
        verdict = "held" if bool(held) else "not held"
    if interval is not None:
        interval = [_number(interval[0]), _number(interval[1])]
    return {"claim": text, "thesis": thesis, "measured": _number(measured),
            "interval": interval, "verdict": verdict, "note": note}


def _number(x):
    if isinstance(x, str) or x is None:
        return x
    x = float(x)
    return x if math.isfinite(x) else None


def _show(x) -> str:
    if isinstance(x, str):
        return x
    if x is None:
        return "n/a"
    return f"{x:.3g}"


def line(c: dict) -> str:
    """The `outcome:` line of one claim."""
    measured = _show(c["measured"])
    if c["interval"] is not None:
        measured += f" [95%: {_show(c['interval'][0])}, {_show(c['interval'][1])}]"
    note = f"; {c['note']}" if c["note"] else ""
    return (f"outcome: {c['claim']}: {c['verdict']} (thesis {c['thesis']}; measured "
            f"{measured}{note})")


def report(claims: list[dict]) -> list[dict]:
    """Print one `outcome:` line per claim; returns `claims` for the JSON."""
    for c in claims:
        if c["verdict"] not in VERDICTS:
            raise ValueError(f"verdict: expected one of {VERDICTS}, got {c['verdict']!r}")
        print(line(c))
    return claims


def mean_interval(values, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """The mean of `values` (NaN ignored) and its 95% percentile-bootstrap interval."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    boots = rng.choice(v, (n_boot, v.size)).mean(axis=1)
    return float(v.mean()), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))


def paired_interval(a, b, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """The mean of the paired differences `a - b` (pairs with a NaN dropped) and its 95%
    percentile-bootstrap interval."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    return mean_interval(a[ok] - b[ok], n_boot, seed)
