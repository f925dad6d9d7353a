"""Grade submitted renders against ground truth: one verdict per image a statistician can sign.

    python -m harness.grade --scene SCENE.dae --config "-s 64 -l 4 -m 5 -r 480 360" A.png B.exr
    python -m harness.grade --manifest submissions.csv --out grades/

Ground truth is the cached Mitsuba reference mean (harness.mitsuba.reference), never the staff
binary and never our renderer: of physics, of what the course's code computes (`course`,
renderer.semantics), or both (`--truth`).  A submission is a single image without a variance
of its own, so the null hypothesis "this render converges to ground truth" is calibrated by
rendering the same config at the same spp K times with our renderer (harness.grade.calibrate),
encoded exactly as a submission is (CS184 8-bit PNG with its clipping, or float EXR).  Per
block of pixels, and pooled over regions (whole image, lit and shadowed halves, each colour
channel), the mean of g(submission) − E[g] is tested against the calibrated variance
(harness.stats.block_test); all those tests form one family, Holm-corrected at family-wise
α (default 0.01) (harness.grade.family).

Verdicts: `consistent` (no test rejects, and the pooled test could have seen a bias of
`resolution`, default 5%), `biased` (some test rejects: the estimated bias per region, where
the rejected blocks lie, the family p-value, and the likely cause when a known pattern fits),
`cannot tell` (nothing rejects but the data could not have shown a bias of `resolution`: too
noisy, or too clipped).  Exit code 0: all consistent; 1: any biased; 3: none biased but some
cannot be told; 2: bad input.

A submission noisier than a correct render at its config (fewer samples, another estimator)
would reject more often than α if judged with our noise: the variance is therefore inflated
by the submission's own noise ratio ρ̂ when ρ̂ > 1, estimated from its within-block scatter
(which a smooth bias barely moves), never deflated.  ρ̂ is reported: a large one is itself a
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

from harness import caches
from harness.executor import Planner, Task
from harness.grade.calibrate import (
    Calibration,
    Centre,
    NullModel,
    calibrate,
    calibration_key,
    calibration_path,
    calibration_task,
    null_model,
    replicate_seeds,
    shared_config,
    stopping_bias,
    with_luminance,
)
from harness.grade.family import Family, Y, noise_ratio, run_family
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
from harness.render_cache import RenderCache, render_task
from harness.stats import VarianceTerm, block_mean, upsample
from renderer.accel import build_accel
from renderer.camera import place
from renderer.collada import load
from renderer.config import Config
from renderer.errors import UserError
from renderer.imageio import watermark_mask
from renderer.result import RenderResult
from renderer.semantics import COURSE, PHYSICAL

DOC = __doc__
VERDICTS = ("consistent", "biased", "cannot tell")
EXIT = {"consistent": 0, "biased": 1, "cannot tell": 3}
CLIPPED_SHARE = 0.5  # "too clipped" when censoring hides more than this share of the light
REGION_NAMES = ("whole", "lit", "shadowed")  # the luminance regions, beside the channels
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

    @property
    def summary(self) -> str:
        """The verdict in a paragraph: what the page and grades.json show."""
        return _summary(self)

    def to_dict(self) -> dict:
        fam = self.family
        regions = {p.name: {"label": p.label, "relative_bias": p.estimate,
                            "relative_bias_se": p.se, "p": p.p, "p_adjusted": p.p_adj,
                            "pixels": p.pixels} for p in fam.pooled}
        rej = fam.rejected_blocks
        where = None
        if rej.any():
            box = fam.blocks.bbox(rej)
            bias, se = fam.blocks.region_bias(rej)
            where = {"bbox": list(box), "location": _location(box, fam.blocks.shape),
                     "blocks": int(rej.sum()), "relative_bias": float(bias),
                     "relative_bias_se": float(se)}
        return {"verdict": self.verdict, "p_value": self.p_value, "alpha": self.alpha,
                "correction": "holm", "n_tests": fam.n_tests, "block": fam.blocks.block,
                "summary": self.summary, "reason": self.reason, "regions": regions,
                "differs": where, "cause": self.cause, "noise_ratio": self.noise_ratio,
                "min_detectable_bias": self.min_detectable,
                "censored_share": self.censored_share,
                "blocks_without_power": int(self.no_power.sum())}


class Grader:
    """Grades submissions of one scene and config.  The reference and the calibration are
    given (computed once); null models, per encoding and per candidate, are built on first
    use and reused for every submission."""

    def __init__(self, reference: RenderResult, calibration: Calibration, *,
                 config: Config | None = None, stopping: Centre | None = None,
                 alpha: float = 0.01,
                 block: int | None = None, resolution: float = 0.05,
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
            self._candidate_centres[cand.name] = cand.expected()
        return self._candidate_centres[cand.name]

    def _test(self, values: np.ndarray, null: NullModel) -> tuple[Family, np.ndarray]:
        diff = values - null.expected
        ok = self.mask & np.isfinite(diff).all(axis=-1)
        rho = np.maximum(noise_ratio(diff, null.terms, ok, self.block), 1.0)
        terms = [VarianceTerm(t.var * rho, t.dof) for t in null.terms]
        fam = run_family(diff, null, terms, null.third * rho**1.5, ok, self.regions,
                         self.block, self.alpha)
        return fam, rho

    def grade(self, sub: Submission) -> Grade:
        null = self.null(sub.encoding)
        fam, rho = self._test(sub.values, null)
        keep = self.mask
        light = float(null.uncensored[..., Y][keep].sum())
        censored = 1.0 - float(null.sensitivity[..., Y][keep].sum()) / light if light else 0.0
        whole = fam.pooled_by_name("whole")
        z_crit = float(sps.norm.isf(self.alpha / (2 * max(fam.n_tests, 1))))
        mdb = z_crit * whole.se if whole and light > 0 else math.inf
        bt = fam.blocks
        block_bias = np.where(bt.ref_sum > 0, bt.relative, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            block_mdb = np.where(bt.ref_sum > 0, z_crit * np.sqrt(bt.var_sum) / bt.ref_sum,
                                 0.0)
        no_power = bt.tested & (bt.ref_sum > 0) & (block_mdb > self.resolution)

        reason = None
        cause = None
        if fam.reject:
            verdict = "biased"
            cause = self.explain(sub, fam)
        elif light > 0 and mdb > self.resolution:
            verdict = "cannot tell"
            if censored > CLIPPED_SHARE:
                reason = (f"too clipped: {censored:.0%} of the ground truth's light lies in "
                          f"pixels a correct render clips (code 255, a lower bound only), so "
                          f"a bias below {_share(mdb)} could not have been seen")
            else:
                reason = (f"too noisy: at this spp (noise ratio {rho[Y]:.2g}) a bias below "
                          f"{_share(mdb)} could not have been seen (resolution "
                          f"{self.resolution:.0%})")
        else:
            verdict = "consistent"
        return Grade(path=sub.path, config=self.config, verdict=verdict, p_value=fam.p_family,
                     alpha=self.alpha, reason=reason, family=fam, noise_ratio=float(rho[Y]),
                     min_detectable=mdb, censored_share=censored, cause=cause,
                     display=sub.display, block_bias=block_bias, no_power=no_power)

    def explain(self, sub: Submission, fam: Family) -> dict | None:
        """Fit the submission against the expected images of known mistakes (each
        candidate's centre, or the other truth's own grader: its noise and centre) with the
        same family of tests, and as a fallback against a free global scale (fitted on the
        whole image); harness.grade.mistakes.choose names the cause, or None."""
        null = self.null(sub.encoding)
        c = self.centre
        whole = fam.pooled_by_name("whole")
        scale = None
        if whole is not None and math.isfinite(whole.se) and whole.estimate > -1.0:
            lam = 1.0 + whole.estimate
            sfam, _ = self._test(sub.values, null.recentred(lam * c.mean, lam**2 * c.var, c.dof))
            word = "dark" if lam < 1 else "bright"
            scale = Fit("global_scale", f"a global scale fits: the whole image is "
                        f"{abs(lam - 1):.1%} too {word} (×{lam:.3f}), as from a wrong constant "
                        f"factor (a pdf, a π, a roulette compensation)", sfam)
        fits = []
        for cand in self.candidates:
            try:
                if cand.judge is not None:
                    other = cand.judge()
                    cfam, _ = other._test(sub.values, other.null(sub.encoding))
                else:
                    cc = self.candidate_centre(cand)
                    cfam, _ = self._test(sub.values, null.recentred(cc.mean, cc.var, cc.dof))
            except UserError:
                continue
            fits.append(Fit(cand.name, cand.cause, cfam))
        return choose(fits, scale)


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


def _bias_words(est: float, se: float) -> str:
    word = "too dark" if est < 0 else "too bright"
    return f"{abs(est):.1%} {word} ({est:+.2%} ± {se:.2%})"


def _summary(g: Grade) -> str:
    fam = g.family
    test = (f"{fam.n_tests} tests ({fam.blocks.n_tests} blocks of {fam.blocks.block}×"
            f"{fam.blocks.block} px, and pooled regions), Holm family-wise α = {g.alpha:g}")
    whole = fam.pooled_by_name("whole")
    overall = f"Overall {_bias_words(whole.estimate, whole.se)}." if whole else ""
    if g.verdict == "biased":
        parts = [f"BIASED (p = {g.p_value:.2g}; {test})."]
        sig = [p for p in fam.pooled if p.p_adj <= g.alpha]
        lum = [p for p in sig if p.name in REGION_NAMES]
        sig = lum or sig     # colour channels only when luminance shows nothing
        for p in sig:
            parts.append(f"{_bias_words(p.estimate, p.se).capitalize()} in {p.label}.")
        rej = fam.rejected_blocks
        if rej.any():
            box = fam.blocks.bbox(rej)
            bias, se = fam.blocks.region_bias(rej)
            x0, y0, x1, y1 = box
            parts.append(f"{int(rej.sum())} block(s) differ, {_location(box, fam.blocks.shape)}"
                         f" (x {x0}–{x1 - 1}, y {y0}–{y1 - 1}, row 0 = top): "
                         f"{_bias_words(bias, se)} there.")
        if not sig:
            parts.append(overall)
        if g.cause:
            parts.append(f"Likely cause: {g.cause['text']}.")
        else:
            parts.append("No known mistake fits.")
    elif g.verdict == "cannot tell":
        parts = [f"CANNOT TELL: {g.reason} (p = {g.p_value:.2g}; {test}).", overall]
    else:
        parts = [f"CONSISTENT with ground truth (p = {g.p_value:.2g}; {test}); a bias of "
                 f"{_share(g.min_detectable)} or more would have been seen.", overall]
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
                resolution: float, other: tuple[Config, Callable[[], Grader]] | None = None
                ) -> Group:
    """Load the scene, fetch the reference and the calibration (both cached on disk); for
    an adaptive config also the fixed-spp calibration with the same seeds, whose paired
    difference is the stopping rule's bias (harness.grade.calibrate.stopping_bias).
    other: the same command line under the other truth and a function giving its grader,
    for the candidate "the submission follows the other truth"."""
    t0 = time.perf_counter()
    scene = load(scene_path)
    camera = place(scene, config.width, config.height)
    spp = reference_spp(config.spp, ref_spp, grading=True)
    accel = build_accel(scene)
    ref = reference(scene, camera, reference_config(config, spp), cache_dir=cache_dir,
                    refresh=refresh)
    t1 = time.perf_counter()
    cal = calibrate(scene, shared_config(scene, config), k=k, cache_dir=cache_dir,
                    refresh=refresh, accel=accel)
    stopping = None
    if config.adaptive:
        fixed = calibrate(scene, fixed_config(config), k=k, cache_dir=cache_dir,
                          refresh=refresh, accel=accel)
        stopping = stopping_bias(cal, fixed)
    t2 = time.perf_counter()

    def expected_for(cfg: Config) -> Centre:
        return Centre.of(reference(scene, camera, reference_config(cfg, spp),
                                   cache_dir=cache_dir, refresh=refresh), stopping)

    mistakes = RenderCache(caches.mistake_dir(Path(cache_dir)))

    def rendered_for(cfg: Config) -> Centre:
        return Centre.of(mistakes.render(scene, cfg, accel=accel, camera=camera), stopping)

    candidates = candidates_for(scene, config, expected_for, rendered_for)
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


def grade_tasks(groups: Iterable[tuple[Path, Config]], *, k: int, ref_spp: int | None,
                cache_dir: Path) -> list[Task]:
    """The renders of a grading run not yet cached (see harness.executor): per (scene,
    config), the ground truth and each candidate mistake's reference, and the calibration."""
    plan = Planner()
    cache_dir = Path(cache_dir)
    for scene_path, config in groups:
        scene = load(scene_path)
        camera = place(scene, config.width, config.height)
        label = f"{Path(scene_path).stem} / {config}"
        wanted, ours = [config], []
        for cand in candidates_for(scene, config, wanted.append, ours.append):
            cand.expected()  # records the config this candidate's reference or render is
        spp = reference_spp(config.spp, ref_spp, grading=True)
        for cfg in wanted:
            reference_tasks(plan, label, scene, camera, reference_config(cfg, spp), cache_dir)
        mistakes = RenderCache(caches.mistake_dir(cache_dir))
        for cfg in ours:
            key = mistakes.key(scene, cfg, camera=camera)
            plan.add(key, mistakes.has(key),
                     Task(f"{label} (mistake {cfg.mistake})", render_task,
                          (scene, camera, cfg, "radiance", str(mistakes.folder))))
        for cfg in [config, fixed_config(config)] if config.adaptive else \
                [shared_config(scene, config)]:
            key = calibration_key(scene, cfg, replicate_seeds(k))
            plan.add(key, calibration_path(cache_dir, key).is_file(),
                     Task(f"{label} (calibration, K={k})", calibration_task,
                          (scene, cfg, k, str(cache_dir))))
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
    if whole and math.isfinite(whole.se):
        bits.append(f"{whole.estimate:+.1%} overall")
    rej = g.family.rejected_blocks
    if rej.any():
        bits.append(_location(g.family.blocks.bbox(rej), g.family.blocks.shape))
    why = g.cause["name"] if g.cause else g.reason or ""
    return f"{g.verdict} ({', '.join(bits)}){' — ' + why if why else ''}"


def exit_code(grades: Sequence[Grade]) -> int:
    """0 all consistent, 1 any biased, 3 none biased but some cannot be told."""
    verdicts = {g.verdict for g in grades}
    return 1 if "biased" in verdicts else 3 if "cannot tell" in verdicts else 0

