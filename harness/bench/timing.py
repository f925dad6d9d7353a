"""The one timer of the benchmarks whose figures are ratios of two sides.

This project's VM drifts by 25% or more within minutes, so two sides timed one after the
other can move a ratio by more than the difference it measures.  Every comparing benchmark
(`bench render`, `bench bvh`, the report's convergence-against-time series) therefore
times its sides here, taking turns: round k calls each side once, in order, so a change
in the machine's speed lands on both sides of the ratio alike.  Each call is timed in
wall seconds and in this process's CPU seconds (all threads); the latter barely moves
when other processes share the cores.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Mapping
from typing import TypeVar

K = TypeVar("K", bound=Hashable)


def take_turns(fns: Mapping[K, Callable[[int], object]], rounds: int
               ) -> dict[K, list[tuple[float, float]]]:
    """Call every function once per round, in the mapping's order, for `rounds` rounds,
    passing the round's index; per function, the (wall, CPU) seconds of each call in
    round order."""
    times: dict[K, list[tuple[float, float]]] = {k: [] for k in fns}
    for k in range(rounds):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn(k)
            times[name].append((time.perf_counter() - t0, time.process_time() - c0))
    return times


def least(times: list[tuple[float, float]]) -> tuple[float, float]:
    """The least wall and the least CPU seconds of a function's calls (each its own
    minimum: on a shared machine the two need not come from the same call)."""
    return min(w for w, _ in times), min(c for _, c in times)


def best_times(fns: Mapping[K, Callable[[], object]], repeat: int
               ) -> dict[K, tuple[float, float]]:
    """Best wall and best CPU seconds of each function over `repeat` rounds taken in
    turn, after one warm-up round (numba loading or compiling, Dr.Jit tracing)."""
    times = take_turns({k: lambda _k, fn=fn: fn() for k, fn in fns.items()}, 1 + repeat)
    return {k: least(t[1:]) for k, t in times.items()}
