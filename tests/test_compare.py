"""Welch's block test, the generic block machinery and the image metrics, on synthetic Monte
Carlo renders (seeded per-pixel samples) whose truth is known."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy import stats

from harness import compare
from harness.stats import (
    VarianceTerm,
    adjust_pvalues,
    block_mean,
    block_sum,
    block_test,
    skew_corrected_pvalue,
    t_pvalue,
)
from renderer.result import LUMINANCE_MOMENTS, RenderResult

ALBEDO = np.array([0.9, 0.6, 0.3])


def gradient(h: int = 32, w: int = 32) -> np.ndarray:
    """A smooth expected image (luminance-ish scale), so pixel expectations vary in a block."""
    yy, xx = np.mgrid[0:h, 0:w]
    return 0.1 + 0.8 * xx / w + 0.3 * np.sin(yy / 5.0) ** 2


def render(mu: np.ndarray, spp: int, seed: int, dist: str = "exponential",
           channel_noise: float = 0.0) -> RenderResult:
    """Samples X·albedo per pixel with E[X] = mu (exponential: CV 1, skewed like MC radiance),
    plus optional independent per-channel noise."""
    rng = np.random.default_rng(seed)
    shape = mu.shape + (spp,)
    if dist == "exponential":
        x = rng.exponential(1.0, shape) * mu[..., None]
    else:
        x = mu[..., None] + 0.5 * mu[..., None] * rng.standard_normal(shape)
    s = x[..., None] * ALBEDO
    if channel_noise:
        s = s + channel_noise * rng.standard_normal(s.shape)
    return RenderResult(s.sum(axis=2), (s * s).sum(axis=2), np.full(mu.shape, spp))


def constant(value, h: int = 16, w: int = 16, spp: int = 8, dtype=np.float64) -> RenderResult:
    v = np.asarray(value, dtype=dtype).astype(np.float64)
    s = np.full((h, w, 3), v * spp)
    return RenderResult(s, np.full((h, w, 3), v * v * spp), np.full((h, w), spp))


# --- the false-alarm rate under the null -----------------------------------------------------

def _false_alarms(n_seeds: int, alpha: float, correction: str, **kw) -> int:
    spp, block, dist, channels, noise = (kw.get(k, d) for k, d in (
        ("spp", 16), ("block", 8), ("dist", "exponential"), ("channels", "luminance"),
        ("noise", 0.0)))
    mu = gradient()
    alarms = 0
    for seed in range(n_seeds):
        a = render(mu, spp, 2 * seed, dist, noise)
        b = render(mu, spp, 2 * seed + 1, dist, noise)
        alarms += compare.welch_blocks(a, b, block, alpha, correction, channels=channels).reject
    return alarms


@pytest.mark.parametrize("correction", ["holm", "sidak"])
@pytest.mark.parametrize("alpha", [0.01, 0.05])
def test_family_wise_false_alarm_rate_is_at_most_alpha(alpha, correction):
    """300 null pairs (16 blocks each): false alarms within the binomial 99.9% bound at α."""
    n = 300
    alarms = _false_alarms(n, alpha, correction)
    assert alarms <= stats.binom.ppf(0.999, n, alpha)


@pytest.mark.parametrize("kw", [
    {"dist": "normal", "spp": 3, "block": 2},               # few dof: Satterthwaite matters
    {"channels": "rgb", "noise": 0.05},                      # 3 channels × 16 blocks
    {"noise": 0.2},                                          # channels partly independent
])
def test_false_alarm_rate_holds_at_low_spp_and_per_channel(kw):
    n, alpha = 200, 0.05
    assert _false_alarms(n, alpha, "holm", **kw) <= stats.binom.ppf(0.999, n, alpha)


def test_block_p_values_are_uniform_under_the_null():
    mu = gradient()
    p = np.concatenate([compare.welch_blocks(render(mu, 16, 2 * s), render(mu, 16, 2 * s + 1))
                        .p.ravel() for s in range(100)])
    assert stats.kstest(p, "uniform").pvalue > 1e-3


def test_one_pixel_blocks_are_exactly_welchs_t_test():
    rng = np.random.default_rng(5)
    xa = rng.exponential(1.0, (2, 3, 12, 3))
    xb = rng.exponential(1.1, (2, 3, 20, 3))
    a = RenderResult(xa.sum(2), (xa**2).sum(2), np.full((2, 3), 12))
    b = RenderResult(xb.sum(2), (xb**2).sum(2), np.full((2, 3), 20))
    ours = compare.welch_blocks(a, b, block=1, channels="rgb", rtol=0.0)
    ref = stats.ttest_ind(xa, xb, axis=2, equal_var=False)
    np.testing.assert_allclose(ours.p, ref.pvalue, rtol=1e-9)


# --- companion tests: injected biases are rejected where they are ------------------------------

def test_three_percent_darker_is_rejected_everywhere():
    mu = gradient()
    result = compare.compare(render(0.97 * mu, 1024, 10), render(mu, 1024, 11))
    wt = result.welch
    assert wt.reject and wt.fraction_rejected >= 0.75
    bias, se = wt.region_bias()
    assert abs(bias + 0.03) < 3 * se
    text = result.summary()
    assert text.startswith("BIASED") and "too dark" in text


def test_missing_cosine_pattern_is_rejected_where_it_is_strong():
    """A smooth multiplicative bias 1 + 0.25 r² (r = distance from the centre, 1 at a corner),
    like a dropped cos θ: the corners are biased by ~25%, the centre hardly at all."""
    h = w = 48
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((yy + 0.5 - h / 2) ** 2 + (xx + 0.5 - w / 2) ** 2) / (2 * (h / 2) ** 2)
    factor = 1 + 0.25 * r2
    mu = gradient(h, w)
    wt = compare.welch_blocks(render(mu * factor, 256, 20), render(mu, 256, 21))
    assert wt.reject
    bias_per_block = block_mean(factor - 1, 8)
    rej = wt.rejected_blocks
    assert rej[0, 0] and rej[0, -1] and rej[-1, 0] and rej[-1, -1]       # corners
    assert not rej[2:4, 2:4].any()                                        # centre
    assert bias_per_block[rej].min() > bias_per_block[~rej].mean()


@pytest.mark.parametrize("correction", ["holm", "sidak"])
def test_region_only_bias_is_located(correction):
    h, w = 32, 48
    mu = gradient(h, w)
    biased = mu.copy()
    biased[8:24, 16:32] *= 1.05                 # blocks (1..2, 2..3)
    wt = compare.welch_blocks(render(biased, 1024, 30), render(mu, 1024, 31),
                              correction=correction)
    region = np.zeros(wt.rejected_blocks.shape, bool)
    region[1:3, 2:4] = True
    assert wt.reject
    assert not (wt.rejected_blocks & ~region).any()
    assert wt.rejected_blocks[region].sum() >= 3
    x0, y0, x1, y1 = wt.bbox()
    assert x0 >= 16 and x1 <= 32 and y0 >= 8 and y1 <= 24
    bias, _ = wt.region_bias(wt.rejected_blocks)
    assert 0.02 < bias < 0.08


# --- adaptive sampling: a stopping rule picks each pixel's count ------------------------------

def _disc_coverage(h: int = 32, w: int = 32) -> np.ndarray:
    """Fraction of each pixel a disc covers (10×10 sub-points): interior 1, black outside,
    partial at the silhouette, where a first batch can miss the disc entirely."""
    yy, xx = np.mgrid[0:h, 0:w]
    sub = np.linspace(0.05, 0.95, 10)
    inside = [(yy + dy - 20) ** 2 + (xx + dx - 18) ** 2 < 9.3**2 for dy in sub for dx in sub]
    return np.mean(inside, axis=0)


def _coverage_samples(c: np.ndarray, spp: int, rng) -> np.ndarray:
    hit = rng.random(c.shape + (spp,)) < c[..., None]
    return hit * rng.exponential(1.0, hit.shape)


def _fixed(c: np.ndarray, spp: int, seed: int) -> RenderResult:
    s = _coverage_samples(c, spp, np.random.default_rng(seed))[..., None] * ALBEDO
    return RenderResult(s.sum(2), (s * s).sum(2), np.full(c.shape, spp))


def _adaptive(c: np.ndarray, spp: int, batch: int, tol: float, seed: int,
              k: float = 1.0) -> RenderResult:
    """CS184's rule on luminance: after every batch, stop once 1.96·σ/√n ≤ tol·μ (an
    all-zero batch stops at once); samples scaled by k after the rule has run."""
    x = _coverage_samples(c, spp, np.random.default_rng(seed))
    y = x * float(ALBEDO @ compare.LUMINANCE_WEIGHTS)
    n = np.arange(1, spp + 1)
    s1, s2 = np.cumsum(y, -1), np.cumsum(y * y, -1)
    sd = np.sqrt(np.maximum(s2 - s1 * s1 / n, 0) / np.maximum(n - 1, 1))
    stop = (n % batch == 0) & (1.96 * sd / np.sqrt(n) <= tol * s1 / n)
    stop[..., -1] = True
    count = np.argmax(stop, -1) + 1
    s = (x * (n <= count[..., None]))[..., None] * ALBEDO * k
    return RenderResult(s.sum(2), (s * s).sum(2), count)


def test_adaptive_render_is_tested_on_its_sums():
    """The stopping rule biases pixel means (silhouette pixels whose first 4 samples miss
    stop black), so the plain test rejects correct adaptive renders far more often than
    α; tested on its count-weighted sums (Wald's identity) the false-alarm rate holds, and
    a 10% darker adaptive render is still caught."""
    c, n, alpha = _disc_coverage(), 300, 0.01
    plain = stopped = 0
    for seed in range(n):
        a, b = _adaptive(c, 64, 4, 0.05, 2 * seed), _fixed(c, 256, 2 * seed + 1)
        assert a.count.min() == 4 and a.count.max() == 64
        plain += compare.welch_blocks(a, b, 8, alpha).reject
        stopped += compare.welch_blocks(a, b, 8, alpha, stopped=True).reject
    bound = stats.binom.ppf(0.999, n, alpha)
    assert plain > bound >= stopped
    for seed in range(20):
        darker = _adaptive(c, 64, 4, 0.05, 9000 + seed, k=0.9)
        for channels in ("luminance", "rgb"):
            wt = compare.welch_blocks(darker, _fixed(c, 256, 9500 + seed), 8, alpha,
                                      channels=channels, stopped=True)
            assert wt.reject and wt.region_bias(wt.rejected_blocks)[0] < 0


def test_known_variance_z_test_for_the_grader():
    """The grader's use: a noisy image with no variance of its own, tested against a known
    per-pixel variance (dof = ∞); unbiased passes, 3% darker is caught."""
    rng = np.random.default_rng(40)
    mu = gradient()
    sigma = 0.05 * mu
    ok = mu + sigma * rng.standard_normal(mu.shape)
    dark = 0.97 * mu + sigma * rng.standard_normal(mu.shape)
    term = VarianceTerm(sigma**2, np.inf)
    assert not block_test(ok - mu, [term], ref=mu).reject
    assert block_test(dark - mu, [term], ref=mu).fraction_rejected > 0.9


# --- zero variance and missing data -----------------------------------------------------------

def test_equal_constants_give_p_one_without_nan():
    for value in (0.5, 0.0):
        wt = compare.welch_blocks(constant(value), constant(value))
        assert np.all(wt.p == 1.0) and not wt.reject
        assert np.all(np.isfinite(wt.estimate)) and np.all(np.isfinite(wt.se))


def test_different_constants_give_p_zero():
    wt = compare.welch_blocks(constant(0.5), constant(0.6))
    assert np.all(wt.p == 0.0) and wt.fraction_rejected == 1.0


def test_float32_rounding_of_a_constant_is_not_bias():
    wt = compare.welch_blocks(constant(0.3), constant(0.3, dtype=np.float32))
    assert not wt.reject


def test_constant_against_noisy_has_finite_p():
    mu = np.full((16, 16), 0.5)
    noisy = render(mu, 64, 50)
    flat = RenderResult(noisy.mean * 64, (noisy.mean**2) * 64, np.full((16, 16), 64))
    wt = compare.welch_blocks(flat, noisy)
    assert np.all(np.isfinite(wt.p)) and not wt.reject


def test_pixels_without_a_variance_estimate_are_left_out():
    a, b = constant(0.5), constant(0.5)
    a.count[:8, :8] = 1                         # one whole block with a single sample
    a.sum[:8, :8] = 9.0                         # …and a wildly different value
    wt = compare.welch_blocks(a, b)
    assert wt.n_tests == 3 and not wt.tested[0, 0] and not wt.reject


def test_masked_pixels_do_not_count():
    a, b = constant(0.5), constant(0.5)
    a.sum[-5:, :8] = 80.0                       # a "watermark" in the bottom-left
    mask = np.ones((16, 16), bool)
    mask[-5:, :8] = False
    assert compare.welch_blocks(a, b).reject
    assert not compare.welch_blocks(a, b, mask=mask).reject


# --- machinery --------------------------------------------------------------------------------

def test_region_bias_error_is_positive_against_a_negative_reference():
    """A bounce-k-only reference (difference of two renders) can sum to less than zero in
    a region; the relative bias keeps its sign rule, its standard error stays positive."""
    ref = np.full((8, 8), -0.5)
    wt = block_test(np.full((8, 8), 0.1), [VarianceTerm(np.full((8, 8), 0.04), 10)], ref=ref)
    bias, se = wt.region_bias()
    assert bias == pytest.approx(-0.2) and se == pytest.approx(np.sqrt(64 * 0.04) / 32)


def test_adjusted_p_values():
    p = np.array([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjust_pvalues(p, "holm"), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(adjust_pvalues(p, "sidak"), 1 - (1 - p) ** 4)
    with pytest.raises(ValueError):
        adjust_pvalues(p, "bonferonni")


def test_block_sums_handle_partial_edge_blocks():
    x = np.arange(5 * 7, dtype=float).reshape(5, 7)
    s = block_sum(x, 4)
    assert s.shape == (2, 2) and s.sum() == x.sum()
    assert s[1, 1] == x[4:, 4:].sum()
    wt = block_test(np.zeros((5, 7)), [VarianceTerm(np.ones((5, 7)), np.inf)],
                    ref=np.ones((5, 7)), block=4)
    assert wt.npix.tolist() == [[16, 12], [4, 3]] and wt.p_map().shape == (5, 7)


# --- metrics and outputs ----------------------------------------------------------------------

def test_metrics_of_identical_images():
    img = render(gradient(), 4, 60).mean
    m = compare.metrics(img, img)
    assert m["mse"] == 0 and m["relmse"] == 0 and m["mape"] == 0
    assert m["psnr"] == np.inf and m["ssim"] == pytest.approx(1.0) and m["flip"] == 0


def test_metrics_of_a_darker_image():
    ref = np.full((16, 16, 3), 0.5)
    m = compare.metrics(0.97 * ref, ref)
    assert m["mse"] == pytest.approx(0.015**2)
    assert m["relmse"] == pytest.approx(0.015**2 / (0.25 + compare.RELMSE_EPS))
    assert m["mape"] == pytest.approx(0.015 / (0.5 + compare.MAPE_EPS))
    assert m["ssim"] < 1 and m["flip"] > 0 and np.isfinite(m["psnr"])


def test_luminance_weights_are_rec709():
    np.testing.assert_allclose(compare.LUMINANCE_WEIGHTS, [0.2126, 0.7152, 0.0722])


def test_error_maps_and_summary(tmp_path):
    mu = gradient()
    biased = mu.copy()
    biased[:16] *= 0.9
    result = compare.compare(render(biased, 256, 70), render(mu, 256, 71))
    paths = result.write_maps(tmp_path, prefix="x_")
    for path in paths.values():
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 100
    assert "too dark" in result.summary() and "y 0–15" in result.summary()
    d = result.to_dict()
    assert d["verdict"] == "biased" and d["region"]["bbox"][3] <= 16
    same = compare.compare(render(mu, 64, 72), render(mu, 64, 73))
    assert same.verdict == "consistent" and same.summary().startswith("CONSISTENT")


# --- heavy tails: the skewness rule and the two-stage verdict --------------------------------

def from_samples(s: np.ndarray) -> RenderResult:
    """A render from its samples (H,W,spp,3), with the luminance moments our renderer
    records."""
    y = compare.luminance(s)
    moments = np.stack([(y**2).sum(axis=2), (y**3).sum(axis=2)], axis=-1)
    return RenderResult(s.sum(axis=2), (s * s).sum(axis=2), np.full(s.shape[:2], s.shape[2]),
                        extra={LUMINANCE_MOMENTS: moments})


def heavy(mu: np.ndarray, spp: int, seed: int, p: float = 2e-3) -> RenderResult:
    """A firefly estimator: 0 most of the time, mu/p with probability p (E = mu, skewness
    ≈ 1/√p per sample)."""
    rng = np.random.default_rng(seed)
    x = np.where(rng.random(mu.shape + (spp,)) < p, mu[..., None] / p, 0.0)
    return from_samples(x[..., None] * ALBEDO)


def exact_constant(value: np.ndarray, h: int = 16, w: int = 16) -> RenderResult:
    """A reference with no noise at all."""
    ref = constant(value, h, w, 1 << 20)
    ref.sum_sq = ref.sum**2 / (1 << 20)
    return ref


def test_block_skewness_matches_the_sample_theory():
    """An exponential pixel (skewness 2) at n samples has a mean of skewness 2/√n, a block
    of P such pixels 2/√(nP); against an exact reference the rule sees about that."""
    x = np.random.default_rng(3).exponential(1.0, (16, 16, 64))
    cmp = compare.compare(from_samples(x[..., None] * ALBEDO), exact_constant(ALBEDO), block=8)
    np.testing.assert_allclose(cmp.skewness, 2 / np.sqrt(64 * 64), rtol=0.3)


def test_the_references_third_cumulant_takes_its_share_of_a_blocks_skewness():
    """A reference that carries its luminance moments (Mitsuba's Y2, Y3) is a mean with a
    third cumulant of its own, k3/n²; the block skewness the test sees is the test's share
    minus the reference's, and a reference without moments adds none."""
    rng = np.random.default_rng(5)
    ref = from_samples(rng.exponential(0.7, (16, 16, 64))[..., None] * ALBEDO)
    test = from_samples(rng.exponential(1.0, (16, 16, 32))[..., None] * ALBEDO)
    cmp = compare.compare(test, ref, block=8, measure=False)
    share = compare.sample_k3(test) / 32**2 - compare.sample_k3(ref) / 64**2
    third = block_sum(share, 8, cmp.welch.mask)
    np.testing.assert_allclose(cmp.skewness, third / cmp.welch.var_sum**1.5, rtol=1e-9)
    assert compare.sample_k3(constant(ALBEDO)) is None   # no moments: none made up
    np.testing.assert_allclose(compare.LUMINANCE_WEIGHTS @ np.eye(3), [0.2126, 0.7152, 0.0722])


@pytest.mark.parametrize("n", [100, 400])
def test_the_skew_corrected_p_value_holds_its_level_where_students_does_not(n):
    """The studentized mean of n exponential samples (skewness 2, the mean's 2/√n, inside
    Cochran's rule at n = 400): a sample that drew few large values has a low mean and a
    small variance, so Student's two-sided p ≤ 10⁻³ comes 1.7–3.7× too often, all too
    dark.  With the skewness estimated from each sample itself the rate is at most α."""
    rng = np.random.default_rng(11)
    x = rng.exponential(1.0, (100_000, n))
    m, s = x.mean(axis=1), x.std(axis=1, ddof=1)
    t = (m - 1.0) / (s / np.sqrt(n))
    c = x - m[:, None]
    gamma = (c**3).mean(axis=1) / (c**2).mean(axis=1) ** 1.5 / np.sqrt(n)
    alpha = 1e-3
    assert (t_pvalue(t, n - 1) <= alpha).mean() > 1.5 * alpha
    assert (skew_corrected_pvalue(t, n - 1, gamma) <= alpha).mean() <= alpha


def _studentized_differences(n: int, m: int, trials: int, seed: int
                             ) -> tuple[np.ndarray, ...]:
    """Welch's t of (mean of n gamma(4) draws) − (mean of m exponential draws), both of
    mean 1, as compare() forms it: t, Satterthwaite's dof, and the difference's skewness
    from both samples' k3 (the formula of block_skewness) and from ours alone."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(trials // 5000):
        a, b = rng.gamma(4.0, 0.25, (5000, n)), rng.exponential(1.0, (5000, m))
        (ma, va, ka), (mb, vb, kb) = ((x.mean(1), x.var(1, ddof=1) / x.shape[1],
                                       stats.kstat(x, 3, axis=1) / x.shape[1] ** 2)
                                      for x in (a, b))
        v = va + vb
        out.append((ma - mb) / np.sqrt(v))
        out.append(v * v / (va * va / (n - 1) + vb * vb / (m - 1)))
        out.append((ka - kb) / v**1.5)
        out.append(ka / v**1.5)
    return tuple(np.concatenate(out[i::4]) for i in range(4))


def test_a_skewed_reference_makes_too_bright_the_heavy_tail():
    """Ours mildly skewed at many samples (gamma(4), 1600 per mean), the reference
    exponential at 100: the difference's third cumulant is the reference's, negated, so a
    reference mean that missed its large draws makes ours read too bright with a small
    variance.  Student's p ≤ 0.01 then comes too bright about 2.9× too often, and so with
    our skewness alone; with the difference's (block_skewness's formula), the too-bright
    rate is within the binomial 99.9% bound of α/2."""
    trials, alpha = 40_000, 0.01
    t, dof, both, ours = _studentized_differences(1600, 100, trials, seed=17)
    bound = stats.binom.ppf(0.999, trials, alpha / 2)
    bright = t > 0
    assert ((t_pvalue(t, dof) <= alpha) & bright).sum() > 2 * bound
    assert ((skew_corrected_pvalue(t, dof, ours) <= alpha) & bright).sum() > 2 * bound
    assert ((skew_corrected_pvalue(t, dof, both) <= alpha) & bright).sum() <= bound


def test_block_skewness_subtracts_the_references_share():
    """Against a reference with luminance moments, a block's skewness is the difference's:
    ours exponential at 1024 samples, the reference exponential at 64, so the block sum's
    third cumulant is P·(2/1024² − 2/64²)·Y³ and its variance P·(1/1024 + 1/64)·Y²; without
    the reference's moments only ours counts (positive)."""
    rng = np.random.default_rng(23)
    ours = from_samples(rng.exponential(1.0, (32, 32, 1024))[..., None] * ALBEDO)
    ref = from_samples(rng.exponential(1.0, (32, 32, 64))[..., None] * ALBEDO)
    cmp = compare.compare(ours, ref, block=16, measure=False)
    pixels = 16 * 16
    expected = (pixels * (2 / 1024**2 - 2 / 64**2)) / (pixels * (1 / 1024 + 1 / 64)) ** 1.5
    np.testing.assert_allclose(cmp.skewness, expected, rtol=0.25)
    ref.extra.clear()
    assert np.all(compare.compare(ours, ref, block=16, measure=False).skewness > 0)


def test_a_bias_on_the_heavy_side_is_still_found():
    """The companion: the correction widens the too-bright tail where the reference is
    skewed, and a render 5% too bright against it is still called biased."""
    rng = np.random.default_rng(29)
    ref = from_samples(rng.exponential(1.0, (32, 32, 256))[..., None] * ALBEDO)
    ours = from_samples(1.05 * rng.gamma(4.0, 0.25, (32, 32, 4096))[..., None] * ALBEDO)
    cmp = compare.compare(ours, ref, block=16, measure=False)
    assert np.all(cmp.skewness < 0) and cmp.verdict == "biased"


def test_the_skew_correction_only_widens_the_heavy_tail():
    """Without skewness it is Student's p; with right skew, too dark is less surprising
    (a larger p) and too bright keeps Student's; infinite t keeps p = 0."""
    t = np.array([-3.7, 3.7, -np.inf])
    np.testing.assert_allclose(skew_corrected_pvalue(t, 500.0, 0.0), t_pvalue(t, 500.0))
    p = skew_corrected_pvalue(t, 500.0, 0.14)
    assert p[0] > 5 * t_pvalue(t[0], 500.0)
    assert p[1] == t_pvalue(t[1], 500.0) and p[2] == 0.0


@pytest.mark.parametrize("p", [5e-4, 2e-3])
def test_heavy_tails_are_never_called_biased(p):
    """A firefly estimator against an exact reference: a block that drew few fireflies reads
    too dark with a tiny variance, and the plain t-test rejects far more often than α.  The
    two stages of harness.pipeline.judge (a rejection re-tested at 16× the samples under
    fresh seeds; there, a rejection made only of too-skewed blocks is `cannot tell`) call
    none of 40 correct renders biased."""
    mu = np.full((16, 16), 0.5)
    exact = exact_constant(0.5 * ALBEDO)
    first = [compare.compare(heavy(mu, 64, seed, p), exact, block=8, alpha=0.01)
             for seed in range(40)]
    rejected = [c for c in first if c.welch.reject]
    assert len(rejected) >= 3   # α·40 = 0.4: the one-stage t-test is invalid here
    for seed, c in enumerate(rejected):
        c.confirmation = compare.compare(heavy(mu, 1024, 1000 + seed, p), exact, block=8,
                                         alpha=0.01)
    assert not any(c.verdict == "biased" for c in first), [c.summary() for c in rejected]


def test_a_rejection_made_only_of_skewed_blocks_cannot_tell():
    """A block whose mean is more skewed than SKEW_MAX is no evidence: a test whose every
    rejected block is like that says `cannot tell` and the spp at which it could decide."""
    mu = np.full((16, 16), 0.5)
    exact = exact_constant(0.5 * ALBEDO)
    told = [c for seed in range(40)
            if (c := compare.compare(heavy(mu, 64, seed), exact, block=8)).welch.reject
            and c.skewed_blocks[c.welch.rejected_blocks].all()]
    assert told
    c = told[0]
    worst = float(np.abs(c.skewness[c.welch.rejected_blocks]).max())
    assert c.verdict == "cannot tell"
    assert c.needed_spp >= 64 * (worst / compare.SKEW_MAX) ** 2
    assert "too skewed" in c.summary() and f"-s {c.needed_spp}" in c.summary()
    assert c.to_dict()["verdict"] == "cannot tell"


def test_the_skewness_rule_keeps_a_light_tailed_bias():
    """Its companion: a 3% darker light-tailed render, moments recorded, is still
    `biased`, and none of its blocks counts as skewed."""
    mu = gradient(32, 32)
    rng = np.random.default_rng(5)
    x = mu[..., None] * (1 + 0.5 * rng.standard_normal(mu.shape + (64,)))
    cmp = compare.compare(from_samples(0.97 * x[..., None] * ALBEDO), render(mu, 256, 6),
                          block=8)
    assert cmp.verdict == "biased", cmp.summary()
    assert not cmp.skewed_blocks.any()


def test_the_confirmation_decides_and_is_said():
    """The two-stage verdict: a rejection is `biased` only when its confirmation rejects too;
    a confirmation that does not makes it `consistent`, and the summary says both stages."""
    mu = gradient(32, 32)
    ref = render(mu, 1024, 1)
    first = compare.compare(RenderResult(render(mu, 64, 2).sum * 0.9,
                                         render(mu, 64, 2).sum_sq * 0.81,
                                         np.full(mu.shape, 64)), ref, block=8)
    assert first.verdict == "biased"
    first.confirmation = compare.compare(render(mu, 1024, 3), ref, block=8)
    assert first.verdict == "consistent"
    assert first.summary().startswith("CONSISTENT after confirmation")
    assert first.final is first.confirmation
    first.confirmation = None
    first.over_budget = 4096
    assert first.verdict == "cannot tell" and "-s 4096" in first.summary()


def test_the_last_of_several_stages_decides():
    """Stage 1 and 2 reject, the third does not: consistent, and the paragraph names every
    stage; if the third rejects too, biased."""
    mu = gradient(32, 32)
    ref = render(mu, 1024, 1)
    darker = RenderResult(render(mu, 64, 2).sum * 0.9, render(mu, 64, 2).sum_sq * 0.81,
                          np.full(mu.shape, 64))
    first = compare.compare(darker, ref, block=8)
    first.confirmation = compare.compare(darker, ref, block=8)
    first.confirmation.confirmation = compare.compare(render(mu, 1024, 3), ref, block=8)
    assert first.verdict == "consistent"
    text = first.summary()
    assert text.startswith("CONSISTENT after confirmation") and text.count("rejected") == 2
    first.confirmation.confirmation = compare.compare(darker, ref, block=8)
    assert first.verdict == "biased" and "Confirmed" in first.summary()


def test_an_underpowered_stage_defers_to_the_next():
    """A stage that did not reject but could not see the target bias (marked underpowered
    by harness.pipeline.judge) takes its next stage's verdict, and the paragraph says why
    that stage ran."""
    mu = gradient(32, 32)
    ref = render(mu, 1024, 1)
    first = compare.compare(render(mu, 64, 2), ref, block=8)
    assert first.verdict == "consistent"
    first.underpowered = {"detectable_bias": 0.08, "target_bias": 0.03}
    second = render(mu, 1024, 3)
    first.confirmation = compare.compare(
        RenderResult(second.sum * 0.9, second.sum_sq * 0.81, second.count), ref, block=8)
    assert first.verdict == "biased"
    text = first.summary()
    assert "short of the 3%" in text and "8.0%" in text and "Confirmed" not in text
    first.confirmation = compare.compare(second, ref, block=8)
    assert first.verdict == "consistent"
    assert first.summary().startswith("CONSISTENT after more samples")
    assert first.to_dict()["underpowered"] == {"detectable_bias": 0.08, "target_bias": 0.03}


def _normal_render(mu: np.ndarray, spp: int, rng) -> RenderResult:
    x = mu[..., None] * (1.0 + 0.5 * rng.standard_normal(mu.shape + (spp,)))
    s = np.repeat(x[..., None], 3, axis=-1)
    return RenderResult(s.sum(axis=2), (s * s).sum(axis=2), np.full(mu.shape, spp))


def test_the_stated_detectable_bias_is_found_about_that_often():
    """Where normal theory holds, a transport bias of the stated 90%-power size is found
    in about 90% of trials, and half of it far less often."""
    rng = np.random.default_rng(11)
    yy, xx = np.mgrid[0:32, 0:32]
    mu = 0.2 + 0.6 * xx / 32
    keep = xx < 8                        # these pixels "see a light": never scaled
    ref = _normal_render(mu, 256, rng)
    first = compare.compare(_normal_render(mu, 16, rng), ref, block=8, alpha=0.01, measure=False)
    b90 = first.detectable_bias(keep)
    assert 0.01 < b90 < 0.5

    def found(b: float) -> float:
        factor = np.where(keep, 1.0, 1.0 - b)
        return np.mean([compare.compare(_normal_render(mu, 16, rng).scaled(factor), ref, block=8,
                                alpha=0.01, measure=False).welch.reject
                        for _ in range(200)])

    assert 0.8 <= found(b90) <= 0.97
    assert found(b90 / 2) < 0.5
    assert first.detectable_bias(np.ones_like(keep)) is None   # all light
