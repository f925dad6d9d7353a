"""Block statistics: aggregate per-pixel differences over pixel blocks and test whether each
block's mean difference is zero, with a family-wise error correction across blocks.

One machine serves two uses.  Welch's t-test between two renders (harness.compare) passes the
per-pixel difference of the two means with two variance terms, each estimated from that side's
own samples.  The grader passes (submission − reference) with a variance calibrated at the
submission's spp, the reference's own variance and the 8-bit quantization variance.

Why this is the right block statistic: pixels are independent (each draws its own random
numbers), so the block mean of the difference, D̄ = (1/P) Σ_p d_p, has variance
(1/P²) Σ_p Σ_k v_kp, where v_kp is term k's variance of pixel p's mean (s²/n for a sample
mean).  Pooling all samples of a block as if they were one i.i.d. sample would add the spread
of the pixel expectations across the block to that variance and blunt the test.  The variance
estimate is a sum of independent scaled χ² terms, so its degrees of freedom are
Welch–Satterthwaite's ν = (Σ c_i)² / Σ c_i²/ν_i over every pixel and term (a term with a known
variance has ν_i = ∞).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special
from scipy import stats as sps

POWER = 0.9  # every detectable bias the harness states is found with this probability
# the bias a verdict should see with POWER: the grader's default for "cannot tell", and
# where the report marks a ✓ as weak
RESOLUTION = 0.05


@dataclass(frozen=True)
class VarianceTerm:
    """One independent source of noise in the per-pixel difference: var is the variance it
    adds to each pixel's difference (same shape as the difference), dof the degrees of freedom
    of that estimate (n − 1 for a sample variance of n samples; np.inf when known)."""

    var: np.ndarray
    dof: np.ndarray | float


def block_grid(shape: tuple[int, int], block: int) -> tuple[int, int]:
    """Number of blocks down and across; edge blocks may be partial."""
    h, w = shape
    return -(-h // block), -(-w // block)


def block_sum(x: np.ndarray, block: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Sum of x (H,W,...) over the pixels of each block where mask (H,W) is true → (Hb,Wb,...)."""
    x = np.asarray(x, dtype=np.float64)
    if mask is not None:
        x = np.where(mask.reshape(mask.shape + (1,) * (x.ndim - 2)), x, 0.0)
    h, w = x.shape[:2]
    hb, wb = block_grid((h, w), block)
    if (hb * block, wb * block) != (h, w):
        x = np.pad(x, [(0, hb * block - h), (0, wb * block - w)] + [(0, 0)] * (x.ndim - 2))
    return x.reshape(hb, block, wb, block, *x.shape[2:]).sum(axis=(1, 3))


def block_count(shape: tuple[int, int], block: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Pixels in each block (that the mask keeps) → int (Hb,Wb)."""
    ones = np.ones(shape) if mask is None else mask.astype(np.float64)
    return np.rint(block_sum(ones, block)).astype(np.int64)


def block_mean(x: np.ndarray, block: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Mean of x over each block's (kept) pixels; 0 for a block with none."""
    s = block_sum(x, block, mask)
    n = block_count(np.shape(x)[:2], block, mask).reshape(s.shape[:2] + (1,) * (s.ndim - 2))
    return s / np.maximum(n, 1)


def upsample(block_map: np.ndarray, block: int, shape: tuple[int, int]) -> np.ndarray:
    """A per-block map (Hb,Wb,...) repeated back onto pixels (H,W,...)."""
    up = np.repeat(np.repeat(block_map, block, axis=0), block, axis=1)
    return up[: shape[0], : shape[1]]


def t_pvalue(t: np.ndarray, dof: np.ndarray | float) -> np.ndarray:
    """Two-sided p-value of Student's t (normal where dof is infinite)."""
    return np.minimum(1.0, 2.0 * special.stdtr(dof, -np.abs(t)))


def skew_corrected_pvalue(t: np.ndarray, dof: np.ndarray | float,
                          gamma: np.ndarray) -> np.ndarray:
    """Two-sided p-value of a studentized mean difference t whose numerator has skewness
    gamma (the third cumulant over the variance to the 3/2, of the mean, not of a sample):
    Student's p-value with the tail t lies in inflated where skewness makes that tail
    heavier, never deflated.

    Why: t is studentized by the render's own variance, and a right-skewed estimator's
    block that has not drawn its rare bright paths has a low mean *and* a small variance, so
    the lower tail of t is heavier than Student's (Hall, "The Bootstrap and Edgeworth
    Expansion", 1992, §2.6: P(T ≤ x) = Φ(x) + γ(2x² + 1)φ(x)/6 + O(1/n)).  Its relative
    error r = γ(2z² + 1)φ(z) / (6Φ(−z)) grows as γz³/3, so at the |t| ≈ 3.5 that a
    family-wise α = 0.01 over a dozen blocks needs, a mean skewness of 0.1 (well inside
    Cochran's rule, which was made for 95% intervals) already multiplies the tail by five.
    The tail is taken as Student's × exp(r): the Edgeworth term to first order, larger
    than it beyond (exp(r) ≥ 1 + r, so on the safe side), and the shape the self-normalised
    moderate-deviation theorems give for large |t|.  Those hold up to |t| ≈ 1/γ, where
    −z²/2 + γz³/3 stops falling; r is held at its value at 0.9/γ beyond, so that p keeps
    falling as |t| grows (a far larger deficit is never less evidence).  Measured on the
    studentized mean of exponential and lognormal samples (skewness of the mean 0.1–0.24,
    estimated from each sample): Student's two-sided p ≤ 10⁻³ came 1.9–5.4× too often,
    93–99% of them too dark; this p 0.4–1.2× (the exponential cases: tests/test_compare.py).
    The other tail is left at Student's: deflating it would rest on a skewness that a
    sample without its rare paths underestimates."""
    t, dof, gamma = np.broadcast_arrays(np.asarray(t, np.float64),
                                        np.asarray(dof, np.float64),
                                        np.asarray(gamma, np.float64))
    z = np.abs(t)
    heavier = np.maximum(-np.sign(t) * gamma, 0.0)   # t < 0 and right skew: the heavy side
    student = special.stdtr(dof, -z)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        zc = np.minimum(z, 0.9 / heavier)            # where the moderate deviations end
        mills = np.exp(special.log_ndtr(-zc) + 0.5 * zc * zc + 0.5 * np.log(2 * np.pi))
        r = np.where((heavier > 0) & (student > 0),
                     heavier * (2 * zc * zc + 1) / (6 * mills), 0.0)
        tail = np.where(student > 0, student * np.exp(r), 0.0)
    return np.minimum(1.0, 2.0 * tail)


def detectable_scale(shift: np.ndarray, se: np.ndarray, alpha: float, n_tests: int,
                     power: float = POWER) -> float | None:
    """The smallest b for which a family of independent block tests, block k moved by
    b·shift[k] in units where its standard error is se[k], rejects with probability
    `power`; None when even b = 1 does not.

    Holm's family rejects exactly when its first step does, when some block's |t| passes
    c = z(α / 2m) for its m tests; in normal theory block k does so with probability
    Φ(b·shift_k/se_k − c) + Φ(−b·shift_k/se_k − c).  (Student's tails and the skewness
    correction are left out: at the block sizes the harness uses, their degrees of
    freedom are in the thousands.)"""
    ok = (se > 0) & (shift != 0)
    if not ok.any():
        return None
    c = float(sps.norm.isf(alpha / (2 * max(n_tests, 1))))
    ratio = np.abs(shift[ok]) / se[ok]

    def shortfall(log_b: float) -> float:
        z = np.exp(log_b) * ratio
        return 1.0 - float(np.prod(sps.norm.cdf(c - z) - sps.norm.cdf(-c - z))) - power

    if shortfall(0.0) < 0:
        return None
    return float(np.exp(optimize.brentq(shortfall, np.log(1e-9), 0.0)))


def adjust_pvalues(p: np.ndarray, method: str = "holm") -> np.ndarray:
    """Family-wise adjusted p-values (reject where adjusted ≤ α).  Holm's step-down holds under
    any dependence; Šidák's single step is exact for independent tests (blocks are)."""
    p = np.asarray(p, dtype=np.float64)
    m = p.size
    if m == 0:
        return p.copy()
    if method == "sidak":
        return -np.expm1(m * np.log1p(-np.minimum(p, 1.0)))
    if method != "holm":
        raise ValueError(f"unknown correction {method!r} (use 'holm' or 'sidak')")
    flat = p.ravel()
    order = np.argsort(flat, kind="stable")
    steps = np.minimum(1.0, (m - np.arange(m)) * flat[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(steps)
    return adjusted.reshape(p.shape)


@dataclass
class BlockTest:
    """Per-block test of "mean difference = 0".  Block arrays are (Hb,Wb) or (Hb,Wb,C), one
    test per block and channel; all tested ones form the family that the correction covers.

    diff_sum, var_sum, ref_sum: block sums of the pixel difference, of its variance and of the
    reference; npix: kept pixels per block (Hb,Wb); estimate = diff_sum/npix; se its standard
    error (including the precision floor); dof: Satterthwaite degrees of freedom."""

    shape: tuple[int, int]
    block: int
    alpha: float
    correction: str
    npix: np.ndarray
    diff_sum: np.ndarray
    var_sum: np.ndarray
    ref_sum: np.ndarray
    estimate: np.ndarray
    se: np.ndarray
    dof: np.ndarray
    p: np.ndarray
    p_adj: np.ndarray
    tested: np.ndarray
    mask: np.ndarray | None = None  # (H,W) the pixels the blocks kept

    @property
    def n_tests(self) -> int:
        return int(self.tested.sum())

    @property
    def rejected(self) -> np.ndarray:
        """Blocks (and channels) whose adjusted p-value is ≤ α."""
        return self.tested & (self.p_adj <= self.alpha)

    @property
    def rejected_blocks(self) -> np.ndarray:
        """(Hb,Wb): blocks where any channel rejects."""
        r = self.rejected
        return r if r.ndim == 2 else r.any(axis=-1)

    @property
    def reject(self) -> bool:
        """The family-wise verdict: some block differs, at family-wise error rate α."""
        return bool(self.rejected.any())

    @property
    def p_family(self) -> float:
        """The smallest adjusted p-value: the family's p-value for "no block differs"."""
        return float(self.p_adj[self.tested].min()) if self.n_tests else 1.0

    @property
    def fraction_rejected(self) -> float:
        return float(self.rejected.sum() / self.n_tests) if self.n_tests else 0.0

    @property
    def relative(self) -> np.ndarray:
        """Relative bias per block: mean difference / mean reference (0 where the reference
        is 0)."""
        ref = self.ref_sum
        return np.divide(self.diff_sum, ref, out=np.zeros_like(self.diff_sum), where=ref != 0)

    def skew_corrected(self, gamma: np.ndarray) -> BlockTest:
        """This test with each block's p-value corrected for the skewness gamma (Hb,Wb) of
        its mean difference (`skew_corrected_pvalue`), the family adjusted again."""
        g = np.asarray(gamma, np.float64).reshape(self.npix.shape + (1,) * (self.p.ndim - 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(self.se > 0, self.estimate / self.se,
                         np.where(self.estimate == 0, 0.0, np.copysign(np.inf, self.estimate)))
        p = np.where(self.tested, skew_corrected_pvalue(t, self.dof, g), 1.0)
        p_adj = np.ones_like(p)
        p_adj[self.tested] = adjust_pvalues(p[self.tested], self.correction)
        return dataclasses.replace(self, p=p, p_adj=p_adj)

    def p_map(self, adjusted: bool = True) -> np.ndarray:
        """The (adjusted) p-value of each pixel's block, (H,W) or (H,W,C); 1 where untested."""
        p = np.where(self.tested, self.p_adj if adjusted else self.p, 1.0)
        return upsample(p, self.block, self.shape)

    def region_bias(self, blocks: np.ndarray | None = None) -> tuple[float, float]:
        """Relative bias pooled over the given blocks (Hb,Wb) bool (default: all), summed over
        channels, with its standard error: (Σ diff / Σ ref, √Σ var / |Σ ref|)."""
        sel = self.npix > 0 if blocks is None else blocks & (self.npix > 0)
        ref = float(self.ref_sum[sel].sum())
        if ref == 0.0:
            return 0.0, float("inf")
        se = float(np.sqrt(self.var_sum[sel].sum())) / abs(ref)
        return float(self.diff_sum[sel].sum()) / ref, se

    def bbox(self, blocks: np.ndarray | None = None) -> tuple[int, int, int, int] | None:
        """Pixel bounding box (x0, y0, x1, y1), exclusive ends, of the given blocks (default:
        the rejected ones); None when there are none."""
        sel = self.rejected_blocks if blocks is None else blocks
        if not sel.any():
            return None
        ys, xs = np.nonzero(sel)
        b, (h, w) = self.block, self.shape
        return (int(xs.min()) * b, int(ys.min()) * b,
                min(w, (int(xs.max()) + 1) * b), min(h, (int(ys.max()) + 1) * b))


def block_test(diff: np.ndarray, terms: Sequence[VarianceTerm], *, ref: np.ndarray,
               block: int = 8, mask: np.ndarray | None = None, rtol: float = 1e-5,
               alpha: float = 0.01, correction: str = "holm") -> BlockTest:
    """Test, per block, that the mean of diff (H,W) or (H,W,C) is zero, given independent
    per-pixel variance terms; ref (same shape) is the reference the bias is relative to.

    rtol adds a known variance (rtol·|block mean|)² so that differences at the level of float32
    rounding (a constant emitter stored as 0.3 in one renderer and 0.30000001 in the other) do
    not count as bias; biases below rtol are not light transport.  Blocks where both sides are
    exactly constant and equal get p = 1, constant and different p = 0, never NaN.
    mask (H,W) keeps pixels (e.g. drops a watermark or pixels with fewer than 2 samples)."""
    diff = np.asarray(diff, dtype=np.float64)
    shape = diff.shape[:2]
    if mask is None:
        mask = np.ones(shape, dtype=bool)
    mask = mask & np.all(np.isfinite(diff).reshape(shape + (-1,)), axis=-1)
    npix = block_count(shape, block, mask)
    bshape = npix.shape + (1,) * (diff.ndim - 2)
    p_count = np.maximum(npix, 1).reshape(bshape).astype(np.float64)

    diff_sum = block_sum(diff, block, mask)
    ref_sum = block_sum(ref, block, mask)
    var_sum = np.zeros_like(diff_sum)
    var2_over_dof = np.zeros_like(diff_sum)
    for term in terms:
        var = np.broadcast_to(np.asarray(term.var, dtype=np.float64), diff.shape)
        dof = np.broadcast_to(np.asarray(term.dof, dtype=np.float64), diff.shape)
        var_sum += block_sum(var, block, mask)
        with np.errstate(divide="ignore", invalid="ignore"):
            var2 = np.where(np.isfinite(dof) & (var > 0), var * var / dof, 0.0)
        var2_over_dof += block_sum(var2, block, mask)      # Satterthwaite denominator

    estimate = diff_sum / p_count
    ref_mean = ref_sum / p_count
    floor_sd = rtol * np.maximum(np.abs(ref_mean), np.abs(ref_mean + estimate))
    # V = Σ var / P² + floor²; ν = V² / (Σ var²/ν / P⁴), both scaled by P² to keep sums.
    v_scaled = var_sum + (floor_sd * p_count) ** 2
    se = np.sqrt(v_scaled) / p_count
    with np.errstate(divide="ignore", invalid="ignore"):
        dof = np.where(var2_over_dof > 0, v_scaled**2 / var2_over_dof, np.inf)
        t = np.where(se > 0, estimate / se, np.where(estimate == 0, 0.0, np.inf))
    p = t_pvalue(t, dof)

    tested = np.broadcast_to((npix > 0).reshape(bshape), p.shape).copy()
    p = np.where(tested, p, 1.0)
    p_adj = np.ones_like(p)
    p_adj[tested] = adjust_pvalues(p[tested], correction)
    return BlockTest(shape, block, alpha, correction, npix, diff_sum, var_sum, ref_sum,
                     estimate, se, dof, p, p_adj, tested, mask)
