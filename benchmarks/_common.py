"""What every benchmark script shares: its command line, timing, the machine, JSON output.

Each script runs at full size with no arguments, and in well under a minute with `--quick`;
`--json PATH` writes every printed number with the parameters used, `--plot PATH` saves the
figure. Timings are medians of warm calls with `block_until_ready`; compile time is
measured separately. Scripts measure and report; they never assert the thesis's outcome.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="small sizes, well under a minute")
    p.add_argument("--json", metavar="PATH", help="write every number printed here as JSON")
    p.add_argument("--plot", metavar="PATH", help="save the figure (PNG)")
    p.add_argument("--seed", type=int, default=0)
    return p


def machine() -> dict:
    devices = jax.devices()
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in devices],
        "device_kind": devices[0].device_kind if devices else None,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def block(x):
    return jax.block_until_ready(x)


def time_call(fn, *args, repeats: int = 9, inner: int = 1) -> dict:
    """Compile time of the first call, then the median of `repeats` warm timings (each the
    mean of `inner` calls), in seconds."""
    t0 = time.perf_counter()
    block(fn(*args))
    compile_s = time.perf_counter() - t0
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            out = fn(*args)
        block(out)
        samples.append((time.perf_counter() - t0) / inner)
    return {"first_call_s": compile_s, "median_s": statistics.median(samples),
            "min_s": min(samples), "repeats": repeats, "inner": inner}


def write_json(path: str | None, payload: dict) -> None:
    if not path:
        return
    from jaxshape.io.internal import atomic_write

    payload = dict(payload)
    payload.setdefault("machine", machine())
    with atomic_write(path, "w") as f:
        json.dump(payload, f, indent=2, default=float)
    print(f"wrote {path}")


def table(rows: list[list], header: list[str]) -> str:
    cells = [header] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]

    def line(r):
        return "  ".join(c.ljust(w) for c, w in zip(r, widths))

    rule = line(["-" * w for w in widths])
    return "\n".join([line(cells[0]), rule] + [line(r) for r in cells[1:]])
