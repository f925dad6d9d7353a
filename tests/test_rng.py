"""The counter-based generator: deterministic, uniform, independent across its keys.

Each statistical check is a test at false-alarm rate ALPHA = 1e-4 (the generator is
deterministic, so a pass is a fixed fact, but the threshold is what a fresh seed would
see), and each gate has a companion that feeds it a known defect and expects rejection.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit, prange
from scipy import stats

from renderer.rng import hash4, rand01

ALPHA = 1e-4
N = 400_000


@njit(cache=True, parallel=True)
def draw(seed, pixels, sample, dim):
    out = np.empty(pixels.shape[0])
    for i in prange(pixels.shape[0]):
        out[i] = rand01(seed, pixels[i], sample, dim)
    return out


@njit(cache=True)
def draw_keys(keys):
    out = np.empty(keys.shape[0])
    for i in range(keys.shape[0]):
        out[i] = rand01(keys[i, 0], keys[i, 1], keys[i, 2], keys[i, 3])
    return out


def chi2_uniform_p(u: np.ndarray, bins: int = 1000) -> float:
    counts, _ = np.histogram(u, bins=bins, range=(0.0, 1.0))
    return float(stats.chisquare(counts).pvalue)


def chi2_pairs_p(u: np.ndarray, v: np.ndarray, bins: int = 32) -> float:
    """Chi-square of the 2D histogram against the uniform square: independence and
    uniformity of (u, v) together."""
    counts, _, _ = np.histogram2d(u, v, bins=bins, range=((0, 1), (0, 1)))
    return float(stats.chisquare(counts.ravel()).pvalue)


def test_deterministic_and_thread_independent():
    pixels = np.arange(N, dtype=np.int64)
    a = draw(7, pixels, 3, 2)
    numba.set_num_threads(1)
    try:
        b = draw(7, pixels, 3, 2)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert np.array_equal(a, b)
    assert rand01(7, 11, 3, 2) == a[11]
    assert rand01(-1, -5, 0, 0) == rand01(-1, -5, 0, 0)  # negative keys are fine
    assert hash4(1, 2, 3, 4) != hash4(1, 2, 4, 3)  # key order matters


def test_range():
    u = draw(0, np.arange(N, dtype=np.int64), 0, 0)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert np.all(u * 2.0**53 == np.floor(u * 2.0**53))  # multiples of 2^-53


@pytest.mark.parametrize("vary", ["seed", "pixel", "sample", "dim"])
def test_uniform_along_each_key(vary):
    """Walk one key through 0..N−1 with the others fixed: chi-square (1000 bins) and
    Kolmogorov–Smirnov against U(0,1), each at ALPHA."""
    keys = np.zeros((N, 4), np.int64)
    keys[:, ["seed", "pixel", "sample", "dim"].index(vary)] = np.arange(N)
    keys[:, 0] += 12345 if vary != "seed" else 0
    u = draw_keys(keys)
    assert chi2_uniform_p(u) > ALPHA
    assert stats.kstest(u, "uniform").pvalue > ALPHA


@pytest.mark.parametrize("pair", [("dim", 0, 1), ("dim", 0, 2), ("sample", 0, 1),
                                  ("pixel", 0, 1), ("seed", 0, 1)])
def test_independent_across_neighbouring_keys(pair):
    """(u, v) drawn at keys that differ by one in one place are jointly uniform on the
    square (32×32 chi-square at ALPHA) and uncorrelated (Pearson, two-sided, at ALPHA)."""
    which, a, b = pair
    col = ["seed", "pixel", "sample", "dim"].index(which)
    keys = np.zeros((N, 4), np.int64)
    keys[:, 1] = np.arange(N) if which != "pixel" else 2 * np.arange(N)
    if which == "pixel":
        keys[:, 3] = 1
    ka, kb = keys.copy(), keys.copy()
    ka[:, col] += a
    kb[:, col] += b
    u, v = draw_keys(ka), draw_keys(kb)
    assert chi2_pairs_p(u, v) > ALPHA
    assert stats.pearsonr(u, v).pvalue > ALPHA


def test_gates_reject_known_defects():
    """Companions: the same gates catch a 2% density tilt, a lattice generator with
    correlated dimensions, and a generator whose dimension 1 repeats dimension 0 shifted."""
    u = draw(3, np.arange(N, dtype=np.int64), 0, 0)
    tilted = u ** 1.02
    assert chi2_uniform_p(tilted) < ALPHA
    assert stats.kstest(tilted, "uniform").pvalue < ALPHA
    shifted = (u + 0.01 * draw(4, np.arange(N, dtype=np.int64), 0, 0)) % 1.0
    assert chi2_pairs_p(u, shifted) < ALPHA
    i = np.arange(N)
    lattice_u, lattice_v = (i * 0.618034) % 1.0, (i * 0.618034 * 2) % 1.0
    assert chi2_pairs_p(lattice_u, lattice_v) < ALPHA
    assert stats.pearsonr(u, 0.9 * u + 0.1 * shifted).pvalue < ALPHA
