"""Small helpers shared by the test modules."""

import math


def all_finite(obj) -> bool:
    """Whether every float in a nested JSON-like structure (dicts, lists) is finite."""
    if isinstance(obj, dict):
        return all(all_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return all(all_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True
