"""The grader: correct submissions are `consistent` at the stated false-alarm rate, known
biases are `biased` and located, censoring and quantization are treated, bad inputs exit 2,
and the outputs stay inside the output folder with every name escaped.

Two layers.  The synthetic tests drive the decision logic with a known truth: the "renderer"
is a per-pixel Gamma-distributed spp-mean around a known image (positive, skewed like a path
tracer's), so the calibration, the reference and the submissions are all exact draws of a
known model.  The integration tests grade real renders of the bundled scenes (and
CBspheres_lambertian, CBbunny when the course scenes are present) against Mitsuba.

False-alarm counts are compared with a binomial bound: at family-wise α per submission, n
correct submissions give more than binom.ppf(1 − 1e-3, n, α) false alarms with probability
≤ 1e-3 if the grader holds its α.
"""

from __future__ import annotations

import csv
import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import stats as sps

from harness.grade import Grader, Group, exit_code, moments
from harness.grade.__main__ import main
from harness.grade.calibrate import (
    CODE_VALUE,
    CODE_WIDTH2,
    Calibration,
    Centre,
    calibrate,
    calibration_key,
    clipped_variance,
    clipped_variance_bound,
    code_values,
    null_model,
    with_luminance,
)
from harness.grade.manifest import Spec, read_manifest
from harness.grade.mistakes import Candidate
from harness.grade.outputs import safe_name, write_report
from harness.grade.submission import Submission, read_submission
from renderer.cli import run_cli
from renderer.config import Config
from renderer.imageio import THRESHOLDS, encode_cs184, write_png, write_png8
from renderer.result import RenderResult

ALPHA = 0.01
H, W = 48, 64
SPP = 64


def fa_bound(n: int, alpha: float = ALPHA) -> int:
    return int(sps.binom.ppf(1 - 1e-3, n, alpha))


# ----------------------------------------------------------------------------- synthetic

def truth(kind: str = "smooth") -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    base = 0.05 + 0.25 * xx / W + 0.1 * np.sin(yy / 5.0) ** 2
    if kind == "grey":
        return np.repeat(base[..., None], 3, axis=-1)
    return np.stack([base, 0.8 * base, 0.6 * base], axis=-1)


def spp_mean(mu: np.ndarray, seed: int, spp: int = SPP, rel_var: float = 1.0) -> np.ndarray:
    """The mean of spp samples of relative variance rel_var: μ·Gamma(k)/k, k = spp/rel_var.
    Channels share one draw (one path carries all three), so a grey truth stays grey."""
    k = spp / rel_var
    g = np.random.default_rng(seed).gamma(k, 1.0 / k, size=mu.shape[:2])
    return mu * g[..., None]


def reference_of(mu: np.ndarray, spp: int = 1024, seed: int = 99,
                 rel_var: float = 1.0) -> RenderResult:
    m1 = spp_mean(mu, seed, spp, rel_var)
    m2 = m1 * m1 + rel_var * mu * mu
    return RenderResult.from_moments(m1, m2, spp)


def calibration_of(mu: np.ndarray, k: int = 16, spp: int = SPP,
                   rel_var: float = 1.0) -> Calibration:
    reps = np.stack([spp_mean(mu, 10_000 + i, spp, rel_var) for i in range(k)])
    return Calibration(Config(spp=spp, width=W, height=H), tuple(range(k)),
                       reps.astype(np.float32), 0.0, "synthetic")


def as_png(radiance: np.ndarray, path="sub.png") -> Submission:
    codes = encode_cs184(radiance)
    return Submission(path, "png", with_luminance(code_values(codes)), codes)


def as_exr(radiance: np.ndarray, path="sub.exr") -> Submission:
    r = radiance.astype(np.float32).astype(np.float64)
    return Submission(path, "exr", with_luminance(r), encode_cs184(r))


@pytest.fixture(scope="module")
def synthetic():
    mu = truth()
    bounce_less = mu * (1.0 - 0.3 * np.linspace(0, 1, H))[:, None, None]
    cand = Candidate("missing_bounce", "one bounce too few",
                     lambda: Centre.of(reference_of(bounce_less, seed=5)),
                     lambda: calibration_of(bounce_less).replicates)
    grader = Grader(reference_of(mu), calibration_of(mu), alpha=ALPHA, candidates=[cand])
    return mu, bounce_less, grader


def test_synthetic_correct_submissions_hold_alpha(synthetic):
    mu, _, grader = synthetic
    n = 60
    verdicts = [grader.grade(as_png(spp_mean(mu, s))).verdict for s in range(n)]
    verdicts += [grader.grade(as_exr(spp_mean(mu, 500 + s))).verdict for s in range(n)]
    false_alarms = sum(v == "biased" for v in verdicts)
    print(f"synthetic: {false_alarms} false alarms in {2 * n} correct submissions")
    assert false_alarms <= fa_bound(2 * n)
    assert verdicts.count("consistent") >= 2 * n - fa_bound(2 * n)


@pytest.mark.parametrize("factor", [0.97, 1.03])
def test_synthetic_scale_is_biased_with_its_size_and_cause(synthetic, factor):
    mu, _, grader = synthetic
    for make in (as_png, as_exr):
        g = grader.grade(make(spp_mean(mu, 7) * factor))
        assert g.verdict == "biased", g.summary
        whole = g.family.pooled_by_name("whole")
        assert abs(whole.estimate - (factor - 1)) < 4 * whole.se
        assert g.cause and g.cause["name"] == "global_scale", g.summary
        assert ("too dark" if factor < 1 else "too bright") in g.summary


def test_synthetic_local_bias_is_located(synthetic):
    mu, _, grader = synthetic
    img = spp_mean(mu, 8)
    img[H // 2:, : W // 2] *= 0.85                      # bottom-left quarter darker
    g = grader.grade(as_png(img))
    assert g.verdict == "biased"
    d = g.to_dict()["differs"]
    x0, y0, x1, y1 = d["bbox"]
    assert y0 >= H // 2 - grader.block and x1 <= W // 2 + grader.block
    assert d["relative_bias"] < -0.05 and d["location"] == "bottom-left"


def test_synthetic_missing_bounce_names_the_cause(synthetic):
    _, bounce_less, grader = synthetic
    g = grader.grade(as_png(spp_mean(bounce_less, 9)))
    assert g.verdict == "biased"
    assert g.cause and g.cause["name"] == "missing_bounce", g.summary
    assert "one bounce too few" in g.summary


def test_synthetic_twin_candidates_are_both_named_and_neither_blamed(synthetic):
    """Two candidates with one expected image (no_pdf and no_ns_area on a PNG that clips
    everywhere are such a pair): the submission fits both, and neither is named."""
    _, bounce_less, grader = synthetic
    one = grader.candidates[0]
    twin = Candidate("twin", "the same image", one.expected, one.replicates)
    pair = Grader(grader.reference, grader.calibration, alpha=ALPHA, candidates=[one, twin])
    g = pair.grade(as_png(spp_mean(bounce_less, 9)))
    assert g.verdict == "biased"
    assert g.cause and g.cause["name"] not in ("missing_bounce", "twin"), g.summary
    assert sorted(g.cause["also"]) == ["missing_bounce", "twin"], g.cause
    assert "fit about equally" in g.summary


def test_synthetic_noisier_submission_is_not_called_biased(synthetic):
    """A render at a quarter of the spp has 4× the variance; the grader sees it (noise
    ratio), allows for it, and does not call it biased."""
    mu, _, grader = synthetic
    gs = [grader.grade(as_png(spp_mean(mu, 40 + s, spp=SPP // 4))) for s in range(10)]
    assert all(g.verdict != "biased" for g in gs)
    assert all(3.0 < g.noise_ratio < 5.5 for g in gs)
    assert "noisier" in gs[0].summary


def test_synthetic_too_noisy_cannot_tell():
    mu = truth() * 0.05
    spp, rel_var = 1, 30.0
    grader = Grader(reference_of(mu, rel_var=rel_var), calibration_of(mu, spp=spp,
                                                                      rel_var=rel_var))
    g = grader.grade(as_png(spp_mean(mu, 3, spp=spp, rel_var=rel_var)))
    assert g.verdict == "cannot tell", g.summary
    assert g.reason.startswith("too noisy")
    assert exit_code([g]) == 3


def test_censoring_near_the_clip_is_not_judged_on_unclipped_pixels():
    """Noisy pixels around the clip level: about a third of a correct render's codes are 255.
    Judged on its unclipped pixels alone it would look far too dark; the grader keeps the
    clipped ones as lower bounds and calls correct renders consistent."""
    mu = np.full((H, W, 3), 0.6)
    rel_var = 8.0
    grader = Grader(reference_of(mu, rel_var=rel_var), calibration_of(mu, rel_var=rel_var))
    naive, verdicts, clipped = [], [], []
    for s in range(30):
        img = spp_mean(mu, 100 + s, rel_var=rel_var)
        sub = as_png(img)
        unclipped = sub.display[..., 1] < 255
        naive.append(img[..., 1][unclipped].mean() / 0.6 - 1)
        clipped.append(1 - unclipped.mean())
        verdicts.append(grader.grade(sub).verdict)
    assert 0.2 < np.mean(clipped) < 0.5
    assert np.mean(naive) < -0.05          # the trap is real: −5% or worse
    assert sum(v == "biased" for v in verdicts) <= fa_bound(30)
    # and a real bias there is still found, through the clip probability
    g = grader.grade(as_png(spp_mean(mu, 7, rel_var=rel_var) * 0.9))
    assert g.verdict == "biased", g.summary
    whole = g.family.pooled_by_name("whole")
    assert abs(whole.scale + 0.1) < 4 * whole.scale_se      # the radiance scale, to 1st order
    # every block clips at times: no radiance bias, and the clipped image's is smaller
    assert whole.radiance_pixels == 0 and -0.1 < whole.estimate < 0
    assert "in the clipped image" in g.summary


def near_clip() -> np.ndarray:
    """A ramp from a quarter of the clip level to above it (THRESHOLDS[255] ≈ 0.707)."""
    base = 0.25 + 0.75 * np.mgrid[0:H, 0:W][1] / W
    return np.stack([base, 0.9 * base, 0.8 * base], axis=-1)


@pytest.fixture(scope="module")
def clip_grader():
    mu = near_clip()
    return mu, Grader(reference_of(mu, rel_var=4.0), calibration_of(mu, rel_var=4.0))


def test_noisier_submission_near_the_clip_is_consistent_and_a_darker_one_biased(clip_grader):
    """Half the spp: E[min(X, clip)] is lower at twice the noise, so judged against our
    noise a correct render reads several percent too dark (the trap, shown first).  The
    null rebuilt at the submission's noise (NullModel.widened) calls it consistent, and
    still finds the same render 5% darker (40 of 40 on seeds 9200–9239; 3% darker 32 of
    40: the variance carries ρ̂'s own error, which near the clip moves E[g])."""
    mu, grader = clip_grader
    subs = [as_png(spp_mean(mu, 7100 + s, spp=SPP // 2, rel_var=4.0)) for s in range(20)]
    ours = grader.null("png")
    trap = (subs[0].values - ours.expected)[..., 3].sum() / ours.expected[..., 3].sum()
    assert trap < -0.03
    grades = [grader.grade(sub) for sub in subs]
    assert sum(g.verdict == "biased" for g in grades) <= fa_bound(len(grades))
    assert all(1.5 < g.noise_ratio < 2.7 for g in grades), [g.noise_ratio for g in grades]
    assert set(grades[0].noise_ratios) == {"whole", "lit", "shadowed"}
    for s in range(3):
        g = grader.grade(as_png(0.95 * spp_mean(mu, 7200 + s, spp=SPP // 2, rel_var=4.0)))
        assert g.verdict == "biased", g.summary


def test_noise_ratio_error_near_the_clip_holds_alpha(clip_grader):
    """A quarter of the spp near the clip: E[g] of the widened null depends on ρ̂, and the
    ramp's clipped half has no block to measure it on without clipping.  Measured on it
    (where ρ̂ reads low, 3.4 for 4) and with ρ̂'s error left out of the variance, 13 of
    these 60 correct renders read biased (40 of 120 on seeds 9000–9119); with the whole
    image's unclipped estimate and its error carried (Grader._noise, _rho_term) 1 of 60
    (5 of 120).  Such renders are mostly `cannot tell`: at 4× our noise a 5% scale is not
    found with 90% probability."""
    mu, grader = clip_grader
    grades = [grader.grade(as_png(spp_mean(mu, 2600 + s, spp=SPP // 4, rel_var=4.0)))
              for s in range(60)]
    assert sum(g.verdict == "biased" for g in grades) <= fa_bound(len(grades))
    assert all(2.5 < g.noise_ratio < 5.5 for g in grades), [g.noise_ratio for g in grades]


def test_scaled_image_near_the_clip_reports_its_radiance_bias(clip_grader):
    """×1.3 near the clip: the clipped image's bias is smaller (a clipped pixel cannot show
    it); the radiance bias, on the blocks a correct render never clips, is the 30%, and
    each figure is labelled with its basis."""
    mu, grader = clip_grader
    g = grader.grade(as_png(1.3 * spp_mean(mu, 7300, rel_var=4.0)))
    assert g.verdict == "biased"
    whole = g.family.pooled_by_name("whole")
    assert 0 < whole.radiance_pixels < whole.pixels
    assert abs(whole.radiance - 0.3) < 4 * whole.radiance_se, g.summary
    assert whole.estimate < whole.radiance - 4 * whole.se
    assert "too bright in radiance" in g.summary and "the clipped image" in g.summary
    d = g.to_dict()["regions"]["whole"]
    assert d["radiance_bias"] == whole.radiance and d["relative_bias"] == whole.estimate


def test_all_black_one_bit_png_is_never_beyond_minus_100_percent(clip_grader, tmp_path):
    """A student's all-black PNG as lodepng writes it (1-bit greyscale): every bias it is
    given is ≥ −100%, on either basis, though the first-order scale fit reads below it."""
    _, grader = clip_grader
    path = tmp_path / "black.png"
    Image.fromarray(np.zeros((H, W), dtype=bool)).save(path)
    assert Image.open(path).mode == "1"
    g = grader.grade(read_submission(path, W, H))
    assert g.verdict == "biased"
    assert g.family.pooled_by_name("whole").scale < -1.0      # the old figure's basis
    d = g.to_dict()
    for reg in [*d["regions"].values(), d["differs"]]:
        assert reg["relative_bias"] >= -1.0, reg
        assert reg["radiance_bias"] is None or reg["radiance_bias"] >= -1.0, reg
    shown = [float(x) for x in re.findall(r"(\d+\.\d)% too dark", g.summary)]
    assert shown and max(shown) <= 100.0, g.summary


def test_detectable_bias_is_found_with_the_stated_probability(synthetic):
    """The stated figure is the 90%-power point of a uniform global scale: submissions that
    much darker (seeds used nowhere else) are found at least that often, up to binomial
    slack (docs/design.md gives the measured rate, and the old 50% point's)."""
    mu, _, grader = synthetic
    g0 = grader.grade(as_png(spp_mean(mu, 7400)))
    d = g0.to_dict()
    assert d["min_detectable_power"] == 0.9 and "uniform global scale" in d[
        "min_detectable_kind"]
    assert "detected with 90% probability" in g0.summary
    n = 20
    found = sum(grader.grade(as_png(spp_mean(mu, 7500 + s) * (1 - g0.min_detectable))).verdict
                == "biased" for s in range(n))
    print(f"detectable bias {g0.min_detectable:.2%}: found {found} of {n}")
    assert found >= sps.binom.ppf(1e-3, n, 0.9)


def test_fully_clipped_image_cannot_tell_too_clipped():
    mu = truth() * 30.0                                  # everything far above the clip
    grader = Grader(reference_of(mu), calibration_of(mu))
    g = grader.grade(as_png(spp_mean(mu, 4)))
    assert g.verdict == "cannot tell", g.summary
    assert g.reason.startswith("too clipped")
    assert g.censored_share > 0.9


def test_quantization_floor_keeps_nearly_deterministic_images_consistent():
    """Noise far below one code: K replicates mostly land in one code per pixel; without the
    w²/12 floor a neighbouring code would reject."""
    mu = truth()
    rel_var = 1e-5
    grader = Grader(reference_of(mu, rel_var=rel_var), calibration_of(mu, rel_var=rel_var))
    verdicts = [grader.grade(as_png(spp_mean(mu, 200 + s, rel_var=rel_var))).verdict
                for s in range(20)]
    assert verdicts.count("biased") <= fa_bound(20)
    g = grader.grade(as_png(spp_mean(mu, 3, rel_var=rel_var) * 0.97))
    assert g.verdict == "biased"


def test_fast_encoding_is_the_cs184_encoding():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.exponential(0.2, 20_000), THRESHOLDS[1:256],
                        np.nextafter(THRESHOLDS[1:256], 0), [0.0, -1.0, np.inf, 1e30]])
    fbuf = np.zeros(1)
    codes = [moments._code(v, moments._LUT, fbuf, fbuf.view(np.int64)) for v in x]
    np.testing.assert_array_equal(codes, encode_cs184(x))


@pytest.mark.parametrize("encoding", ["png", "exr"])
@pytest.mark.parametrize("widened", [False, True])
def test_fused_replicate_sums_are_the_array_expressions(encoding, widened):
    """harness.grade.moments computes, per pixel, what these numpy expressions do over the
    K replicates, in the same order, so to the last bit."""
    rng = np.random.default_rng(2)
    k, h, w = 16, 12, 10
    reps = (rng.gamma(2.0, 0.4, (1, h, w, 3)) * rng.gamma(4, 0.25, (k, h, w, 3))
            ).astype(np.float32)
    reps[:, :3, :3] = 3.0
    reps[0, 0, 0, 0] = 0.5
    widen = 1 + 2 * rng.random((h, w, 3)) if widened else None
    x = reps.astype(np.float64)
    if widened:
        xbar = x.mean(0)
        x = xbar + widen * (x - xbar)
    png = encoding == "png"
    if png:
        codes = encode_cs184(np.maximum(np.nan_to_num(x), 0.0))
        g = CODE_VALUE[codes] if not widened else np.where(x < 0, x, CODE_VALUE[codes])
        unclipped = codes < 255
    else:
        codes = np.zeros(x.shape, np.uint8)
        g = x.astype(np.float32).astype(np.float64)
        unclipped = np.ones(x.shape, bool)
    mean, m, clip_prob, quant, var, always = moments.replicate_sums(
        reps, widen, png, CODE_VALUE, CODE_WIDTH2)
    for got, want in ((mean, x.mean(0)), (m, (x * unclipped).mean(0)),
                      (clip_prob, 1.0 - unclipped.mean(0)), (var, x.var(0, ddof=1)),
                      (always, ~unclipped.any(0))):
        np.testing.assert_array_equal(got, want)
    if png:
        np.testing.assert_array_equal(quant, CODE_WIDTH2[codes].mean(0))
    slope = rng.random((h, w, 3))
    wts = np.array([0.2126, 0.7152, 0.0722])
    gy = sum(wts[c] * g[..., c] for c in range(3))
    xsy = sum(wts[c] * slope[..., c] * x[..., c] for c in range(3))
    gs = np.concatenate([g, gy[..., None]], axis=-1)
    xs = np.concatenate([x * slope, xsy[..., None]], axis=-1)
    gm, gv, third, var_cal = moments.replicate_stats(reps, widen, png, CODE_VALUE, slope, wts)
    dev = gs - gs.mean(0)
    np.testing.assert_array_equal(gm, gs.mean(0))
    np.testing.assert_array_equal(gv, (dev * dev).sum(0) / (k - 1))
    np.testing.assert_array_equal(third, (dev * dev * dev).sum(0) * (k / ((k - 1) * (k - 2))))
    np.testing.assert_array_equal(var_cal, (gs - xs).var(0, ddof=1) / k)


def test_null_model_interval_values_and_floor():
    """A code stands for the midpoint of its radiance interval (255: its lower bound); a
    deterministic pixel gets exactly the uniform quantization variance w²/12."""
    x = np.full((4, 2, 2, 3), 0.2)
    null = null_model(x, np.full((2, 2, 3), 0.2), np.zeros((2, 2, 3)), 100, "png")
    c = int(encode_cs184(np.array([0.2]))[0])
    lo, hi = THRESHOLDS[c], THRESHOLDS[c + 1]
    assert lo <= 0.2 < hi
    assert np.allclose(null.expected[..., 0], (lo + hi) / 2)
    total = sum(t.var[..., 0] for t in null.terms)
    assert np.allclose(total, (hi - lo) ** 2 / 12)
    assert code_values(np.array([255], np.uint8))[0] == THRESHOLDS[255]
    clipped = null_model(x * 10, np.full((2, 2, 3), 2.0), np.zeros((2, 2, 3)), 100, "png")
    assert np.all(clipped.sensitivity == 0)
    assert np.all(clipped.expected[..., :3] == THRESHOLDS[255])


def test_clipped_variance_is_the_censored_normals():
    rng = np.random.default_rng(11)
    for mu, sd in ((1.2, 0.2), (0.5, 0.3), (2.0, 0.5), (1.0, 1e-9)):
        x = np.minimum(rng.normal(mu, sd, 400_000), 1.0)
        assert np.isclose(clipped_variance(np.array(mu), np.array(sd * sd), 1.0), x.var(),
                          rtol=0.05, atol=1e-12)
    assert clipped_variance(np.array(2.0), np.array(0.0), 1.0) == 0.0


def test_a_block_of_always_clipped_pixels_is_not_tested_alone_but_a_black_light_is_seen():
    """A patch that every replicate clips fills one block: a correct submission that dips
    below the clip there once (a rare jump a correct render shows, K replicates do not) is
    not called biased, since that block is left out of the block tests
    (harness.grade.family.clip_dominated); the same patch gone black, a light missing, is
    still seen by the pooled tests, which keep those pixels."""
    mu = truth()
    mu[16:32, 16:32] = 2.0                    # one 16×16 block, bright far above the clip
    grader = Grader(reference_of(mu), calibration_of(mu), alpha=ALPHA, block=16)
    sub = spp_mean(mu, 4242)
    sub[20, 20] = 0.1                         # one deep dip below the clip (at 0.707)
    g = grader.grade(as_png(sub))
    assert g.family.clipped_blocks == 1 and g.verdict == "consistent", g.summary
    dark = sub.copy()
    dark[16:32, 16:32] = 0.0
    assert grader.grade(as_png(dark)).verdict == "biased"


def test_clipped_variance_bound_holds_for_any_law_and_is_reached():
    """σ²c²/(σ² + μ²) bounds Var[min(X, c)] for gamma, lognormal and skewed two-point laws
    on [0, ∞) with mean μ above c; with mass p = σ²/(σ² + μ²) at 0 (the rest above c),
    E[(c − X)₊²], the bound's step above the variance, reaches it (the variance is (1 − p)
    of it)."""
    rng = np.random.default_rng(11)
    c = 1.0
    for x in (rng.gamma(20.0, 0.06, 400_000), rng.lognormal(0.2, 0.3, 400_000),
              np.where(rng.random(400_000) < 0.02, 0.6, 1.3)):
        assert np.minimum(x, c).var() <= clipped_variance_bound(x.mean(), x.var(), c)
    mu, var = 1.2, 0.04
    p = var / (var + mu * mu)
    x = np.where(rng.random(2_000_000) < p, 0.0, mu / (1 - p))
    assert np.isclose((np.maximum(c - x, 0) ** 2).mean(), clipped_variance_bound(mu, var, c),
                      rtol=0.02)
    assert clipped_variance_bound(np.array(2.0), np.array(0.0), 1.0) == 0.0


def test_every_replicate_clipping_a_pixel_does_not_make_it_certain():
    """Where all K replicates clip, their code values have no spread, yet a correct render
    dips below the clip as often as its radiance's spread says: the submission term keeps
    that censored normal's variance (and Y at least its channels' fully correlated sum)."""
    rng = np.random.default_rng(3)
    x = np.repeat(1.2 + 0.3 * np.abs(rng.normal(size=(16, 2, 2, 1))), 3, axis=-1)
    null = null_model(x, np.full((2, 2, 3), 1.6), np.zeros((2, 2, 3)), 100, "png")
    assert np.all(null.clip_prob == 1.0)
    want = clipped_variance(x.mean(0), x.var(0, ddof=1), THRESHOLDS[255])
    assert np.allclose(null.terms[0].var[..., :3], want) and np.all(want > 0)
    assert np.allclose(null.terms[0].var[..., 3], want[..., 0])  # grey: Σw = 1
    dip = np.concatenate([x, np.full_like(x[:1], 0.5)])  # one replicate below the clip:
    some = null_model(dip, np.full((2, 2, 3), 1.6), np.zeros((2, 2, 3)), 100, "png")
    g = code_values(encode_cs184(dip[..., 0]))            # the spread is then the codes'
    assert np.all(some.clip_prob < 1.0)
    assert np.allclose(some.terms[0].var[..., 0], g.var(0, ddof=1))


# ----------------------------------------------------------------------------- PNG forms

def _png_forms(tmp_path, codes_rgb: np.ndarray) -> dict:
    grey = codes_rgb[..., 0]
    assert (codes_rgb == grey[..., None]).all()
    paths = {}
    paths["rgb"] = tmp_path / "rgb.png"
    write_png8(paths["rgb"], codes_rgb)
    paths["grey"] = tmp_path / "grey.png"
    Image.fromarray(grey, mode="L").save(paths["grey"])
    paths["rgba"] = tmp_path / "rgba.png"
    rgba = np.concatenate([codes_rgb, np.full(grey.shape + (1,), 255, np.uint8)], axis=-1)
    Image.fromarray(rgba, mode="RGBA").save(paths["rgba"])
    paths["palette"] = tmp_path / "palette.png"
    pal = Image.fromarray(grey, mode="P")
    pal.putpalette(np.repeat(np.arange(256, dtype=np.uint8), 3).tolist())
    pal.save(paths["palette"])
    paths["grey16"] = tmp_path / "grey16.png"
    Image.fromarray(grey.astype(np.uint16) * 257).save(paths["grey16"])
    return paths


def test_png_colour_types_grade_the_same(tmp_path):
    mu = truth("grey")
    grader = Grader(reference_of(mu), calibration_of(mu))
    codes = encode_cs184(spp_mean(mu, 11))
    paths = _png_forms(tmp_path, codes)
    modes = {k: Image.open(p).mode for k, p in paths.items()}
    assert modes == {"rgb": "RGB", "grey": "L", "rgba": "RGBA", "palette": "P",
                     "grey16": "I;16"}
    grades = {k: grader.grade(read_submission(p, W, H)) for k, p in paths.items()}
    first = grades["rgb"]
    for k, g in grades.items():
        assert g.verdict == first.verdict and g.p_value == first.p_value, k


# ----------------------------------------------------------------------------- bad inputs

SCENE = "scenes/cornell_empty.dae"


def _cli(argv, capsys):
    rc = run_cli(main, argv)
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


def test_wrong_size_and_non_images_exit_2_with_one_line(tmp_path, capsys):
    big = tmp_path / "big.png"
    write_png(big, np.zeros((20, 30, 3)))
    text = tmp_path / "notes.png"
    text.write_text("not an image\n")
    exr = tmp_path / "small.exr"
    from renderer.imageio import write_exr
    write_exr(exr, np.zeros((5, 5, 3), np.float32))
    cfg = f"-s 4 -m 1 -r {W} {H}"
    for bad, words in ((big, "30×20"), (text, "not an image"), (exr, "5×5"),
                       (tmp_path / "missing.png", "no such file")):
        rc, err = _cli(["--scene", SCENE, "--config", cfg, str(bad)], capsys)
        assert rc == 2 and len(err) == 1, err
        assert words in err[0] and str(bad) in err[0]
    rc, err = _cli(["--scene", SCENE, "--config", "-s 4 --bogus", str(big)], capsys)
    assert rc == 2 and len(err) == 1
    rc, err = _cli([str(big)], capsys)
    assert rc == 2 and "--scene" in err[0]


def test_manifests_csv_and_toml(tmp_path):
    (tmp_path / "subs").mkdir()
    (tmp_path / "m.csv").write_text("file,scene,config,student\n"
                                    "subs/a.png,scene.dae,-s 4 -r 64 48,s1\n"
                                    "subs/b.exr,,,\n")
    specs = read_manifest(tmp_path / "m.csv", "other.dae", "-s 8")
    assert specs[0].file == tmp_path / "subs" / "a.png"
    assert specs[0].scene == tmp_path / "scene.dae" and specs[0].student == "s1"
    assert str(specs[1].scene) == "other.dae" and specs[1].config == "-s 8"
    (tmp_path / "m.toml").write_text('[[submission]]\nfile = "a.png"\nscene = "s.dae"\n'
                                     'config = "-s 4"\nstudent = "x"\n')
    (spec,) = read_manifest(tmp_path / "m.toml", None, None)
    assert spec.file == tmp_path / "a.png" and spec.config == "-s 4"
    (tmp_path / "bad.csv").write_text("name\nfoo\n")
    from renderer.errors import UserError
    with pytest.raises(UserError, match="'file' column"):
        read_manifest(tmp_path / "bad.csv", None, None)
    with pytest.raises(UserError, match="scene and a config"):
        read_manifest(tmp_path / "m.csv", None, None)


# ----------------------------------------------------------------------------- outputs

def test_hostile_names_are_text_and_outputs_stay_inside(tmp_path):
    mu = truth()
    grader = Grader(reference_of(mu), calibration_of(mu))
    group = Group(tmp_path / "scene.dae", grader.config, grader, {})
    hostile = tmp_path / "in" / "<img src=x onerror=alert(1)>.png"
    dotted = tmp_path / "in" / "..%2F..%2Fevil.png"
    entries = [(Spec(hostile, group.scene_path, str(grader.config), "<b>=1+1</b>"),
                grader.grade(as_png(spp_mean(mu, 1), hostile)), 0),
               (Spec(dotted, group.scene_path, str(grader.config), "=HYPERLINK(1)"),
                grader.grade(as_png(spp_mean(mu, 2) * 0.9, dotted)), 0)]
    out = tmp_path / "out"
    before = {p for p in tmp_path.rglob("*")}
    write_report(out, [(spec, {"physical": (g, gid)}) for spec, g, gid in entries], [group],
                 "physical")
    created = {p for p in tmp_path.rglob("*")} - before
    assert created and all(out in p.parents or p == out for p in created)
    html = (out / "index.html").read_text()
    assert "<img src=x" not in html and "onerror=alert(1)>" not in html
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    assert "<b>=1+1</b>" not in html
    names = sorted(p.name for p in (out / "images").iterdir())
    assert all(set(n) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                             "0123456789_-.") for n in names)
    assert safe_name(1, hostile) == "001-img_src_x_onerror_alert_1"
    data = json.loads((out / "grades.json").read_text())
    assert [s["grade"]["verdict"] for s in data["submissions"]] == ["consistent", "biased"]
    rows = list(csv.DictReader(io.StringIO((out / "grades.csv").read_text())))
    assert rows[1]["student"].startswith("'=")        # no spreadsheet formula
    assert rows[1]["verdict"] == "biased" and float(rows[1]["relative_bias"]) < -0.05


# ----------------------------------------------------------------------------- cache

def test_calibration_is_cached_and_keyed(tmp_path):
    from renderer.collada import load

    scene = load(SCENE)
    cfg = Config(spp=2, max_depth=1, width=8, height=6)
    calls = []

    def fake(c: Config) -> np.ndarray:
        calls.append(c.seed)
        return np.full((6, 8, 3), 0.1 + c.seed % 7)

    a = calibrate(scene, cfg, k=3, cache_dir=tmp_path, render_fn=fake)
    assert a.cache == "miss" and len(calls) == 3 and len(set(calls)) == 3
    b = calibrate(scene, cfg.with_(seed=5, threads=1), k=3, cache_dir=tmp_path,
                  render_fn=fake)
    assert b.cache == "hit" and len(calls) == 3
    np.testing.assert_array_equal(a.replicates, b.replicates)
    assert calibration_key(scene, cfg, a.seeds) != calibration_key(
        scene, cfg.with_(spp=4), a.seeds)
    c = calibrate(scene, cfg, k=4, cache_dir=tmp_path, render_fn=fake)
    assert c.cache == "miss" and c.k == 4
    files = list((tmp_path / "calibration").iterdir())
    assert len(files) == 2 and all(f.suffix == ".npz" for f in files)


# ----------------------------------------------------------------------------- real renders
#
# Real scenes at 64×48: the reference is Mitsuba's (cached in a temporary folder for this
# module), the calibration K = 16 renders of ours, the submissions our renders with other
# seeds, written as the CS184 binary writes them (renderer.imageio.write_png, watermark in).

CONFIG = f"-s 16 -l 4 -m 2 -r {W} {H}"
SEEDS = range(1, 21)


def _grading_scenes() -> list:
    from conftest import CS184_DIR

    from scenes.make_scenes import bundled_scenes

    out = [pytest.param(p, id=p.stem) for p in bundled_scenes()]
    for name in ("CBspheres_lambertian", "CBbunny"):
        path = CS184_DIR / "sky" / f"{name}.dae"
        out.append(pytest.param(path, id=name, marks=pytest.mark.skipif(
            not path.is_file(), reason=f"CS184 course scene {path} not found")))
    return out


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """build_group per (scene, config), computed once for the module."""
    pytest.importorskip("mitsuba", reason="Mitsuba 3 is needed for the reference")
    from harness.grade import build_group

    cache = tmp_path_factory.mktemp("grade-cache")
    groups = {}

    def get(path, config: str = CONFIG):
        key = (str(path), config)
        if key not in groups:
            groups[key] = build_group(path, Config.parse(config), k=16, ref_spp=None,
                                      cache_dir=cache, refresh=False, alpha=ALPHA,
                                      block=None, resolution=0.05)
        return groups[key]
    return get


def _ours(path, config: Config, seed: int) -> np.ndarray:
    from renderer.collada import load
    from renderer.render import render

    return render(load(path), config.with_(seed=seed)).mean


def _submit(tmp_path, radiance: np.ndarray, name: str) -> Submission:
    path = tmp_path / f"{name}.png"
    write_png(path, radiance)
    return read_submission(path, W, H)


@pytest.mark.slow
@pytest.mark.parametrize("path", _grading_scenes())
def test_correct_renders_are_consistent_at_the_stated_rate(path, real, tmp_path):
    from renderer.accel import build_accel
    from renderer.collada import load
    from renderer.render import render

    group = real(path)
    scene = load(path)
    acc = build_accel(scene)
    verdicts = []
    for seed in SEEDS:
        img = render(scene, group.config.with_(seed=seed), accel=acc).mean
        verdicts.append(group.grader.grade(_submit(tmp_path, img, f"s{seed}")).verdict)
    counts = {v: verdicts.count(v) for v in ("consistent", "biased", "cannot tell")}
    print(f"{path.stem} {group.config}: {counts} over {len(verdicts)} seeds "
          f"(bound {fa_bound(len(verdicts))} false alarms; set-up {group.seconds})")
    assert counts["biased"] <= fa_bound(len(verdicts)), counts


def _lit_scene():
    from conftest import CS184_DIR

    path = CS184_DIR / "sky" / "CBspheres_lambertian.dae"
    if not path.is_file():
        pytest.skip(f"CS184 course scene {path} not found")
    return path


@pytest.mark.slow
def test_three_percent_darker_render_is_biased_and_located(real, tmp_path):
    path = _lit_scene()
    group = real(path)
    g = group.grader.grade(_submit(tmp_path, 0.97 * _ours(path, group.config, 3), "dark"))
    assert g.verdict == "biased", g.summary
    whole = g.family.pooled_by_name("whole")
    assert abs(whole.estimate + 0.03) < 4 * whole.se, g.summary
    assert "too dark" in g.summary
    assert g.cause and g.cause["name"] == "global_scale", g.summary


@pytest.mark.slow
def test_adaptive_submission_is_consistent_and_a_darker_one_biased(real, tmp_path):
    """An adaptive render (-a 64 0.05, the stopping rule's bias in its pixel means) graded
    against a centre that includes that bias: correct renders consistent, 3% darker biased."""
    from scenes.make_scenes import SCENES_DIR

    path = SCENES_DIR / "point_lit.dae"
    group = real(path, f"-s 128 -a 64 0.05 -l 1 -m 2 -r {W} {H}")
    assert group.grader.stopping is not None
    verdicts = [group.grader.grade(_submit(tmp_path, _ours(path, group.config, s), f"a{s}"))
                .verdict for s in (21, 22, 23, 24)]
    assert verdicts.count("biased") <= fa_bound(len(verdicts)), verdicts
    assert verdicts.count("consistent") >= 3, verdicts
    g = group.grader.grade(_submit(tmp_path, 0.97 * _ours(path, group.config, 25), "dark"))
    assert g.verdict == "biased", g.summary
    assert g.cause and g.cause["name"] == "global_scale", g.summary


@pytest.mark.slow
def test_one_bounce_too_few_is_biased_and_named(real, tmp_path):
    path = _lit_scene()
    group = real(path)
    img = _ours(path, group.config.with_(max_depth=group.config.max_depth - 1), 4)
    g = group.grader.grade(_submit(tmp_path, img, "bounce"))
    assert g.verdict == "biased", g.summary
    assert g.family.pooled_by_name("shadowed").estimate < 0
    assert g.cause and g.cause["name"] == "depth_minus_one", g.summary
    assert "one bounce too few" in g.summary


@pytest.mark.slow
def test_missing_cosine_is_biased_and_located(real, tmp_path):
    """tests/bias_injection.direct_without_cosine: the homework's direct lighting without
    cos θ at the receiver (numpy, one light sample per area light), graded against the
    direct-lighting config it imitates.  Grazing light comes out too bright."""
    from bias_injection import direct_without_cosine

    from renderer.accel import build_accel
    from renderer.collada import load

    path = _lit_scene()
    config = f"-s 16 -l 1 -m 1 -r {W} {H}"
    group = real(path, config)
    scene = load(path)
    img = direct_without_cosine(scene, Config.parse(config).with_(seed=5),
                                build_accel(scene)).mean
    g = group.grader.grade(_submit(tmp_path, img, "nocos"))
    assert g.verdict == "biased", g.summary
    d = g.to_dict()["differs"]
    assert d is not None and d["relative_bias"] > 0, g.summary


@pytest.mark.slow
def test_batch_cli_end_to_end(real, tmp_path, capsys):
    """A manifest of correct (PNG and EXR), darker, and one-bounce-short hostile-named
    submissions through the CLI: exit 1, verdicts in grades.json, the name escaped, and 50
    submissions timed after set-up."""
    path = _lit_scene()
    group = real(path)
    cache = group.grader.reference.stats["cache_file"]
    cache_dir = Path(cache).parent
    subs = tmp_path / "subs"
    subs.mkdir()
    cfg = group.config
    write_png(subs / "good.png", _ours(path, cfg, 7))
    write_png(subs / "dark.png", 0.97 * _ours(path, cfg, 8))
    write_png(subs / "<img src=x onerror=alert(1)>.png",
              _ours(path, cfg.with_(max_depth=cfg.max_depth - 1), 9))
    from renderer.imageio import write_exr

    write_exr(subs / "good.exr", _ours(path, cfg, 10).astype(np.float32))
    rows = ["file,scene,config,student", f"subs/good.png,{path},{CONFIG},a1",
            f"subs/dark.png,{path},{CONFIG},a2",
            f"subs/<img src=x onerror=alert(1)>.png,{path},{CONFIG},a3",
            f"subs/good.exr,{path},{CONFIG},a4"]
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    rc = run_cli(main, ["--manifest", str(tmp_path / "m.csv"), "--out", str(out),
                        "--cache-dir", str(cache_dir), "--truth", "physical"])
    captured = capsys.readouterr()
    assert rc == 1, captured.err
    data = json.loads((out / "grades.json").read_text())
    assert [s["grade"]["verdict"] for s in data["submissions"]] == [
        "consistent", "biased", "biased", "consistent"]
    html = (out / "index.html").read_text()
    assert "<img src=x" not in html and "&lt;img src=x onerror=alert(1)&gt;" in html
    assert {p.name for p in tmp_path.iterdir()} == {"subs", "m.csv", "out"}

    # 50 submissions of one scene/config, after the reference and calibration are cached.
    for i in range(50):
        (subs / f"copy{i:02d}.png").write_bytes((subs / "good.png").read_bytes())
    t0 = time.perf_counter()
    rc = run_cli(main, ["--scene", str(path), "--config", CONFIG, "--cache-dir",
                        str(cache_dir), "--out", str(tmp_path / "out50"), "--truth", "physical",
                        *[str(subs / f"copy{i:02d}.png") for i in range(50)]])
    seconds = time.perf_counter() - t0
    print(f"50 submissions ({W}×{H}) graded in {seconds:.1f} s with everything cached")
    assert rc == 0
