"""The family of tests one submission is judged by: per pixel block and per region.

Per block of pixels, and pooled over regions (whole image, lit and shadowed halves, each
colour channel), the mean of g(submission) − E[g] is tested against the calibrated variance
(harness.stats.block_test); all those tests form one family, Holm-corrected at family-wise
α.  Path-tracing noise is right-skewed (fireflies), so each p-value is the larger of
Student's and a Pearson type III one with the noise's measured skewness.  A block that a
correct render's rare dips below the clip could decide is left to the pooled tests
(`clip_dominated`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special
from scipy import stats as sps

from harness.compare import LUMINANCE_WEIGHTS
from harness.grade.calibrate import NullModel, clipped_variance_bound
from harness.stats import (
    BlockTest,
    VarianceTerm,
    adjust_pvalues,
    block_count,
    block_mean,
    block_sum,
    block_test,
    upsample,
)
from renderer.imageio import THRESHOLDS

Y = 3  # index of luminance in the (R, G, B, Y) channel axis


def _channel(terms: Sequence[VarianceTerm], idx) -> list[VarianceTerm]:
    return [VarianceTerm(t.var[..., idx], t.dof[..., idx] if np.ndim(t.dof) else t.dof)
            for t in terms]


@dataclass
class Pooled:
    """One pooled test over a region, with its relative bias on two bases, each ≥ −100%
    for a non-negative image:

    estimate ± se, Σ (g − E[g]) / Σ E[g] over the region: the bias of the clipped
    (censored) image, each clipped pixel counted at the clip level, as a PNG shows it;
    radiance ± radiance_se, the same over the region's blocks in which no replicate clips
    (radiance_pixels of them): the radiance bias, where a correct render never clips and
    g is the radiance itself; NaN where every block of the region clips;
    scale ± scale_se, Σ (g − E[g]) / Σ m with m = dE[g]/dλ: a uniform scale of the
    region's radiance estimated to first order, clipped pixels included (what the power
    figure is stated in; not a bias to print: far from 1 it leaves the linear range, and
    an all-black image reads below −100%);
    light, Σ E[X] uncensored, and censored_share, 1 − Σ m / light, the share of the light
    that lies in clipped pixels.  p and p_adj: the test's raw and Holm-adjusted p-values."""

    name: str
    label: str
    estimate: float
    se: float
    p: float
    p_adj: float = 1.0
    pixels: int = 0
    radiance: float = math.nan
    radiance_se: float = math.inf
    radiance_pixels: int = 0
    scale: float = math.nan
    scale_se: float = math.inf
    light: float = 0.0
    censored_share: float = 0.0

    @property
    def fitted_scale(self) -> float:
        """The uniform radiance scale − 1 a global-scale fit starts from: the radiance bias
        where some block never clips (exact there for a uniform scale), else Σ d / Σ m."""
        return self.radiance if math.isfinite(self.radiance_se) else self.scale


@dataclass
class Family:
    """Block tests (luminance) and pooled region tests, Holm-corrected together."""

    blocks: BlockTest
    block_p_adj: np.ndarray
    pooled: list[Pooled]
    alpha: float
    radiance_blocks: BlockTest      # the luminance blocks on their unclipped blocks only
    block_sensitivity: np.ndarray   # Σ m per block: what a radiance scale moves there
    clipped_blocks: int             # blocks left out: a dip below the clip could decide them
    # Every block, those left out too: what known mistakes are ranked on
    # (harness.grade.mistakes.deviance: a likelihood, not a test), so that a candidate whose
    # every block clips is still compared on the blocks the others are.
    all_blocks: BlockTest

    @property
    def n_tests(self) -> int:
        return self.blocks.n_tests + len(self.pooled)

    @property
    def rejected_blocks(self) -> np.ndarray:
        return self.blocks.tested & (self.block_p_adj <= self.alpha)

    @property
    def p_family(self) -> float:
        ps = [p.p_adj for p in self.pooled]
        if self.blocks.n_tests:
            ps.append(float(self.block_p_adj[self.blocks.tested].min()))
        return float(min(ps)) if ps else 1.0

    @property
    def reject(self) -> bool:
        return self.p_family <= self.alpha

    def pooled_by_name(self, name: str) -> Pooled | None:
        return next((p for p in self.pooled if p.name == name), None)

    def differs(self) -> Pooled | None:
        """The rejected blocks pooled, their bias on both bases (see Pooled); None when no
        block rejects."""
        rej = self.rejected_blocks
        if not rej.any():
            return None
        est, se = self.blocks.region_bias(rej)
        out = Pooled("differs", "the blocks that differ", est, se, self.p_family,
                     self.p_family, pixels=int(self.blocks.npix[rej].sum()))
        rad = self.radiance_blocks
        out.radiance_pixels = int(rad.npix[rej].sum())
        if out.radiance_pixels:
            out.radiance, out.radiance_se = rad.region_bias(rej)
        return out


def skewed_pvalue(z: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Two-sided p-value of a standardized statistic z whose distribution has skewness gamma,
    from the Pearson type III (a shifted, scaled Gamma) with that mean, variance and
    skewness; normal where |gamma| is negligible."""
    z, gamma = np.broadcast_arrays(np.asarray(z, float), np.asarray(gamma, float))
    sign = np.where(gamma < 0, -1.0, 1.0)
    zz, g = z * sign, np.abs(gamma)                 # mirror: always a right-skewed case
    small = g < 1e-3
    k = 4.0 / np.where(small, 1.0, g) ** 2
    x = np.maximum(k + zz * np.sqrt(k), 0.0)
    upper = np.where(small, sps.norm.sf(zz), special.gammaincc(k, x))
    lower = np.where(small, sps.norm.cdf(zz), special.gammainc(k, x))
    return np.minimum(1.0, 2.0 * np.minimum(upper, lower))


def _skew_adjusted(bt: BlockTest, third_sum: np.ndarray) -> np.ndarray:
    """Block p-values that respect the noise's skewness: the larger of Student's t p-value
    and the Pearson III one.  A block mean of right-skewed pixel noise (fireflies) exceeds
    +3σ more often than a normal one.  Measured on synthetic Gamma-distributed pixels (200
    correct images each, α = 1%): at 4 spp of a relative variance 4–10 the false-alarm rate
    drops from 2–2.5% to 0%; at 1 spp of relative variance 10 from 13.5% to 2.5%."""
    with np.errstate(divide="ignore", invalid="ignore"):
        total_sd = bt.se * np.maximum(bt.npix, 1)             # √Σ v, with the rtol floor
        z = np.where(bt.se > 0, bt.estimate / bt.se, 0.0)
        gamma = np.where(total_sd > 0, third_sum / total_sd**3, 0.0)
    return np.where(bt.se > 0, np.maximum(bt.p, skewed_pvalue(z, gamma)), bt.p)


def clip_dominated(null: NullModel, block: int, mask: np.ndarray) -> np.ndarray:
    """(H,W): the pixels of blocks that a dip below the clip could decide, where the most a
    clipped pixel's value can vary (`clipped_variance_bound` of the radiance, in each pixel
    and channel that every replicate clips; luminance: the channels fully correlated)
    sums, over the block, to more than the block's own noise (the submission's variance
    and the quantization floor).  A correct render dips now and then where K replicates
    all clipped: leaving each of the 16 replicates of CBspheres_lambertian at the course's
    view out in turn, each dipped below the clip in 19–38 pixel channels where the other
    15 all clipped, by 2–3 of their standard deviations, and in a block of such pixels one
    dip read as z = −6.2 against a correct candidate (the mistakes bench); on
    cornell_spheres at 48×36 two correct renders in 200 were called biased by one 4×4
    block at the light's edge.  A dip is a rare jump that no normal model of a block's
    mean describes, so such a block is not tested on its own; the pooled regions keep its
    pixels, so a bias that darkens clipped pixels (a light gone black) is still seen there.
    Chosen from the replicates alone (the model at our noise), never from the submission."""
    always = (null.clip_prob >= 1.0) & mask[..., None]
    dip = np.where(always, clipped_variance_bound(null.uncensored[..., :3], null.radiance_var,
                                                  THRESHOLDS[255]), 0.0)
    dip_y = (np.sqrt(dip) @ LUMINANCE_WEIGHTS) ** 2
    own = null.terms[0].var[..., Y] + null.terms[3].var[..., Y]
    worse = block_sum(dip_y, block, mask) > block_sum(own, block, mask)
    return upsample(worse, block, mask.shape) & mask


def unclipped_blocks(clip_prob: np.ndarray, block: int, mask: np.ndarray) -> np.ndarray:
    """(H,W): the pixels of blocks in which no replicate clipped any pixel in any channel.
    Chosen per block, not per pixel: a block of P pixels and K replicates without a single
    clip has a clip probability below about 1/(K·P) in every pixel, while a pixel whose
    K replicates merely happened not to clip is one whose replicates came out low, and
    selecting on that would bias E[g] there."""
    clips = (clip_prob > 0).any(axis=-1) & mask
    return mask & (upsample(block_sum(clips.astype(np.float64), block), block,
                            mask.shape) == 0)


def _pooled(name: str, label: str, diff: np.ndarray, terms: list[VarianceTerm],
            third: np.ndarray, expected: np.ndarray, m: np.ndarray, light: np.ndarray,
            mask: np.ndarray, unclipped: np.ndarray) -> Pooled | None:
    if not mask.any():
        return None
    big = max(mask.shape)
    bt = block_test(diff, terms, ref=expected, block=big, mask=mask)
    est, se = bt.region_bias()
    p = _skew_adjusted(bt, block_sum(third, big, mask))
    out = Pooled(name, label, float(est), float(se), float(p.ravel()[0]),
                 pixels=int(mask.sum()), light=float(light[mask].sum()))
    sens = float(m[mask].sum())
    if sens > 0:
        out.scale = float(bt.diff_sum.sum()) / sens
        out.scale_se = float(np.sqrt(bt.var_sum.sum())) / sens
    if out.light > 0:
        out.censored_share = 1.0 - sens / out.light
    keep = mask & unclipped
    if keep.any():
        rad = block_test(diff, terms, ref=expected, block=big, mask=keep)
        r, r_se = rad.region_bias()
        out.radiance, out.radiance_se, out.radiance_pixels = float(r), float(r_se), int(
            keep.sum())
    return out


def run_family(diff: np.ndarray, null: NullModel, terms: list[VarianceTerm], third: np.ndarray,
               mask: np.ndarray, regions: dict[str, tuple[str, np.ndarray]], block: int,
               alpha: float, clipped: np.ndarray | None = None) -> Family:
    """The whole family of tests of diff (H,W,4) = g(submission) − E[g]; terms and third
    (the submission's third cumulant per pixel) already scaled to the submission's noise.
    Relative biases are on the basis Σ E[g] (see Pooled); the power figures use m.
    clipped (H,W): pixels of blocks left out of the block tests (`clip_dominated` of the
    model at our noise; default: of `null`); the pooled tests keep them."""
    m, e, light = null.sensitivity, null.expected, null.uncensored
    unclipped = unclipped_blocks(null.clip_prob, block, mask)
    if clipped is None:
        clipped = clip_dominated(null, block, mask)
    judged = mask & ~clipped
    ty = _channel(terms, Y)
    blocks = block_test(diff[..., Y], ty, ref=e[..., Y], block=block, mask=judged,
                        alpha=alpha)
    blocks.p = _skew_adjusted(blocks, block_sum(third[..., Y], block, judged))
    pooled = [p for name, (label, rmask) in regions.items()
              if (p := _pooled(name, label, diff[..., Y], ty, third[..., Y], e[..., Y],
                               m[..., Y], light[..., Y], mask & rmask, unclipped))]
    for c, cname in enumerate(("red", "green", "blue")):
        p = _pooled(cname, f"the {cname} channel", diff[..., c], _channel(terms, c),
                    third[..., c], e[..., c], m[..., c], light[..., c], mask, unclipped)
        if p:
            pooled.append(p)
    tested = blocks.tested
    p_all = np.concatenate([blocks.p[tested], [p.p for p in pooled]])
    adj = adjust_pvalues(p_all, "holm")
    block_adj = np.ones_like(blocks.p)
    block_adj[tested] = adj[: int(tested.sum())]
    for p, a in zip(pooled, adj[int(tested.sum()):], strict=True):
        p.p_adj = float(a)
    radiance = block_test(diff[..., Y], ty, ref=e[..., Y], block=block, mask=unclipped)
    n_clipped = int((block_sum(clipped.astype(np.float64), block) > 0).sum())
    every = blocks if not n_clipped else block_test(diff[..., Y], ty, ref=e[..., Y],
                                                    block=block, mask=mask, alpha=alpha)
    return Family(blocks, block_adj, pooled, alpha, radiance,
                  block_sum(m[..., Y], block, judged), n_clipped, every)


def noise_ratio(diff: np.ndarray, terms: list[VarianceTerm], mask: np.ndarray,
                block: int, own: Sequence[int] | None = None
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """ρ̂ per channel, its standard error and the number of blocks it was measured on.

    ρ̂ is the submission's within-block scatter of diff over what the null model expects of
    it, R = Σ(d − d̄_block)² / Σ v·(1 − 1/P), which a smooth bias barely moves; 1 for a
    correct render.  own: the indices of the terms that are the submission's own noise;
    then the ratio of that noise alone, all the excess scatter put down to it,
    1 + (R − 1)·Σ v / Σ v_own (the calibration's and the reference's noise are what they
    are whatever the submission did).

    The standard error is the ratio estimator's over the n blocks, the independent units
    (a block's pixels share d̄_block): Var R = n/(n − 1)·Σ_b (N_b − R·D_b)² / (Σ_b D_b)²
    with N_b and D_b a block's numerator and denominator, so the scatter's own heavy tails
    (a squared deviation of skewed noise) and the replicates' error in v are both in it;
    with n − 1 degrees of freedom."""
    keep = mask[..., None]
    dbar = upsample(block_mean(diff, block, mask), block, diff.shape[:2])
    npix = upsample(block_count(diff.shape[:2], block, mask), block, diff.shape[:2])
    shrink = (1.0 - 1.0 / np.maximum(npix, 1))[..., None]

    def per_block(v: np.ndarray) -> np.ndarray:
        return block_sum(np.where(keep, v * shrink, 0.0), block)

    num_b = block_sum(np.where(keep, (diff - dbar) ** 2, 0.0), block)
    den_b = per_block(sum(t.var for t in terms))
    num, den = num_b.sum(axis=(0, 1)), den_b.sum(axis=(0, 1))
    rho = np.divide(num, den, out=np.ones_like(num), where=den > 0)
    used = (den_b > 0).any(axis=-1)
    n = int(used.sum())
    resid = np.where(used[..., None], num_b - rho * den_b, 0.0)
    se = np.divide(np.sqrt(n / max(n - 1, 1) * (resid**2).sum(axis=(0, 1))), den,
                   out=np.zeros_like(num), where=den > 0)
    if own is None:
        return rho, se, n
    den_own = per_block(sum(terms[i].var for i in own)).sum(axis=(0, 1))
    scale = np.divide(den, den_own, out=np.zeros_like(num), where=den_own > 0)
    return 1.0 + (rho - 1.0) * scale, se * scale, n
