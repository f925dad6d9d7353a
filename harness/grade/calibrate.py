"""The null distribution of a submitted render: what a *correct* image at the submission's
config looks like, including the noise at its spp and what the 8-bit PNG encoding does.

A submission is one image; it carries no variance of its own.  `calibrate` renders the
submission's config K times with our renderer and independent seeds (cached on disk, keyed by
the scene's content, the config, K, the seeds and the renderer's source), and `null_model`
turns those replicates into, per pixel and channel (R, G, B and their Rec. 709-weighted sum Y):
the null expectation of the submission's value g, the variance terms of g − E[g] (each a
`harness.stats.VarianceTerm` for `block_test`), and the sensitivity m = dE[g]/dλ to a global
radiance scale λ, so that Σ (g − E[g]) / Σ m over a region estimates a uniform scale to first
order (clipped pixels carry no information about the scale and do not dilute it): the unit
the grader's power is stated in.  The biases it reports are relative to Σ E[g], one basis
for numerator and denominator (harness.grade.family.Pooled).

The value g of a pixel is radiance.  A PNG code c is exactly the radiance interval
[THRESHOLDS[c], THRESHOLDS[c+1]) (renderer.imageio): g is its midpoint, with the
quantization variance w²/12 of a value spread uniformly over its width w; the clipped code 255
is its lower bound THRESHOLDS[255] (censored).  An EXR's g is its float32 radiance.  The test
stays in radiance, not on the tone scale, on purpose: E[g] on a concave tone scale depends on
the noise level (Jensen), so a correct but noisier render (another estimator, other sampling
choices) would read as "darker"; in radiance only clipping does that, and the replicates know
how often a correct render clips.

Censoring: a clipped pixel is THRESHOLDS[255] in the submission and in every replicate that
clips there, so the null expectation knows how often a correct render clips and a block is
judged on all its pixels, clipped ones included, never on its unclipped ones alone.  The
sensitivity m = E[X·[X unclipped]] is zero where a correct render always clips: such pixels
carry no information about a bias, add nothing to Σ m, and a region made of them has no power
(the grader then says `cannot tell`, too clipped).

Ground truth is Mitsuba's: the replicates supply the *shape* of the noise at this spp, the
reference (Mitsuba) mean μ_ref its *centre*.  Per pixel, with X_k the replicates, X̄ their mean,

    E[g] ≈ mean_k g(X_k) + s·(μ_ref − X̄),   s = Σ m / Σ X̄ over the pixel's block,

a first-order move of the replicates' own E[g] from our mean to the reference's (s is the
slope of E[g] in the radiance; pooled over the block so that it does not co-vary with the
pixel's own X̄).  The estimate is unbiased for any such s when our renderer and the reference
agree in expectation; s only has to be about right to carry a real difference between the
two.  Moving the replicates themselves (rescaling each to mean μ_ref) would be wrong: pinning
K samples to a given mean shrinks their spread, and a concave g then gets a biased
expectation.

Variance of g(submission) − Ê[g], four independent terms:
1. the submission's own noise, Var[g(X)] over the replicates (dof K − 1);
2. the noise of the estimated expectation, Var[g(X) − s·X] / K (dof K − 1): the part of the
   replicates' mean that the correction s·(μ_ref − X̄) does not cancel;
3. the reference's noise propagated through s, s²·Var[μ_ref] (dof n_ref − 1);
4. a quantization floor (known, dof ∞): the submission's variance is never taken below w²/12,
   that of a value spread uniformly over its code interval of width w.  Without it a pixel
   whose noise is far below one code (a smooth, nearly deterministic region) would get zero
   variance from K replicates that all fell into one code, and a submission that falls into
   the neighbouring code — the same radiance to within rounding — would reject.
   Likewise where every replicate clips: their g are all THRESHOLDS[255] and term 1 is 0,
   yet a correct render dips below the clip as often as its radiance's spread says, and
   one such pixel rejected its block at z = −5.9 (a correct `double_emission` candidate
   in the mistakes bench, whose 16 replicates had all missed a dip about one render in a
   hundred shows).  There term 1 is taken no smaller than Var[min(X, clip)] for X normal
   with the replicates' radiance mean and variance (`clipped_variance`).  That normal's
   tail is far thinner than a correct render's dips (harness.grade.family.clip_dominated
   has the measurement), so a block whose clipped pixels could dip by more than its own
   noise is not tested on its own; elsewhere a dip is one small deviation among many.

A submission noisier than ours (fewer samples, another estimator) clips more often, so near
the clip its E[g] is lower, not only its variance higher: `NullModel.widened` rebuilds the
model from the replicates with each one's deviation from their mean widened to the
submission's noise (`widening`), and E[g], its variance and its skewness follow.  Measured
on a 64×48 ramp around the clip (tests/test_grade.py `near_clip`), of correct renders at our
spp 2/60 read as biased (seeds 7400–7459; α = 1%), at half our spp 0/60 (seeds 4200–4259),
at a quarter 1/60 (seeds 2600–2659; 13/60 before the grader took the ramp's clipped half's
ρ̂ from the blocks that never clip and carried that estimate's own error, which moves E[g],
in the variance: harness.grade `_rho_term`; on fresh seeds 9000–9119, 40/120 → 5/120).  The
widening keeps the shape of our noise, not the submission's (a mean of fewer samples is
more skewed), which shows where the test is sharper: the same ramp at 480×360 (seeds
9500–9509), correct renders at half our spp read as biased 10 of 10 times before ρ̂'s
error was carried and 0 of 10 after, at a quarter of our spp 10 and still 5 of 10.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.special import ndtr

from harness import caches, identity
from harness.compare import LUMINANCE_WEIGHTS
from harness.grade.moments import replicate_stats, replicate_sums
from harness.render_cache import worker_accel
from harness.stats import VarianceTerm, block_sum, upsample
from renderer.accel import build_accel
from renderer.config import Config
from renderer.imageio import THRESHOLDS
from renderer.render import pass_key, render_joint
from renderer.result import RenderResult
from renderer.scene import LIGHT_AREA, MAT_GLASS, MAT_MIRROR, MAT_REFRACTION, Scene
from renderer.semantics import COURSE, PHYSICAL

CALIBRATION_FORMAT = 2  # 2: checksummed entries (harness.caches), content-only identity
SEED_BASE = 0x5EED_0000   # replicate k uses seed SEED_BASE + k: far from the seeds people pick
DEFAULT_K = 16
CHANNELS = ("R", "G", "B", "Y")
ENCODINGS = ("png", "exr")
DELTA_MATERIALS = (MAT_MIRROR, MAT_GLASS, MAT_REFRACTION)

# The radiance a code stands for: the midpoint of its exact interval; the clipped code 255 is
# a lower bound only and stands for that bound (the null model knows how often it occurs).
CODE_VALUE = np.concatenate([(THRESHOLDS[:255] + THRESHOLDS[1:256]) / 2, [THRESHOLDS[255]]])
# Squared width of each code's interval; code 255 (unbounded) borrows its neighbour's.
_WIDTH = np.diff(THRESHOLDS[:256])
CODE_WIDTH2 = np.concatenate([_WIDTH**2, [_WIDTH[-1] ** 2]])

RenderFn = Callable[[Config], np.ndarray]   # config (with its seed) → (H,W,3) pixel means


def replicate_seeds(k: int, base: int = SEED_BASE) -> tuple[int, ...]:
    return tuple(base + i for i in range(k))


def calibration_key(scene: Scene, config: Config, seeds: tuple[int, ...]) -> str:
    cfg = config.key()
    cfg.pop("seed")
    return identity.key({"format": CALIBRATION_FORMAT, "scene": identity.scene_digest(scene),
                         "config": cfg, "seeds": list(seeds),
                         "renderer": identity.renderer_digest()})


@dataclass
class Calibration:
    """K independent renders of one config by our renderer: replicates (K,H,W,3) float32
    pixel means, the seeds they used, the render time and the cache key."""

    config: Config
    seeds: tuple[int, ...]
    replicates: np.ndarray
    seconds: float
    key: str
    cache: str = "miss"

    @property
    def k(self) -> int:
        return int(self.replicates.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.replicates.shape[1]), int(self.replicates.shape[2])


def calibrate(scene: Scene, config: Config, *, k: int = DEFAULT_K,
              cache_dir: str | Path = caches.REFERENCE, refresh: bool = False,
              accel=None, render_fn: RenderFn | None = None,
              seed_base: int = SEED_BASE) -> Calibration:
    """The K replicate renders of `config` (its seed is ignored), from the cache in
    `cache_dir/calibration/` when present.  render_fn replaces our renderer (tests)."""
    if k < 2:
        raise ValueError(f"calibration needs K >= 2 replicates, got {k}")
    if render_fn is None:
        return calibrate_jointly(scene, [config], k=k, cache_dir=cache_dir, refresh=refresh,
                                 accel=accel, seed_base=seed_base)[0]
    seeds = replicate_seeds(k, seed_base)
    key = calibration_key(scene, config, seeds)
    if (found := None if refresh else _cached(key, config, seeds, cache_dir)) is not None:
        return found
    t0 = time.perf_counter()
    reps = np.stack([np.asarray(render_fn(config.with_(seed=s)), dtype=np.float32)
                     for s in seeds])
    _say(k, [config], seconds := time.perf_counter() - t0)
    return _store(key, config, seeds, reps, seconds, cache_dir)


def calibrate_jointly(scene: Scene, configs: Sequence[Config], *, k: int = DEFAULT_K,
                      cache_dir: str | Path = caches.REFERENCE, refresh: bool = False,
                      accel=None, seed_base: int = SEED_BASE) -> list[Calibration]:
    """`calibrate` for each of `configs`, those not cached rendered together: the configs
    of one pass (renderer.render.pass_key: the same but for semantics and adaptive
    sampling) in one pass per seed (renderer.render.render_joint).  Each replicate is bit
    for bit what rendering its config alone gives, so each is cached under its own key,
    as `calibrate` would; grading against both truths, or an adaptive config with the
    fixed-spp replicates of its stopping bias, then costs about one calibration."""
    if k < 2:
        raise ValueError(f"calibration needs K >= 2 replicates, got {k}")
    seeds = replicate_seeds(k, seed_base)
    keys = [calibration_key(scene, c, seeds) for c in configs]
    done: dict[str, Calibration] = {}
    passes: dict[Config, dict[str, Config]] = {}  # pass → the configs it renders, by key
    for c, key in zip(configs, keys, strict=True):
        found = None if refresh or key in done else _cached(key, c, seeds, cache_dir)
        if found is not None:
            done[key] = found
        if key not in done:
            passes.setdefault(pass_key(c.with_(seed=0)), {}).setdefault(key, c)
    acc = accel if accel is not None or not passes else build_accel(scene)
    for members in passes.values():
        cfgs = list(members.values())
        t0 = time.perf_counter()
        reps = np.empty((len(cfgs), k, cfgs[0].height, cfgs[0].width, 3), np.float32)
        for j, s in enumerate(seeds):
            for m, r in enumerate(render_joint(scene, [c.with_(seed=s) for c in cfgs],
                                               accel=acc)):
                reps[m, j] = r.mean
        seconds = time.perf_counter() - t0
        for m, (key, c) in enumerate(members.items()):
            done[key] = _store(key, c, seeds, reps[m], seconds, cache_dir)
        _say(k, cfgs, seconds)
    return [done[key] for key in keys]


def _say(k: int, configs: Sequence[Config], seconds: float) -> None:
    what = " and ".join(map(str, configs))
    joint = " (one pass per seed)" if len(configs) > 1 else ""
    print(f"harness.grade.calibrate: {k} replicate renders of {what}{joint} in "
          f"{seconds:.1f} s", file=sys.stderr)


def _cached(key: str, config: Config, seeds: tuple[int, ...],
            cache_dir: str | Path) -> Calibration | None:
    entry = caches.read_npz(calibration_path(cache_dir, key), key)
    if entry is None or "replicates" not in entry[0]:
        return None
    arrays, meta = entry
    return Calibration(config, seeds, arrays["replicates"].astype(np.float32),
                       float(meta["seconds"]), key, cache="hit")


def _store(key: str, config: Config, seeds: tuple[int, ...], reps: np.ndarray,
           seconds: float, cache_dir: str | Path) -> Calibration:
    meta = {"key": key, "seconds": seconds, "config": str(config), "seeds": list(seeds)}
    caches.write_npz(calibration_path(cache_dir, key), {"replicates": reps}, meta,
                     compress=True)
    return Calibration(config, seeds, reps, seconds, key)


def shared_config(scene: Scene, config: Config) -> Config:
    """The config whose replicates calibrate `config`: itself, or for a fixed-spp physical
    config on a scene where the course's estimator is the same one — no area light and no
    emissive mesh (nothing the two truths light differently), no mirror or glass and at
    most one bounce (so the staff roulette never draws) — the course config, so that
    grading against both truths renders the replicates once."""
    same = (config.semantics == PHYSICAL and not config.adaptive
            and not scene.has_light(LIGHT_AREA) and not len(scene.emissive_material_ids())
            and config.max_depth <= 1
            and not np.isin(scene.materials.kind, DELTA_MATERIALS).any())
    return config.with_(semantics=COURSE) if same else config


def calibration_path(cache_dir: str | Path, key: str) -> Path:
    return caches.calibration_dir(Path(cache_dir)) / f"{key}.npz"


def calibration_task(scene: Scene, configs: list[Config], k: int, cache_dir: str) -> str:
    """The K replicate renders of configs of one pass into the cache (an executor task);
    returns their keys."""
    cals = calibrate_jointly(scene, configs, k=k, cache_dir=cache_dir,
                             accel=worker_accel(scene))
    return "+".join(c.key for c in cals)


@dataclass(frozen=True)
class Centre:
    """The expected image a correct submission converges to (H,W,3), with the variance of
    that estimate and its degrees of freedom: the Mitsuba reference's mean, plus for an
    adaptive config the stopping rule's bias (`stopping_bias`).  A PNG or EXR has no sample
    counts, so Wald's identity, which lets the gates test an adaptive render's sums against
    the fixed-spp reference, does not apply here: the expectation of an adaptive
    submission includes what its stopping rule does to a pixel's mean, and so must the
    centre it is judged against."""

    mean: np.ndarray
    var: np.ndarray
    dof: np.ndarray

    @classmethod
    def of_replicates(cls, replicates: np.ndarray) -> Centre:
        """The centre of a render known only from K replicates (K,H,W,3) of it: their mean,
        with the variance of a mean of K (dof K − 1).  Given to null_model with those same
        replicates, E[g] is then mean_k g(X_k) exactly (the move s·(centre − X̄) is zero),
        and its variance terms, Var[g − s·X]/K and s²·Var[X]/K, add up to Var[g]/K where
        nothing clips (g ≈ X, s = 1) and exceed it near the clip (there g − s·X falls as X
        rises, a negative covariance the sum leaves out): on the safe side.  Its K·spp
        samples make it a sharper centre than one extra render would."""
        x = np.asarray(replicates, dtype=np.float64)
        k = x.shape[0]
        return cls(x.mean(axis=0), x.var(axis=0, ddof=1) / k, np.full(x.shape[1:3], k - 1.0))

    @classmethod
    def of(cls, reference: RenderResult, stopping: Centre | None = None) -> Centre:
        dof = np.maximum(reference.count - 1, 1).astype(np.float64)
        if stopping is None:
            return cls(reference.mean, reference.mean_variance, dof)
        return cls(reference.mean + stopping.mean, reference.mean_variance + stopping.var,
                   np.minimum(dof, stopping.dof))


def stopping_bias(adaptive: Calibration, fixed: Calibration) -> Centre:
    """What the stopping rule adds to a pixel's mean, per pixel and channel: the mean over
    the K replicates of (adaptive − fixed) render with the same seeds.  Our renderer draws
    sample s of a pixel from the same counter in both (renderer.rng), so an adaptive render
    is the fixed one cut short, and the paired difference carries only the rule's effect:
    its variance is that of a mean of K differences (dof K − 1)."""
    if adaptive.seeds != fixed.seeds:
        raise ValueError("the stopping bias needs replicates with the same seeds")
    diff = adaptive.replicates.astype(np.float64) - fixed.replicates.astype(np.float64)
    k = diff.shape[0]
    var = diff.var(axis=0, ddof=1) / k
    return Centre(diff.mean(axis=0), var, np.full(diff.shape[1:3], float(k - 1)))


@dataclass
class NullModel:
    """Per pixel, channels (R, G, B, Y) on the last axis, in radiance: expected, the null
    E[g]; sensitivity m, dE[g]/dλ under a global radiance scale λ; uncensored, what m would
    be if nothing clipped; slope s (H,W,3) of E[g] in the centre radiance; terms, the
    variance terms of g − expected (submission, calibration, centre, quantization floor);
    third, the third cumulant of a submission's g (its k-statistic over the replicates:
    path-tracing noise is right-skewed, see harness.grade); clip_prob (H,W,3), how often a
    correct render clips there; radiance_var (H,W,3), the replicates' radiance variance (of
    X, before the clip); centre (H,W,3), the reference radiance, known with variance
    centre_var and dof centre_dof; replicates and block, what it was built from (shared, not
    copied), so that `widened` can rebuild it at a submission's noise."""

    encoding: str
    expected: np.ndarray
    sensitivity: np.ndarray
    uncensored: np.ndarray
    slope: np.ndarray
    terms: list[VarianceTerm]
    third: np.ndarray
    clip_prob: np.ndarray
    radiance_var: np.ndarray
    centre: np.ndarray
    centre_var: np.ndarray
    centre_dof: np.ndarray | float
    replicates: np.ndarray = field(repr=False)
    block: int = 8

    def recentred(self, centre: np.ndarray, centre_var: np.ndarray,
                  centre_dof: np.ndarray | float) -> NullModel:
        """The same noise around another expected image (ground truth times a scale: the
        grader's fallback fit), moved to first order: E[g] + s·(centre' − centre), with the
        new centre's own variance in place of the reference's.  It keeps this model's
        clipping, so it is only right for a small move: a known mistake, which may be far
        brighter, gets a null model of its own replicates (harness.grade.mistakes)."""
        shift = with_luminance(self.slope * (np.asarray(centre, np.float64) - self.centre))
        terms = list(self.terms)
        terms[2] = _centre_term(self.slope, centre_var, centre_dof)
        return replace(self, expected=self.expected + shift, terms=terms,
                       centre=np.asarray(centre, np.float64), centre_var=centre_var,
                       centre_dof=centre_dof)

    def widened(self, noise: np.ndarray) -> NullModel:
        """The same null hypothesis for a submission whose own noise variance is `noise`
        (H,W,4, ≥ 1) times a correct render's at this config (fewer samples, another
        estimator): rebuilt from the replicates widened to that noise (see `null_model`),
        so that near the clip E[g], which depends on the noise level, and its variance
        follow the submission's noise, not ours."""
        return null_model(self.replicates, self.centre, self.centre_var, self.centre_dof,
                          self.encoding, self.block, noise=noise)


def with_luminance(x: np.ndarray) -> np.ndarray:
    """(..., 3) → (..., 4): R, G, B and their Rec. 709-weighted sum Y."""
    x = np.asarray(x, dtype=np.float64)
    return np.concatenate([x, (x @ LUMINANCE_WEIGHTS)[..., None]], axis=-1)


def code_values(codes: np.ndarray) -> np.ndarray:
    """uint8 codes → the radiance each stands for (CODE_VALUE), float64."""
    return CODE_VALUE[np.asarray(codes, dtype=np.uint8)]


def _pooled_slope(m: np.ndarray, mean: np.ndarray, block: int) -> np.ndarray:
    """s per pixel and channel: Σ m / Σ X̄ over the pixel's block (0 where dark).

    Pooled over the block, s hardly co-varies with one pixel's own replicate mean X̄; a
    per-pixel ratio would (a pixel whose replicates came out high gets a different slope),
    and E[s·X̄] ≠ E[s]·E[X̄] would bias the expectation."""
    num = upsample(block_sum(m, block), block, mean.shape[:2])
    den = upsample(block_sum(mean, block), block, mean.shape[:2])
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def _centre_term(slope: np.ndarray, centre_var: np.ndarray, centre_dof) -> VarianceTerm:
    """The centre's noise through the slope; for Y the Cauchy–Schwarz bound (the channels
    of one render are correlated, their covariance unknown), which errs on the safe side."""
    sd = slope * np.sqrt(np.maximum(np.asarray(centre_var, np.float64), 0.0))
    var = np.concatenate([sd**2, ((sd @ LUMINANCE_WEIGHTS) ** 2)[..., None]], axis=-1)
    dof = np.broadcast_to(np.asarray(centre_dof, dtype=np.float64), slope.shape[:2])
    return VarianceTerm(var, np.repeat(dof[..., None], 4, axis=-1))


def widening(noise: np.ndarray, k: int) -> np.ndarray:
    """The factor a by which each replicate's deviation from the replicates' mean X̄ is
    widened for a submission whose noise variance is `noise` times ours: a draw
    X̄ + a·(X_k − X̄) deviates from the true mean with variance σ²/K + a²·σ²·(K − 1)/K,
    which is noise·σ² for a² = (noise·K − 1)/(K − 1) (and a = 1 at noise 1)."""
    return np.sqrt((np.asarray(noise, dtype=np.float64) * k - 1.0) / (k - 1.0))


def clipped_variance(mean: np.ndarray, var: np.ndarray, clip: float) -> np.ndarray:
    """Var[min(X, clip)] for X ~ N(mean, var), elementwise: the variance a censored normal
    keeps, from the moments of X below the clip (a = (clip − μ)/σ: E[X·1{X<clip}] =
    μΦ(a) − σφ(a), E[X²·1{X<clip}] = (μ² + σ²)Φ(a) − σφ(a)(μ + clip)); 0 where var is."""
    mean = np.asarray(mean, np.float64)
    sd = np.sqrt(np.maximum(np.asarray(var, np.float64), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(sd > 0, (clip - mean) / sd, np.inf)
    cdf, pdf = ndtr(a), np.exp(-0.5 * np.minimum(a * a, 1e4)) / math.sqrt(2 * math.pi)
    pdf = np.where(np.isfinite(a), pdf, 0.0)
    ey = mean * cdf - sd * pdf + clip * (1 - cdf)
    ey2 = (mean * mean + sd * sd) * cdf - sd * pdf * (mean + clip) + clip * clip * (1 - cdf)
    return np.where(sd > 0, np.maximum(ey2 - ey * ey, 0.0), 0.0)


def clipped_variance_bound(mean: np.ndarray, var: np.ndarray, clip: float) -> np.ndarray:
    """An upper bound of Var[min(X, clip)] for every X ≥ 0 with this mean (above the clip)
    and variance, elementwise: σ²·clip² / (σ² + μ²).

    Var[min(X, c)] ≤ E[(c − X)₊²], and over the laws on [0, ∞) with mean μ > c and variance
    σ² that is largest for mass p = σ² / (σ² + μ²) at 0 and the rest above the clip (of
    two-point laws with the low point a, it is (c − a)²·σ² / (σ² + (μ − a)²), which grows
    as a falls), so p·c².  A normal X would keep far less, but a pixel's mean
    of a few dozen samples has a heavier lower tail than the normal fitted to K values:
    leaving one replicate out of the 16 of CBspheres_lambertian at the course's view, each
    came out below the clip in 19–38 pixel channels where the other 15 all clipped, by
    0.013–0.044 (2–3 of their standard deviations below the clip), where the censored
    normal's standard deviation was 10⁻⁴ (z from −17 to −468).  As a variance floor it
    cost too much power (docs/design.md); harness.grade.family.clip_dominated uses it to
    find the blocks a dip could decide."""
    mean = np.asarray(mean, np.float64)
    var = np.maximum(np.asarray(var, np.float64), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = var * clip * clip / (var + mean * mean)
    return np.where(var > 0, out, 0.0)


def _clip_floor(var_sub: np.ndarray, floor: np.ndarray, always_clipped: np.ndarray,
                w: np.ndarray) -> np.ndarray:
    """var_sub (H,W,4) raised to floor (H,W,3): in the channels where every replicate
    clips (always_clipped), `clipped_variance` of their radiance, 0 elsewhere; Y's to
    that of its channels taken as fully correlated, (Σ w·σ)², the most they can add,
    where any channel always clips."""
    rgb = np.maximum(var_sub[..., :3], floor)
    y = np.where(always_clipped.any(-1),
                 np.maximum(var_sub[..., 3], (np.sqrt(rgb) @ w) ** 2), var_sub[..., 3])
    return np.concatenate([rgb, y[..., None]], axis=-1)


def null_model(replicates: np.ndarray, centre: np.ndarray, centre_var: np.ndarray,
               centre_dof: np.ndarray | float, encoding: str, block: int = 8,
               noise: np.ndarray | None = None) -> NullModel:
    """The null model of a submission encoded as `encoding` ("png": CS184 8-bit PNG, "exr":
    float32 radiance) whose expectation is `centre` (H,W,3) radiance, known with variance
    centre_var (of the mean) and dof centre_dof, from replicates (K,H,W,3); block: the
    side of the pixel blocks over which the slope s is pooled.

    noise (H,W,4), when given: the submission's own noise variance over ours per pixel and
    channel (R, G, B used; Y follows from them).  Each replicate's deviation from X̄ is then
    widened by `widening` before it is encoded, so that how often a correct render at the
    submission's noise clips, and so E[g] = E[min(X, clip)], is modelled at that noise: a
    render twice as noisy as ours at a mean of 0.8 clips more often and reads 5% darker.
    A widened draw below 0 (a real render never is) keeps its value instead of code 0's,
    so that the widening moves nothing but the clip."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown encoding {encoding!r}; use one of {ENCODINGS}")
    reps = np.asarray(replicates)
    k = reps.shape[0]
    if k < 3:
        raise ValueError(f"a null model needs K >= 3 replicates, got {k}")
    centre = np.asarray(centre, dtype=np.float64)
    w = LUMINANCE_WEIGHTS
    widen = None if noise is None else widening(noise[..., :3], k)
    png = encoding == "png"
    mean, m_rgb, clip_prob, quant, var_x, always_clipped = replicate_sums(
        reps, widen, png, CODE_VALUE, CODE_WIDTH2)
    quant = quant / 12 if png else np.zeros_like(quant)
    floor = np.zeros_like(var_x)
    floor[always_clipped] = clipped_variance(mean[always_clipped], var_x[always_clipped],
                                             THRESHOLDS[255])
    s = _pooled_slope(m_rgb, mean, block)
    g_mean, var_sub, third, var_cal = replicate_stats(reps, widen, png, CODE_VALUE, s, w)
    var_sub = _clip_floor(var_sub, floor, always_clipped, w)
    expected = g_mean + with_luminance(s * (centre - mean))
    quant4 = np.concatenate([quant, (quant @ (w * w))[..., None]], axis=-1)
    terms = [VarianceTerm(var_sub, float(k - 1)),
             VarianceTerm(var_cal, float(k - 1)),
             _centre_term(s, centre_var, centre_dof),
             VarianceTerm(np.maximum(quant4 - var_sub, 0.0), np.inf)]
    return NullModel(encoding, expected, with_luminance(m_rgb), with_luminance(mean), s, terms,
                     third, clip_prob, var_x, centre, centre_var, centre_dof, reps, block)
