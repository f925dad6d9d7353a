"""The per-pixel sums over K replicates that `harness.grade.calibrate.null_model` is made of,
fused into two numba passes.

A null model is rebuilt for every widening of every hypothesis a biased submission is
fitted against (about 40 per grade), and in numpy each build made some forty passes over
K full images with a temporary per step: 0.75 s at K = 16 and 480×360, two thirds of a
biased grade's 45 s (0.25 s and 24 s now, docs/measurements.md).  Here each pixel's K
values are read, widened, encoded and summed in one loop, twice (the slope s between the
passes is pooled over blocks, so it needs every pixel's first-pass sums).  The arithmetic
is numpy's, in numpy's order (sums run over k one replicate after another, as numpy
reduces a leading axis), so the results are those of the array expressions they replace,
bit for bit (tests/test_grade.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.imageio import THRESHOLDS

_UPPER = THRESHOLDS[1:256].copy()        # code c ≥ 1 iff L ≥ THRESHOLDS[c] = _UPPER[c − 1]
# The code's first guess, looked up by a float64's top 20 bits (sign, exponent and the
# mantissa's first 8 bits, as an int64 shifted right by 44): each such bin spans 0.4% of
# its value, less than the 0.86% or more between thresholds, so it holds at most one, and
# the code is the guess or the guess + 1.  _GUESS[b] is the code of bin b's lower edge.
_SHIFT = 44
_FIRST = int(np.float64(_UPPER[0]).view(np.int64) >> _SHIFT)
_LAST = int(np.float64(_UPPER[-1]).view(np.int64) >> _SHIFT)
_EDGES = (np.arange(_FIRST, _LAST + 1, dtype=np.int64) << _SHIFT).view(np.float64)
_GUESS = np.searchsorted(_UPPER, _EDGES, side="right").astype(np.int64)
_LUT = (_UPPER, _GUESS, _FIRST)
assert (np.searchsorted(_UPPER, np.nextafter(_EDGES[1:], 0), side="right")
        - _GUESS[:-1] <= 1).all()


@njit(cache=True)
def _code(x: float, lut: tuple, fbuf: np.ndarray, ibuf: np.ndarray) -> int:
    """The number of thresholds ≤ x, np.searchsorted(upper, x, side="right"), for x not NaN,
    from `_GUESS` without a search (a binary search's unpredictable branches cost five
    times more).  lut: (upper, guess, first); fbuf, ibuf: one float64 and its int64 view,
    for the bit cast."""
    upper, guess, first = lut
    if x >= upper[254]:
        return 255
    if x < upper[0]:
        return 0
    fbuf[0] = x
    code = guess[(ibuf[0] >> _SHIFT) - first]
    return code + (upper[code] <= x)


@njit(cache=True)
def _value(reps, widen, xbar, k, i, j, c, widened):
    x = np.float64(reps[k, i, j, c])
    if widened:
        x = xbar + widen[i, j, c] * (x - xbar)
    return x


@njit(cache=True)
def _encoded(x, png, widened, lut, fbuf, ibuf, code_value):
    """(g, code) of radiance x: its code's value (a widened draw below 0 keeps its own
    value), or for an EXR its float32 rounding and code 0."""
    if not png:
        return np.float64(np.float32(x)), 0
    code = 0 if np.isnan(x) else _code(x, lut, fbuf, ibuf)   # NaN: as np.nan_to_num, 0
    g = code_value[code]
    if widened and x < 0:
        g = x
    return g, code


@njit(cache=True, parallel=True)
def first_pass(reps, widen, widened, png, lut, code_value, code_width2):
    """Per pixel and channel (H,W,3): the mean of the (widened) replicates, the mean of
    those that do not clip times their value (m), the share that clip, the mean squared
    code width, their sample variance, and whether all of them clip."""
    n, h, w = reps.shape[0], reps.shape[1], reps.shape[2]
    mean = np.zeros((h, w, 3))
    m = np.zeros((h, w, 3))
    clip_prob = np.zeros((h, w, 3))
    quant = np.zeros((h, w, 3))
    var = np.zeros((h, w, 3))
    always = np.zeros((h, w, 3), dtype=np.bool_)
    for i in prange(h):
        fbuf = np.zeros(1)
        ibuf = fbuf.view(np.int64)
        for j in range(w):
            for c in range(3):
                xbar = 0.0
                if widened:
                    for k in range(n):
                        xbar += np.float64(reps[k, i, j, c])
                    xbar /= n
                s = 0.0
                for k in range(n):
                    s += _value(reps, widen, xbar, k, i, j, c, widened)
                mu = s / n
                sm, sq, unclipped, ss = 0.0, 0.0, 0, 0.0
                for k in range(n):
                    x = _value(reps, widen, xbar, k, i, j, c, widened)
                    _, code = _encoded(x, png, widened, lut, fbuf, ibuf, code_value)
                    if code < 255:
                        unclipped += 1
                        sm += x
                    sq += code_width2[code]
                    d = x - mu
                    ss += d * d
                mean[i, j, c] = mu
                m[i, j, c] = sm / n
                clip_prob[i, j, c] = 1.0 - unclipped / n
                quant[i, j, c] = sq / n
                var[i, j, c] = ss / (n - 1)
                always[i, j, c] = unclipped == 0
    return mean, m, clip_prob, quant, var, always


@njit(cache=True, parallel=True)
def second_pass(reps, widen, widened, png, lut, code_value, slope, weights):
    """Per pixel and channel R, G, B, Y (H,W,4), with Y = Σ w_c·(channel c): the mean of g,
    its sample variance, its third k-statistic, and Var[g − s·x] / K (the calibration's
    error after the slope's correction)."""
    n, h, w = reps.shape[0], reps.shape[1], reps.shape[2]
    gm = np.zeros((h, w, 4))
    var = np.zeros((h, w, 4))
    third = np.zeros((h, w, 4))
    var_cal = np.zeros((h, w, 4))
    for i in prange(h):
        g = np.empty((4, n))
        r = np.empty((4, n))
        xbar = np.zeros(3)
        fbuf = np.zeros(1)
        ibuf = fbuf.view(np.int64)
        for j in range(w):
            for c in range(3):
                xbar[c] = 0.0
                if widened:
                    for k in range(n):
                        xbar[c] += np.float64(reps[k, i, j, c])
                    xbar[c] /= n
            for k in range(n):
                gy, xsy = 0.0, 0.0
                for c in range(3):
                    x = _value(reps, widen, xbar[c], k, i, j, c, widened)
                    gc, _ = _encoded(x, png, widened, lut, fbuf, ibuf, code_value)
                    xs = x * slope[i, j, c]
                    g[c, k], r[c, k] = gc, gc - xs
                    gy += weights[c] * gc
                    xsy += weights[c] * slope[i, j, c] * x
                g[3, k], r[3, k] = gy, gy - xsy
            for c in range(4):
                s = 0.0
                for k in range(n):
                    s += g[c, k]
                mu = s / n
                s2, s3 = 0.0, 0.0
                for k in range(n):
                    d = g[c, k] - mu
                    s2 += d * d
                    s3 += d * d * d
                s = 0.0
                for k in range(n):
                    s += r[c, k]
                rm = s / n
                sr = 0.0
                for k in range(n):
                    d = r[c, k] - rm
                    sr += d * d
                gm[i, j, c] = mu
                var[i, j, c] = s2 / (n - 1)
                third[i, j, c] = s3 * (n / ((n - 1) * (n - 2)))
                var_cal[i, j, c] = sr / (n - 1) / n
    return gm, var, third, var_cal


def replicate_sums(reps: np.ndarray, widen: np.ndarray | None, png: bool,
                   code_value: np.ndarray, code_width2: np.ndarray) -> tuple:
    """first_pass's outputs for replicates reps (K,H,W,3), widened by widen (H,W,3) or not."""
    return first_pass(reps, _widen(widen, reps), widen is not None, png, _LUT,
                      code_value, code_width2)


def replicate_stats(reps: np.ndarray, widen: np.ndarray | None, png: bool,
                    code_value: np.ndarray, slope: np.ndarray, weights: np.ndarray) -> tuple:
    """second_pass's outputs for the same replicates, given the pooled slope (H,W,3)."""
    return second_pass(reps, _widen(widen, reps), widen is not None, png, _LUT, code_value,
                       np.ascontiguousarray(slope, np.float64),
                       np.ascontiguousarray(weights, np.float64))


def _widen(widen: np.ndarray | None, reps: np.ndarray) -> np.ndarray:
    """The widening per pixel as the kernels take it: a writable C array (a read-only one,
    as np.broadcast_to gives, is another numba type: each kernel compiled twice, some
    20 CPU s more on a cold start)."""
    if widen is None:
        return np.ones((1, 1, 3))
    return np.array(np.broadcast_to(widen, reps.shape[1:]), np.float64, order="C")
