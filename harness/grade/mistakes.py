"""Known mistakes the grader tries when a submission is biased: each with the expected
image it converges to (a Mitsuba reference of a neighbouring config, our render with a
catalogued homework mistake switched on (renderer.mistakes), or the other ground truth)
and renders of it at the submission's config (its own noise and clipping), so that a fit
can say "this looks like the cosine term missing from direct lighting" or "this follows
the starter code, not physics" rather than only "biased"; and the rule that names one
(`choose`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness.grade.calibrate import Centre
from harness.grade.family import Family
from renderer.config import Config
from renderer.mistakes import CATALOGUE
from renderer.scene import DELTA_LIGHTS, LIGHT_AREA, Scene
from renderer.semantics import COURSE, PHYSICAL


@dataclass
class Candidate:
    """A known mistake: name, the cause in words, and either `replicates`, a function
    returning K renders of it at the submission's config (K,H,W,3), with `expected`, one
    returning the centre (mean and variance) of what it converges to (None: the mean of
    those replicates, Centre.of_replicates), whose null model
    (harness.grade.calibrate.null_model) is the hypothesis; or `judge`, a function
    returning the grader of another truth, whose own null model (its noise, its centre) is
    the hypothesis.

    A candidate has replicates of its own because a mistake changes more than the mean:
    moving a correct render's null model to the candidate's centre to first order
    (NullModel.recentred) keeps the correct render's clipping and noise, so where the
    mistake is much brighter its expected PNG value runs past the clip level (the 8-bit
    code 255 is a ceiling) and its noise is the correct one's.  Measured on the bundled
    cornell_spheres at -s 16 -l 2 -m 2 -r 32 24, where no correct render clips: the moved
    model of `no_pdf` expected a mean luminance of 3.4 from a PNG that cannot exceed the
    clip (its renders read 0.71, every pixel clipped), and that of `double_emission` 0.96
    with 46% of its values above the clip, where its renders read 0.43; the first was never
    named, the second named `no_cos` every time."""

    name: str
    cause: str
    expected: Callable[[], Centre] | None = None
    replicates: Callable[[], np.ndarray] | None = None
    judge: Callable[[], Any] | None = None  # () -> harness.grade.Grader


# The cause named when known mistakes fit about equally and no global scale fits: none blamed.
AMBIGUOUS = "ambiguous"
# "Clearly better than the runner-up": a deviance at least this much smaller, a Gaussian
# likelihood ratio exp(Δ/2) of 100 or more in favour of the winner.
CLEAR_MARGIN = 2.0 * math.log(100.0)


def candidates_for(scene: Scene, config: Config, expected_for: Callable[[Config], Centre],
                   replicates_for: Callable[[Config], np.ndarray]) -> list[Candidate]:
    """The known mistakes worth fitting for this scene and config: every entry of the
    homework's catalogue (renderer.mistakes) that changes this config's expected image,
    and light and hemisphere sampling swapped where delta lights exist.

    replicates_for(cfg) is K renders of cfg by our renderer (a calibration): each
    candidate's noise and clipping are those of the config it stands for (see Candidate).
    expected_for(cfg) is the centre of a correct render of cfg under the grader's truth
    (its Mitsuba reference); a mistake that equals a correct render of another config (max
    depth off by one) is centred on that.  The other mistakes have no Mitsuba counterpart:
    their centre is the mean of their replicates (expected None), our renderer with the
    mistake switched on.  That is no breach of "ground truth is Mitsuba's": a
    candidate is a hypothesis about what went wrong, not the truth a verdict is judged
    against, and our renderer agrees with Mitsuba where it is correct (the gates), so its
    mistaken variant is the mistake's expectation."""
    out = []
    for m in CATALOGUE.values():
        if not m.applies(scene, config):
            continue
        cause = f"{m.summary[0].lower()}{m.summary[1:].rstrip('.')} (in {m.function})"
        if m.equivalent is not None:
            other = m.equivalent(config)
            out.append(Candidate(m.name, cause, lambda c=other: expected_for(c),
                                 lambda c=other: replicates_for(c)))
        else:
            bad = config.with_(mistake=m.name)
            out.append(Candidate(m.name, cause, None, lambda c=bad: replicates_for(c)))
    if any(scene.has_light(k) for k in DELTA_LIGHTS) and config.max_depth >= 1:
        if config.hemisphere:
            text = ("light sampling where hemisphere sampling (-H) was asked: the submission "
                    "sees the point/directional lights that hemisphere sampling cannot")
        else:
            text = ("hemisphere sampling where light sampling was asked: the submission "
                    "misses the point/directional lights, which only light sampling sees")
        swapped = config.with_(hemisphere=not config.hemisphere)
        out.append(Candidate("hemisphere_mixup", text, lambda: expected_for(swapped),
                             lambda: replicates_for(swapped)))
    return out


# A hypothesis fits only where the submission's noise ratio fitted against it is at most this
# many times the one fitted against the truth (Fit.noise).  The right candidate's replicates
# have the submission's own noise, so against it ρ̂ ≈ 1, and against the truth ρ̂ ≥ 1; a
# candidate whose every pixel clips has almost no variance, reads a submission unlike it as
# hundreds of times noisier, and with that noise no test rejects: it fitted a correct render
# of the bundled cornell_spheres (-s 16 -l 2 -m 2 -r 32 24) that had falsely alarmed.
NOISE_SLACK = 2.0


@dataclass
class Fit:
    """One hypothesis run through the grader's family of tests: the hypothesis' name, its
    cause in words, the family (its Σz² and whether it rejects), and noise, the
    submission's noise ratio ρ̂ against the hypothesis over its ρ̂ against the truth (whole
    image, luminance)."""

    name: str
    text: str
    family: Family
    noise: float = 1.0

    @property
    def fits(self) -> bool:
        """Nothing rejects, at a noise the submission shows against the truth too."""
        return not self.family.reject and self.noise <= NOISE_SLACK


def deviance(families: Sequence[Family]) -> list[float]:
    """Each family's Gaussian deviance, −2 ln L up to a shared constant, of its luminance
    block means: Σ z² + ln se² over the blocks every family has with se > 0, those its
    tests leave out as clipped included (Family.all_blocks: one set of blocks for all, so
    the sums compare).

    Σ z² alone ranks hypotheses fairly only when they share one variance.  Each candidate
    has its own (its replicates' noise, and the submission's noise ratio ρ̂ measured
    against it), and a larger variance explains any deviation more cheaply: a candidate
    whose every pixel clips has almost no variance, so a submission unlike it is read as
    hugely noisy (ρ̂ in the hundreds), its z shrink, and its Σ z² beats the right
    candidate's.  The ln se² term makes it pay for the variance it needed."""
    if not families:
        return []
    blocks = [f.all_blocks for f in families]
    se = np.stack([b.se for b in blocks])
    keep = np.logical_and.reduce([b.tested for b in blocks]) & (se > 0).all(axis=0)
    out = []
    for b, s in zip(blocks, se, strict=True):
        z = b.estimate[keep] / s[keep]
        out.append(float(np.sum(z * z + np.log(s[keep] ** 2))))
    return out


def choose(fits: Sequence[Fit], scale: Fit | None) -> dict | None:
    """The likely cause of a biased submission, or None.

    A known mistake is named only when it fits (the family of tests against its expected
    image rejects nothing, at a noise near the truth's: Fit.fits) and is clearly better
    than the runner-up among those that fit (its deviance smaller by CLEAR_MARGIN); two
    that fit about equally are both named as "cannot be told apart" and neither is blamed
    (AMBIGUOUS, or beside a global scale that fits).  Otherwise, a global scale that fits
    is reported as what it is, a scale, not a diagnosis."""
    dev = dict(zip((f.name for f in fits), deviance([f.family for f in fits]), strict=True))
    ranked = sorted(fits, key=lambda f: dev[f.name])
    ranking = [{"name": f.name, "deviance": dev[f.name], "fits": f.fits,
                "p_value": f.family.p_family, "noise": f.noise} for f in ranked]
    good = [f for f in ranked if f.fits]
    margin = dev[good[1].name] - dev[good[0].name] if len(good) > 1 else math.inf
    if good and margin >= CLEAR_MARGIN:
        best = good[0]
        return {"name": best.name, "text": best.text, "p_value": best.family.p_family,
                "margin": margin, "runner_up": good[1].name if len(good) > 1 else None,
                "also": [], "ranking": ranking}
    tied = [f.name for f in good if dev[f.name] - dev[good[0].name] < CLEAR_MARGIN]
    if scale is None or not scale.fits:
        if not tied:
            return None
        return {"name": AMBIGUOUS, "text": f"{' and '.join(tied)} fit about equally: this "
                "image cannot tell them apart, and neither is blamed",
                "p_value": good[0].family.p_family, "margin": margin, "runner_up": None,
                "also": tied, "ranking": ranking}
    lead = (f"no known mistake fits clearly ({' and '.join(tied)} fit about equally)"
            if tied else "no known mistake fits")
    return {"name": scale.name, "text": f"{lead}; only {scale.text}",
            "p_value": scale.family.p_family, "margin": None, "runner_up": None,
            "also": tied, "ranking": ranking}


def other_truth(scene: Scene, config: Config, other: Config,
                judge: Callable[[], Any]) -> Candidate | None:
    """The candidate "the submission is a correct render under the other ground truth":
    `other` is the same command line read under the other semantics, `judge` returns its
    grader (whose null model is exactly that hypothesis: its noise, adaptive or not, and
    its centre).  None where the two truths cannot differ (no area light or emissive mesh,
    and both fixed or both adaptive alike)."""
    area = scene.has_light(LIGHT_AREA) or bool(len(scene.emissive_material_ids()))
    stops = config.adaptive != other.adaptive
    if not area and not stops:
        return None
    if other.semantics == COURSE:
        parts = []
        if area:
            parts.append("the starter code's area-light pdf (1/d falloff: AreaLight::sample_L "
                         "takes cos θ from an unnormalised d) and its (L/A)·cos θ light")
        if stops:
            parts.append("the course binary's default adaptive sampling (an early-stopped "
                         "pixel keeps n samples' sum over n − 1, so it reads brighter)")
        return Candidate("course_code", "the course's code, not physics: " + "; and ".join(parts)
                         + " — the submission agrees with the course truth", judge=judge)
    assert other.semantics == PHYSICAL
    parts = []
    if area:
        parts.append("the area-light pdf was corrected: the submission falls off as 1/d² and "
                     "shows the light as L, as physics does, not as the starter code's "
                     "AreaLight::sample_L")
    if stops:
        parts.append("fixed samples where the course binary samples adaptively: the "
                     "submission lacks the stopping rule's brightening")
    return Candidate("physical", "; and ".join(parts) + " — the submission agrees with the "
                     "physical truth", judge=judge)
