"""Counter-based random numbers keyed by (seed, pixel, sample, dimension).

Every random number the renderer draws is a pure function of those four integers, so an
image does not depend on how pixels are spread over threads: the same seed gives the same
image bit for bit on 1 or on 16 threads, and any one pixel can be re-rendered alone.

The generator chains the four keys through the splitmix64 finalizer (Steele, Lea, Flood,
"Fast splittable pseudorandom number generators", OOPSLA 2014), a full-avalanche 64-bit
mixer: each key is added to the running state with a distinct odd multiplier and mixed
again, so flipping any bit of any key changes every output bit with probability ~1/2.
The top 53 bits become a double in [0, 1).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_K_SEED = np.uint64(0x9E3779B97F4A7C15)  # golden ratio; odd constants keep keys apart
_K_PIXEL = np.uint64(0xD1B54A32D192ED03)
_K_SAMPLE = np.uint64(0xAEF17502108EF2D9)
_K_DIM = np.uint64(0xDB4F0B9175AE2165)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def _mix(x):
    """splitmix64's output function: a bijection on 64 bits with full avalanche."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


@njit(cache=True)
def hash4(seed, pixel, sample, dim):
    """64-bit hash of four integer keys (any int64 values, negative ones included)."""
    h = _mix(uint64(seed) * _K_SEED + _K_PIXEL)
    h = _mix(h + uint64(pixel) * _K_PIXEL)
    h = _mix(h + uint64(sample) * _K_SAMPLE)
    return _mix(h + uint64(dim) * _K_DIM)


@njit(cache=True)
def rand01(seed, pixel, sample, dim):
    """Uniform double in [0, 1) for the keys; a multiple of 2^-53."""
    return float(hash4(seed, pixel, sample, dim) >> _S11) * _INV_2_53
