"""What a render returns: the image plus the per-pixel moments the statistics need.

Images in memory are (H, W, 3) arrays with row 0 the TOP row of the picture, as in PNG,
EXR and Mitsuba's film.  (The CS184 binary's buffer has row 0 at the bottom; the flip
happens once, in ray generation: see renderer.camera.)

Both renderers produce this type: ours from its sample sums, Mitsuba's reference from the
`moment` integrator (sum = m1·n, sum_sq = m2·n).  That is what lets harness.compare run
Welch's t-test on either side without caring where the numbers came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# The extra image of our renders with each pixel's Σ Y² and Σ Y³ over its samples' Rec. 709
# luminance Y (H,W,2): how skewed a pixel's noise is, which decides whether a normal-theory
# test of a block mean is valid (harness.compare.block_skewness).  Mitsuba's moment
# integrators record it too (harness.mitsuba.reference).
LUMINANCE_MOMENTS = "luminance_moments"
# Rec. 709 luminance weights (harness.compare.LUMINANCE_WEIGHTS, colour-science's BT.709).
_Y = np.array([0.2126, 0.7152, 0.0722])


@dataclass
class RenderResult:
    """sum, sum_sq: float64 (H,W,3) per-channel sums of sample values and their squares;
    count: (H,W) samples taken per pixel; stats: seconds, ray counts, M rays/s, NaN count…;
    extra: optional named images (the adaptive sample rate "rate", LUMINANCE_MOMENTS)."""

    sum: np.ndarray
    sum_sq: np.ndarray
    count: np.ndarray
    stats: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.count.shape[0]), int(self.count.shape[1])

    @property
    def mean(self) -> np.ndarray:
        """The HDR image: per-pixel sample mean, float64 (H,W,3)."""
        n = np.maximum(self.count, 1)[..., None]
        return self.sum / n

    @property
    def radiance(self) -> np.ndarray:
        """The HDR image as float32, what gets written to EXR."""
        return self.mean.astype(np.float32)

    @property
    def sample_variance(self) -> np.ndarray:
        """Unbiased per-pixel per-channel variance of one sample (n−1 denominator)."""
        n = self.count[..., None].astype(np.float64)
        mean = self.sum / np.maximum(n, 1)
        var = (self.sum_sq - n * mean * mean) / np.maximum(n - 1, 1)
        return np.maximum(var, 0.0)

    @property
    def mean_variance(self) -> np.ndarray:
        """Variance of the pixel mean: sample variance / n."""
        return self.sample_variance / np.maximum(self.count, 1)[..., None]

    def luminance_k3(self) -> np.ndarray | None:
        """Per pixel (H,W), the unbiased third cumulant of one sample's luminance,
        k3 = n²/((n−1)(n−2))·μ̂3 from LUMINANCE_MOMENTS (0 below 3 samples); None when
        this render has none."""
        moments = self.extra.get(LUMINANCE_MOMENTS)
        if moments is None:
            return None
        n = self.count.astype(np.float64)
        nn = np.maximum(n, 1)
        m1 = (self.sum @ _Y) / nn
        m2, m3 = moments[..., 0] / nn, moments[..., 1] / nn
        mu3 = m3 - 3.0 * m1 * m2 + 2.0 * m1**3
        return np.where(n >= 3, n * n / np.maximum((n - 1) * (n - 2), 1) * mu3, 0.0)

    def scaled(self, factor: float | np.ndarray) -> RenderResult:
        """Every sample multiplied by factor (a number, or one per pixel (H,W)), with the
        luminance moments scaled too: a render with a known bias, recorded exactly as a
        renderer with that bias would record it (the tests' and benchmarks' injections)."""
        f = np.broadcast_to(np.asarray(factor, dtype=np.float64), self.shape)
        extra = dict(self.extra)
        if LUMINANCE_MOMENTS in extra:
            extra[LUMINANCE_MOMENTS] = extra[LUMINANCE_MOMENTS] * np.stack([f**2, f**3], -1)
        return RenderResult(self.sum * f[..., None], self.sum_sq * (f * f)[..., None],
                            self.count.copy(), dict(self.stats), extra)

    @classmethod
    def from_moments(cls, m1: np.ndarray, m2: np.ndarray, spp: int, stats: dict | None = None
                     ) -> RenderResult:
        """From first and second raw moments per pixel at a fixed spp (Mitsuba `moment`)."""
        n = int(spp)
        count = np.full(m1.shape[:2], n, dtype=np.int64)
        return cls(np.asarray(m1, np.float64) * n, np.asarray(m2, np.float64) * n, count,
                   dict(stats or {}))
