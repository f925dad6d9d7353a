"""Grade submitted renders against ground truth: one verdict per image a statistician can sign.

    python -m harness.grade --scene SCENE.dae --config "-s 64 -l 4 -m 5 -r 480 360" A.png B.exr
    python -m harness.grade --manifest submissions.csv --out grades/

Ground truth is the cached Mitsuba reference mean (harness.mitsuba.reference), never the
staff binary and never our renderer: of physics, of what the course's code computes
(`course`, renderer.semantics), or both (`--truth`).  Both truths of a config come from one
Mitsuba pass wherever the scene allows (`joint=True`: cs184_course gives the physical
estimate from the same paths), so a grade against both costs barely more than against one.  A
submission is a single image without a variance of its own, so the null hypothesis "this
render converges to ground truth" is calibrated by rendering the same config at the same spp
K times with our renderer (harness.grade.calibrate), encoded exactly as a submission is
(CS184 8-bit PNG with its clipping, or float EXR).  Per block of pixels, and pooled over
regions (whole image, lit and shadowed halves, each colour channel), the mean of
g(submission) − E[g] is tested against the calibrated variance (harness.stats.block_test);
all those tests form one family, Holm-corrected at family-wise α (default 0.01)
(harness.grade.family).

Verdicts: `consistent` (no test rejects, and a uniform global scale of the radiance by
`resolution`, default 5%, would have been detected with probability ≥ POWER = 90%),
`biased` (some test rejects: the estimated bias per region, where the rejected blocks lie,
the family p-value, and the likely cause when a known pattern fits), `cannot tell`
(nothing rejects but that scale would not have been detected with 90% probability: too
noisy, or too clipped).  The detectable bias stated is that 90%-power point,
(z_crit + z_0.9)·se of the first-order scale estimate.  Exit code 0: all consistent; 1: any
biased; 3: none biased but some cannot be told; 2: bad input.

Relative biases are Σ (g − E[g]) / Σ E[g], never below −100% for a non-negative image: on
the blocks in which no correct render clips, the radiance bias; over all pixels, the bias of
the clipped (censored) image, labelled as such wherever the two differ.

A submission noisier than a correct render at its config (fewer samples, another estimator)
would reject more often than α if judged with our noise, and near the clip it would read
too dark, since E[min(X, clip)] falls as the noise grows.  Its own noise ratio ρ̂ is
therefore estimated per region (the lit and the shadowed half, each channel) from its
within-block scatter (which a smooth bias barely moves) where a correct render does not
clip, never below 1; the null model is rebuilt at that noise (NullModel.widened), the
estimate refined once against the rebuilt model, and what scatter is left over it inflates
the variance.  ρ̂ is itself an estimate, and near the clip E[g] moves with it: its
standard error (over blocks) goes into the variance through how far E[g] moves (one more
term, common to all pixels of one estimate).  ρ̂ is reported: a large one is itself a
finding (e.g. hemisphere sampling where light sampling was asked).

    submission  decoding a PNG or EXR          calibrate  the null model from K replicates
    family      the block and region tests     mistakes   known mistakes a fit can name
    manifest    which files, scenes, configs   outputs    grades.json, CSV, HTML, images
"""


from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats as sps

from harness.executor import Planner, Task
from harness.grade.calibrate import (
    Calibration,
    Centre,
    NullModel,
    calibrate,
    calibrate_jointly,
    calibration_key,
    calibration_path,
    calibration_task,
    null_model,
    replicate_seeds,
    shared_config,
    stopping_bias,
    with_luminance,
)
from harness.grade.family import (
    Family,
    Pooled,
    Y,
    clip_dominated,
    noise_ratio,
    run_family,
    unclipped_blocks,
)
from harness.grade.manifest import Spec
from harness.grade.mistakes import (
    Candidate,
    Fit,
    candidates_for,
    choose,
    other_truth,
)
from harness.grade.submission import Submission
from harness.mitsuba.reference import reference, reference_tasks
from harness.plan import grade_block, reference_config, reference_spp
from harness.stats import POWER, RESOLUTION, VarianceTerm, block_mean, upsample
from renderer.accel import build_accel
from renderer.camera import place
from renderer.collada import load
from renderer.config import Config
from renderer.errors import UserError
from renderer.imageio import watermark_mask
from renderer.render import pass_key
from renderer.result import RenderResult
from renderer.scene import Scene
from renderer.semantics import COURSE, PHYSICAL

DOC = __doc__
VERDICTS = ("consistent", "biased", "cannot tell")
EXIT = {"consistent": 0, "biased": 1, "cannot tell": 3}
CLIPPED_SHARE = 0.5  # "too clipped" when censoring hides more than this share of the light
REGION_NAMES = ("whole", "lit", "shadowed")  # the luminance regions, beside the channels
OWN_NOISE = (0, 3)  # the null model's terms that are a submission's own noise (its scatter,
#                     the quantization floor); the others are the calibration's and the centre's
WIDENINGS = 2  # ρ̂ is refined once against the widened model: near the clip the submission
#               clips where ours does not, and the first estimate falls short (3.6 for 4)
DETECTABLE_KIND = "a uniform global scale of the whole image's radiance"
TRUTHS = (COURSE, PHYSICAL)  # the ground truths a submission is graded against


@dataclass
class Grade:
    """The verdict on one submission and everything the outputs show."""

    path: Path
    config: Config
    verdict: str
    p_value: float
    alpha: float
    reason: str | None
    family: Family = field(repr=False)
    noise_ratio: float
    min_detectable: float
    censored_share: float
    cause: dict | None
    display: np.ndarray = field(repr=False)
    block_bias: np.ndarray = field(repr=False)
    no_power: np.ndarray = field(repr=False)
    noise_ratios: dict[str, float] = field(default_factory=dict)

    @property
    def summary(self) -> str:
        """The verdict in a paragraph: what the page and grades.json show."""
        return _summary(self)

    def to_dict(self) -> dict:
        fam = self.family
        regions = {p.name: {"label": p.label, **_bias_fields(p), "p": p.p,
                            "p_adjusted": p.p_adj, "pixels": p.pixels} for p in fam.pooled}
        rej = fam.rejected_blocks
        where = None
        if (d := fam.differs()) is not None:
            box = fam.blocks.bbox(rej)
            where = {"bbox": list(box), "location": _location(box, fam.blocks.shape),
                     "blocks": int(rej.sum()), **_bias_fields(d)}
        return {"verdict": self.verdict, "p_value": self.p_value, "alpha": self.alpha,
                "correction": "holm", "n_tests": fam.n_tests, "block": fam.blocks.block,
                "summary": self.summary, "reason": self.reason, "regions": regions,
                "differs": where, "cause": self.cause, "noise_ratio": self.noise_ratio,
                "noise_ratio_regions": self.noise_ratios,
                "min_detectable_bias": self.min_detectable,
                "min_detectable_power": POWER, "min_detectable_kind": DETECTABLE_KIND,
                "bias_basis": BIAS_BASIS, "censored_share": self.censored_share,
                "blocks_without_power": int(self.no_power.sum())}


# What the relative biases in grades.json are relative to (harness.grade.family.Pooled).
BIAS_BASIS = {
    "relative_bias": "Σ(g − E[g]) / Σ E[g] of the clipped (censored) image: a clipped pixel "
                     "counts at the clip level, as the PNG shows it",
    "radiance_bias": "the same on the pixels of the blocks in which a correct render never "
                     "clips: the bias of the radiance; null where every block clips"}


def _bias_fields(p: Pooled) -> dict:
    radiance = math.isfinite(p.radiance_se)
    return {"relative_bias": p.estimate, "relative_bias_se": p.se,
            "radiance_bias": p.radiance if radiance else None,
            "radiance_bias_se": p.radiance_se if radiance else None,
            "radiance_pixels": p.radiance_pixels}


class Grader:
    """Grades submissions of one scene and config.  The reference and the calibration are
    given (computed once); null models, per encoding and per candidate, are built on first
    use and reused for every submission."""

    def __init__(self, reference: RenderResult, calibration: Calibration, *,
                 config: Config | None = None, stopping: Centre | None = None,
                 alpha: float = 0.01,
                 block: int | None = None, resolution: float = RESOLUTION,
                 candidates: Sequence[Candidate] = ()):
        h, w = calibration.shape
        if reference.shape != (h, w):
            raise ValueError(f"reference is {reference.shape}, calibration {(h, w)}")
        self.reference = reference
        self.stopping = stopping
        self.centre = Centre.of(reference, stopping)
        self.calibration = calibration
        self.config = config or calibration.config  # the replicates may be shared
        self.alpha = float(alpha)
        self.block = int(block or grade_block(w, h))
        self.resolution = float(resolution)
        self.candidates = list(candidates)
        self.mask = ~watermark_mask(h, w)
        self._nulls: dict[str, NullModel] = {}
        self._candidate_centres: dict[str, Centre] = {}
        # Lit and shadowed halves are unions of blocks, split at the median block luminance
        # of the calibration's mean image: not of the reference, whose noise is part of the
        # test (selecting pixels where the reference came out high would bias the test).
        lum = with_luminance(calibration.replicates.mean(axis=0))[..., Y]
        blum = upsample(block_mean(lum, self.block, self.mask), self.block, (h, w))
        lit = blum > 0
        median = float(np.median(blum[lit])) if lit.any() else 0.0
        self.regions = dict(zip(REGION_NAMES, (
            ("the whole image", np.ones((h, w), dtype=bool)),
            ("lit regions (the brighter half of the blocks)", lit & (blum >= median)),
            ("shadowed regions (the darker half of the blocks)", lit & (blum < median))),
            strict=True))

    def null(self, encoding: str) -> NullModel:
        """The null model of a correct render encoded as `encoding`, built once."""
        if encoding not in self._nulls:
            c = self.centre
            self._nulls[encoding] = null_model(self.calibration.replicates, c.mean, c.var,
                                               c.dof, encoding, self.block)
        return self._nulls[encoding]

    def candidate_centre(self, cand: Candidate) -> Centre:
        if cand.name not in self._candidate_centres:
            self._candidate_centres[cand.name] = (
                cand.expected() if cand.expected is not None
                else Centre.of_replicates(cand.replicates()))
        return self._candidate_centres[cand.name]

    def candidate_null(self, cand: Candidate, encoding: str) -> NullModel:
        """The null model of candidate mistake `cand`: its own replicates (its noise and
        its clipping, harness.grade.mistakes.Candidate) around its centre.  Built on each
        use and not kept, like the widened models: each holds K replicates of the image,
        and a grader keeping one per candidate would hold a dozen calibrations."""
        cc = self.candidate_centre(cand)
        return null_model(cand.replicates(), cc.mean, cc.var, cc.dof, encoding, self.block)

    def _noise(self, diff: np.ndarray, terms: list[VarianceTerm], ok: np.ndarray,
               own: Sequence[int] | None = None, unclipped: np.ndarray | None = None
               ) -> NoiseEstimate:
        """ρ̂ per region (whole, lit, shadowed) and channel, never below 1, and as maps (see
        NoiseEstimate): each pixel its half's, the whole image's where it lies in neither.
        Per half, because a submission's estimator may be noisier in its shadows only.
        unclipped: measure it there, where the region has a block's worth of such pixels: a
        clipped value's variance grows less than the radiance's (over all pixels near the
        clip, a render twice as noisy as ours reads as 1.8).  A half without them takes the
        whole image's estimate from its unclipped blocks when that one is larger (in
        luminance): on clipped pixels ρ̂ reads low even against the widened model, whose
        draws keep the shape of our noise while a mean of fewer samples is more skewed and
        its clipped value varies less (the ramp's clipped half of tests/test_grade.py read
        3.4 for 4, and its correct renders at a quarter of our spp read too dark, 13 of 60
        biased); its own estimate is kept when larger, for a submission noisier there only."""
        h, w = diff.shape[:2]
        est, source, enough = {}, {}, {}
        for name, (_, rmask) in self.regions.items():
            keep = ok & rmask
            enough[name] = unclipped is not None and (keep & unclipped).sum() >= self.block**2
            if enough[name]:
                keep &= unclipped
            rho, se, n = noise_ratio(diff, terms, keep, self.block, own)
            est[name], source[name] = (np.maximum(rho, 1.0), se, n), name
        for name in REGION_NAMES[1:]:
            if (unclipped is not None and not enough[name] and enough["whole"]
                    and est["whole"][0][Y] > est[name][0][Y]):
                source[name] = "whole"
        ratio = np.broadcast_to(est["whole"][0], diff.shape).copy()
        se = np.broadcast_to(est["whole"][1], diff.shape).copy()
        label = np.zeros((h, w), dtype=np.int64)
        blocks = np.full((h, w), float(est["whole"][2]))
        for name in REGION_NAMES[1:]:
            rmask = self.regions[name][1]
            rho, sd, n = est[source[name]]
            ratio[rmask], se[rmask], blocks[rmask] = rho, sd, n
            label[rmask] = REGION_NAMES.index(source[name])
        return NoiseEstimate({name: est[source[name]][0] for name in REGION_NAMES}, ratio, se,
                             label, blocks)

    def _diff(self, values: np.ndarray, null: NullModel) -> tuple[np.ndarray, np.ndarray]:
        """g − E[g], and the pixels it is tested on (no watermark, finite)."""
        diff = values - null.expected
        return diff, self.mask & np.isfinite(diff).all(axis=-1)

    def _test(self, values: np.ndarray, null: NullModel
              ) -> tuple[Family, dict[str, np.ndarray]]:
        """The family of tests of a submission against `null`, at the submission's noise:
        its own noise ratio ρ̂ per region (against `null`, where it does not clip), the
        null rebuilt at that noise (NullModel.widened: near the clip E[g] itself depends
        on it), ρ̂ refined once against the rebuilt model, what scatter is left over the
        last (ρ̂ of all its terms, ≈ 1) inflating every variance term, and the error of
        E[g] that ρ̂'s own sampling error makes (`_rho_term`)."""
        base, noise = null, np.ones(values.shape)
        rho = {name: np.ones(values.shape[-1]) for name in REGION_NAMES}
        first = None
        diff, ok = self._diff(values, null)
        for _ in range(WIDENINGS):
            est = self._noise(diff, null.terms, ok, OWN_NOISE,
                              unclipped_blocks(null.clip_prob, self.block, ok))
            if not (est.ratio > 1.0).any():
                break
            if first is None:
                first = est
            noise = noise * est.ratio
            rho = {name: rho[name] * est.rho[name] for name in REGION_NAMES}
            if null.encoding != "png":
                break      # nothing clips: E[g] is linear in X, the inflation below is enough
            null = base.widened(noise)
            diff, ok = self._diff(values, null)
        resid = self._noise(diff, null.terms, ok).ratio
        terms = [VarianceTerm(t.var * resid, t.dof) for t in null.terms]
        if null is not base:
            terms.append(_rho_term(base, null, noise, first, ok))
        fam = run_family(diff, null, terms, null.third * resid**1.5, ok, self.regions,
                         self.block, self.alpha, clipped=clip_dominated(base, self.block, ok))
        return fam, rho

    def grade(self, sub: Submission) -> Grade:
        null = self.null(sub.encoding)
        fam, rho = self._test(sub.values, null)
        whole = fam.pooled_by_name("whole")
        light = whole.light if whole else 0.0
        censored = whole.censored_share if whole else 0.0
        # The bias detected with probability POWER: the two-sided whole-image test at its
        # first Holm step rejects when |z| > z_crit, so a uniform scale is caught with
        # probability ≥ POWER (the other tests only add to it) once it is
        # (z_crit + z_POWER) standard errors of the first-order scale estimate.
        z = float(sps.norm.isf(self.alpha / (2 * max(fam.n_tests, 1))) + sps.norm.ppf(POWER))
        mdb = z * whole.scale_se if whole and light > 0 else math.inf
        bt, sens = fam.blocks, fam.block_sensitivity
        block_bias = np.where(sens > 0, bt.relative, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            block_mdb = np.where(sens > 0, z * np.sqrt(bt.var_sum) / sens, 0.0)
        no_power = bt.tested & (sens > 0) & (block_mdb > self.resolution)

        reason = None
        cause = None
        if fam.reject:
            verdict = "biased"
            cause = self.explain(sub, fam, rho)
        elif light > 0 and mdb > self.resolution:
            verdict = "cannot tell"
            seen = (f"only {DETECTABLE_KIND} of {_share(mdb)} or more would be detected "
                    f"with {POWER:.0%} probability (resolution {self.resolution:.0%})")
            if censored > CLIPPED_SHARE:
                reason = (f"too clipped: {censored:.0%} of the ground truth's light lies in "
                          f"pixels a correct render clips (code 255, a lower bound only), so "
                          f"{seen}")
            else:
                reason = f"too noisy: at this spp (noise ratio {rho['whole'][Y]:.2g}) {seen}"
        else:
            verdict = "consistent"
        return Grade(path=sub.path, config=self.config, verdict=verdict, p_value=fam.p_family,
                     alpha=self.alpha, reason=reason, family=fam,
                     noise_ratio=float(rho["whole"][Y]), min_detectable=mdb,
                     censored_share=censored, cause=cause, display=sub.display,
                     block_bias=block_bias, no_power=no_power,
                     noise_ratios={name: float(r[Y]) for name, r in rho.items()})

    def explain(self, sub: Submission, fam: Family, rho: dict[str, np.ndarray]
                ) -> dict | None:
        """Fit the submission against the expected images of known mistakes (each
        candidate's own null model, or the other truth's own grader: its noise and centre)
        with the same family of tests, and as a fallback against a free global scale (fitted
        on the whole image: a correct render's null model moved to first order, which
        keeps its clipping; a fallback, worded as only a scale); harness.grade.mistakes.choose
        names the cause, or None.  Where the submission is consistent with the other truth,
        that is the cause, and nothing else is fitted.

        rho: the submission's noise ratios against the truth (`_test`).  Each fit keeps
        the ratio of its own to that (Fit.noise): a hypothesis fits only where it does not
        need the submission much noisier than the truth does (harness.grade.mistakes.
        NOISE_SLACK), or a candidate that clips every pixel, with almost no variance, would
        fit any image at a noise ratio in the hundreds."""
        fits = []
        truth_noise = float(rho["whole"][Y])
        # The other ground truth first: a submission consistent with it is right by that
        # truth's own definition, which is what explains it here ("consistent with course,
        # biased against physics: the starter code"), and the known mistakes, each a
        # calibration to render, are fitted only where it does not fit.
        for cand in sorted(self.candidates, key=lambda c: c.judge is None):
            try:
                if cand.judge is not None:
                    other = cand.judge()
                    cfam, crho = other._test(sub.values, other.null(sub.encoding))
                else:
                    cfam, crho = self._test(sub.values,
                                            self.candidate_null(cand, sub.encoding))
            except UserError:
                continue
            fits.append(Fit(cand.name, cand.cause, cfam, float(crho["whole"][Y]) / truth_noise))
            if cand.judge is not None and fits[-1].fits:
                return choose(fits[-1:], None)
        return choose(fits, self._scale_fit(sub, fam, truth_noise))

    def _scale_fit(self, sub: Submission, fam: Family, truth_noise: float) -> Fit | None:
        """The fallback hypothesis of `explain`: ground truth times the whole image's
        fitted scale, a correct render's null model moved there to first order;
        truth_noise, the submission's noise ratio against the truth (Fit.noise)."""
        whole = fam.pooled_by_name("whole")
        if whole is None or not math.isfinite(whole.scale_se) or whole.fitted_scale <= -1.0:
            return None
        c = self.centre
        lam = 1.0 + whole.fitted_scale
        sfam, srho = self._test(sub.values, self.null(sub.encoding).recentred(
            lam * c.mean, lam**2 * c.var, c.dof))
        word = "dark" if lam < 1 else "bright"
        return Fit("global_scale", f"a global scale fits: the whole image is "
                   f"{abs(lam - 1):.1%} too {word} (×{lam:.3f}), as from a wrong constant "
                   f"factor (a pdf, a π, a roulette compensation)", sfam,
                   float(srho["whole"][Y]) / truth_noise)


@dataclass(frozen=True)
class NoiseEstimate:
    """A submission's noise ratio as `Grader._noise` estimates it: rho per region and
    channel (≥ 1); per pixel (H,W,4) the ratio it gets and that estimate's standard error
    se; source (H,W), the index in REGION_NAMES of the region whose estimate it is (a half
    may take the whole image's), and blocks (H,W), how many blocks that estimate was
    measured on."""

    rho: dict[str, np.ndarray]
    ratio: np.ndarray
    se: np.ndarray
    source: np.ndarray
    blocks: np.ndarray


def _rho_term(base: NullModel, null: NullModel, noise: np.ndarray, first: NoiseEstimate,
              ok: np.ndarray) -> VarianceTerm:
    """The variance that ρ̂'s sampling error adds to g − E[g] near the clip, where E[g] of
    the null widened to ρ̂ (`null`, from `base` at our noise) depends on ρ̂.

    shift = E[g] at ρ̂ + se − E[g] at ρ̂ per pixel and channel: one standard error of the
    estimate moves E[g] that much (the relative error of the first estimate, whose data the
    refinement reuses, carried to the refined ρ̂).  The error is common to all pixels of
    one estimate, so a sum of g − E[g] over a set of them errs by Σ shift·δ, whose variance
    is (Σ shift)²: per pixel the term is shift·S, S = Σ shift over all the tested pixels of
    its estimate (pixels of different estimates err independently).  A sum over a whole
    estimate's pixels (a pooled region) then gets its variance exactly; a block, a part of
    it, gets Σ_block shift·S ≥ (Σ_block shift)², more than its share (a per-pixel term
    cannot say which pixels it is shared with; shift has one sign, a darker E[g] at more
    noise, so the bound holds).  Its degrees of freedom are the estimate's, n − 1 blocks,
    spread as ν·v/Σv over the estimate's pixels so that Satterthwaite counts it once."""
    rel = np.divide(first.se, first.ratio, out=np.zeros_like(first.se),
                    where=first.ratio > 1.0)
    shift = np.where(ok[..., None], base.widened(noise * (1.0 + rel)).expected - null.expected,
                     0.0)
    var, dof = np.zeros_like(shift), np.full_like(shift, np.inf)
    for src in np.unique(first.source):
        sel = first.source == src
        v = np.maximum(shift[sel] * shift[sel].sum(axis=0), 0.0)
        total = v.sum(axis=0)
        nu = max(float(first.blocks[sel][0]) - 1.0, 1.0)
        var[sel] = v
        dof[sel] = np.where(v > 0, nu * np.divide(v, total, out=np.ones_like(v),
                                                  where=total > 0), np.inf)
    return VarianceTerm(var, dof)


def _location(box: tuple[int, int, int, int], shape: tuple[int, int]) -> str:
    x0, y0, x1, y1 = box
    h, w = shape
    if (x1 - x0) > 0.6 * w and (y1 - y0) > 0.6 * h:
        return "all over the image"
    cx, cy = (x0 + x1) / 2 / w, (y0 + y1) / 2 / h
    col = "left" if cx < 1 / 3 else "right" if cx > 2 / 3 else ""
    row = "top" if cy < 1 / 3 else "bottom" if cy > 2 / 3 else ""
    return f"{row}-{col}".strip("-") or "centre"


def _share(x: float) -> str:
    """A fraction as a percentage with two significant digits (0.031%, 1.2%, 37%)."""
    return f"{100 * x:.2g}%" if math.isfinite(x) else "∞"


def _bias_words(est: float, se: float, basis: str = "", note: str = "") -> str:
    word = "too dark" if est < 0 else "too bright"
    return f"{abs(est):.1%} {word}{basis} ({est:+.2%} ± {se:.2%}{note})"


def _region_words(p: Pooled) -> str:
    """A region's bias in words, saying on what basis (Pooled): the radiance bias where
    some of its blocks never clip, labelled as such when others do; where every block
    clips, the clipped image's, labelled as censored.  One figure where nothing clips:
    then the two are the same."""
    if p.radiance_pixels == p.pixels:
        return _bias_words(p.estimate, p.se)
    if p.radiance_pixels:
        return _bias_words(p.radiance, p.radiance_se, " in radiance",
                           f" on the {p.radiance_pixels / p.pixels:.0%} of its pixels in "
                           f"blocks a correct render never clips; the clipped image "
                           f"{p.estimate:+.1%}")
    return _bias_words(p.estimate, p.se, " in the clipped image",
                       ", censored: a correct render clips in every block, so the radiance "
                       "bias cannot be estimated")


def _summary(g: Grade) -> str:
    fam = g.family
    left = (f", {fam.clipped_blocks} more left out: clipped, a rare dip below the clip "
            f"could decide them" if fam.clipped_blocks else "")
    test = (f"{fam.n_tests} tests ({fam.blocks.n_tests} blocks of {fam.blocks.block}×"
            f"{fam.blocks.block} px{left}, and pooled regions), Holm family-wise α = "
            f"{g.alpha:g}")
    whole = fam.pooled_by_name("whole")
    overall = f"Overall {_region_words(whole)}." if whole else ""
    if g.verdict == "biased":
        parts = [f"BIASED (p = {g.p_value:.2g}; {test})."]
        sig = [p for p in fam.pooled if p.p_adj <= g.alpha]
        lum = [p for p in sig if p.name in REGION_NAMES]
        sig = lum or sig     # colour channels only when luminance shows nothing
        for p in sig:
            parts.append(f"{_region_words(p).capitalize()} in {p.label}.")
        rej = fam.rejected_blocks
        if (d := fam.differs()) is not None:
            box = fam.blocks.bbox(rej)
            x0, y0, x1, y1 = box
            parts.append(f"{int(rej.sum())} block(s) differ, {_location(box, fam.blocks.shape)}"
                         f" (x {x0}–{x1 - 1}, y {y0}–{y1 - 1}, row 0 = top): "
                         f"{_region_words(d)} there.")
        if not sig:
            parts.append(overall)
        if g.cause:
            parts.append(f"Likely cause: {g.cause['text']}.")
        else:
            parts.append("No known mistake fits.")
    elif g.verdict == "cannot tell":
        parts = [f"CANNOT TELL: {g.reason} (p = {g.p_value:.2g}; {test}).", overall]
    else:
        parts = [f"CONSISTENT with ground truth (p = {g.p_value:.2g}; {test}); "
                 f"{DETECTABLE_KIND} of {_share(g.min_detectable)} or more would have been "
                 f"detected with {POWER:.0%} probability.", overall]
    if g.noise_ratio > 1.5 and g.verdict != "biased":
        parts.append(f"The image is noisier than a correct render at {g.config} "
                     f"(variance ×{g.noise_ratio:.2g}): fewer samples than the config says, "
                     f"or a noisier estimator (e.g. hemisphere instead of light sampling); "
                     f"the test allows for it.")
    return " ".join(p for p in parts if p)


@dataclass
class Group:
    """Everything computed once per (scene, config)."""

    scene_path: Path
    config: Config
    grader: Grader
    seconds: dict


def build_group(scene_path: Path, config: Config, *, k: int, ref_spp: int | None,
                cache_dir: Path, refresh: bool, alpha: float, block: int | None,
                resolution: float, other: tuple[Config, Callable[[], Grader]] | None = None,
                together: Sequence[Config] = ()) -> Group:
    """Load the scene, fetch the reference and the calibration (both cached on disk); for
    an adaptive config also the fixed-spp calibration with the same seeds, whose paired
    difference is the stopping rule's bias (harness.grade.calibrate.stopping_bias).
    other: the same command line under the other truth and a function giving its grader,
    for the candidate "the submission follows the other truth".  together: the configs
    of the run's other groups on this scene (the other truth graded too), whose
    calibrations are rendered in the same passes as this one's where not cached."""
    t0 = time.perf_counter()
    scene = load(scene_path)
    camera = place(scene, config.width, config.height)
    spp = reference_spp(config.spp, ref_spp, grading=True)
    accel = build_accel(scene)
    ref = reference(scene, camera, reference_config(config, spp), cache_dir=cache_dir,
                    refresh=refresh, joint=True)
    t1 = time.perf_counter()
    mine = calibration_configs(scene, config)
    cals = calibrate_jointly(scene, mine + [c for t in together
                                            for c in calibration_configs(scene, t)],
                             k=k, cache_dir=cache_dir, refresh=refresh, accel=accel)
    cal = cals[0]
    stopping = stopping_bias(cal, cals[1]) if config.adaptive else None
    t2 = time.perf_counter()

    def expected_for(cfg: Config) -> Centre:
        return Centre.of(reference(scene, camera, reference_config(cfg, spp),
                                   cache_dir=cache_dir, refresh=refresh, joint=True), stopping)

    def replicates_for(cfg: Config) -> np.ndarray:
        return calibrate(scene, shared_config(scene, cfg), k=k, cache_dir=cache_dir,
                         refresh=refresh, accel=accel).replicates

    candidates = candidates_for(scene, config, expected_for, replicates_for)
    if other is not None and (cand := other_truth(scene, config, *other)) is not None:
        candidates.append(cand)
    grader = Grader(ref, cal, config=config, stopping=stopping, alpha=alpha, block=block,
                    resolution=resolution, candidates=candidates)
    return Group(scene_path, config, grader,
                 {"reference": t1 - t0, "calibration": t2 - t1,
                  "reference_cache": ref.stats.get("cache", ""), "calibration_cache": cal.cache})


def fixed_config(config: Config) -> Config:
    """The same config with every pixel taking all its samples."""
    return config.with_(adaptive_batch=0, adaptive_tol=Config.adaptive_tol)


def calibration_configs(scene: Scene, config: Config) -> list[Config]:
    """The configs whose replicates a grader of `config` needs: its own (or the one it
    shares, `shared_config`), and for an adaptive config the fixed-spp one its stopping
    bias is measured against.  All of one pass (renderer.render.pass_key) with the other
    truth's, so both truths calibrate together (calibrate_jointly)."""
    return [shared_config(scene, config)] + ([fixed_config(config)] if config.adaptive else [])


def grade_tasks(groups: Iterable[tuple[Path, Config]], *, k: int, ref_spp: int | None,
                cache_dir: Path) -> list[Task]:
    """The renders of a grading run not yet cached (see harness.executor): per (scene,
    config), the ground truth and each candidate mistake's reference; and the
    calibrations, of the config and of each candidate's replicates (a calibration of the
    config it stands for), one task per pass (calibrate_jointly), so that the truths'
    replicates on a scene are rendered together."""
    plan = Planner()
    cache_dir = Path(cache_dir)
    passes: dict[tuple[Path, Config], tuple[Scene, str, dict[str, Config]]] = {}
    for scene_path, config in groups:
        scene = load(scene_path)
        camera = place(scene, config.width, config.height)
        label = f"{Path(scene_path).stem} / {config}"
        wanted, replicated = [config], []
        for cand in candidates_for(scene, config, wanted.append, replicated.append):
            if cand.expected is not None:
                cand.expected()  # records the config whose reference is its centre
            cand.replicates()    # and the config of its replicates
        spp = reference_spp(config.spp, ref_spp, grading=True)
        for cfg in wanted:
            reference_tasks(plan, label, scene, camera, reference_config(cfg, spp), cache_dir,
                            joint=True)
        for cfg in calibration_configs(scene, config) + [shared_config(scene, c)
                                                         for c in replicated]:
            key = calibration_key(scene, cfg, replicate_seeds(k))
            if not calibration_path(cache_dir, key).is_file():
                one = passes.setdefault((scene_path, pass_key(cfg.with_(seed=0))),
                                        (scene, label, {}))
                one[2].setdefault(key, cfg)
    for scene, label, members in passes.values():  # one task per pass: renders them all
        what = "calibration" if len(members) == 1 else f"calibrations of {len(members)} configs"
        plan.add("+".join(members), False,
                 Task(f"{label} ({what}, K={k})", calibration_task,
                      (scene, list(members.values()), k, str(cache_dir))))
    return plan.tasks


def one_line(s: Spec, grades: dict[str, Grade]) -> str:
    """The verdict line a terminal shows per submission: per truth the verdict, p, the
    bias overall, where the differing blocks lie and the likely cause (the page and JSON
    say the rest)."""
    who = f"{s.student} " if s.student else ""
    return f"{who}{s.file}: " + " | ".join(f"{truth}: {_brief(g)}"
                                          for truth, g in grades.items())


def _brief(g: Grade) -> str:
    whole = g.family.pooled_by_name("whole")
    bits = [f"p = {g.p_value:.3g}"]
    if whole and whole.radiance_pixels == whole.pixels and math.isfinite(whole.se):
        bits.append(f"{whole.estimate:+.1%} overall")
    elif whole and whole.radiance_pixels:
        bits.append(f"{whole.radiance:+.1%} overall (radiance; clipped image "
                    f"{whole.estimate:+.1%})")
    elif whole and math.isfinite(whole.se):
        bits.append(f"{whole.estimate:+.1%} overall (clipped image)")
    rej = g.family.rejected_blocks
    if rej.any():
        bits.append(_location(g.family.blocks.bbox(rej), g.family.blocks.shape))
    why = g.cause["name"] if g.cause else g.reason or ""
    return f"{g.verdict} ({', '.join(bits)}){' — ' + why if why else ''}"


def exit_code(grades: Sequence[Grade]) -> int:
    """0 all consistent, 1 any biased, 3 none biased but some cannot be told."""
    verdicts = {g.verdict for g in grades}
    return 1 if "biased" in verdicts else 3 if "cannot tell" in verdicts else 0

