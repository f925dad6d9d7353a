"""Hypothesis profiles: "ci" (the default) and "thorough" (HYPOTHESIS_PROFILE=thorough).

"ci" is derandomized (the seed comes from each test's name), keeps no example database,
has no deadline (the first example pays numba's compile time) and bounds the example
count so the property suite stays well inside its CI budget.  Derandomized is not
frozen: hypothesis also mixes numeric literals it finds in the project's loaded modules
into its draws, so an edit elsewhere, or collecting other test files, can change which
examples a run sees.  Tests that must find something (the planted bugs) therefore get
budgets several times the number of examples they were measured to need.
"thorough" draws fresh random examples, remembers failures in .hypothesis/, and runs
fifty times as many; use it locally before changing an intersection kernel.

Tests that are costlier per example scale their count with `examples(fraction)`, so both
profiles keep the same proportions.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

PROFILE_ENV = "HYPOTHESIS_PROFILE"
_SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]

settings.register_profile("ci", max_examples=100, derandomize=True, database=None,
                          deadline=None, print_blob=True, suppress_health_check=_SLOW_OK)
settings.register_profile("thorough", max_examples=5000, deadline=None, print_blob=True,
                          suppress_health_check=_SLOW_OK)
settings.load_profile(os.environ.get(PROFILE_ENV, "ci"))


def examples(fraction: float = 1.0) -> int:
    """`fraction` of the active profile's example count (at least 10)."""
    return max(10, int(settings.default.max_examples * fraction))
