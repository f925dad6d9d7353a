"""JSON out of the harness: one conversion for every file it writes.

JSON has no NaN or infinity (Python's `json` writes `NaN` and `Infinity`, which strict
readers reject, and a stand-in string such as "inf" would read back as text).  A value that
is not finite is written as null, which every consumer reads as "not measured"; numpy
scalars become numbers, tuples lists, paths their text.  `stable_json` is the text two runs
must agree on when only how, where and when they ran differs.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath

import numpy as np

# Fields of report.json / grades.json that record how, where and when a run happened (wall
# clock, cache state, host), not what it found; everything else is the same byte for byte
# whichever executor ran the renders.
VOLATILE_KEYS = frozenset({
    "generated", "command", "environment", "bench", "estimate", "estimate_seconds",
    "seconds", "load_seconds", "mrays_per_s", "time_ratio", "efficiency_ratio",
    "cache", "output_cache", "ours_cache", "phases", "elapsed_before", "one_off", "monotone"})


def plain(value):
    """value with every non-finite float as None, numpy scalars and arrays as Python
    numbers and lists, tuples as lists, paths as strings, dict keys as strings."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, PurePath):
        return str(value)
    return value


def dumps(value, *, indent: int | None = 1, sort_keys: bool = False) -> str:
    """`plain(value)` as JSON text; raises on anything JSON cannot hold."""
    return json.dumps(plain(value), indent=indent, sort_keys=sort_keys, allow_nan=False)


def stable_json(obj, volatile: frozenset[str] = VOLATILE_KEYS) -> str:
    """obj (a parsed report.json or grades.json) as canonical JSON without `volatile` keys:
    the text two runs on different executors must agree on exactly."""
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in volatile}
        if isinstance(v, list):
            return [strip(x) for x in v]
        return v

    return json.dumps(strip(obj), indent=1, sort_keys=True, allow_nan=True)
