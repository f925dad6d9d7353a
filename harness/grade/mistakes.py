"""Known mistakes the grader tries when a submission is biased: each with the expected
image it converges to (a Mitsuba reference of a neighbouring config, our render with a
catalogued homework mistake switched on (renderer.mistakes), or the other ground truth),
so that a fit can say "this looks like the cosine term missing from direct lighting" or
"this follows the starter code, not physics" rather than only "biased"; and the rule that
names one (`choose`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from harness.grade.calibrate import Centre
from harness.grade.family import Family
from renderer import limits
from renderer.config import Config
from renderer.mistakes import CATALOGUE
from renderer.scene import DELTA_LIGHTS, LIGHT_AREA, Scene
from renderer.semantics import COURSE, PHYSICAL


@dataclass
class Candidate:
    """A known mistake: name, the cause in words, and either a function returning the
    centre (mean and variance) of what that mistake converges to, whose null model is this
    grader's noise moved there, or `judge`, a function returning the grader of another
    truth, whose own null model (its noise, its centre) is the hypothesis."""

    name: str
    cause: str
    expected: Callable[[], Centre] | None = None
    judge: Callable[[], Any] | None = None  # () -> harness.grade.Grader


MISTAKE_SPP = 2  # a mistake's expected image: our render at 2× the submission's spp (one
# calibration's cost for eight candidates; its noise is part of the test)
MISTAKE_SEED = 0x3157_0000  # far from the replicates' and the seeds people pick
# "Clearly better than the runner-up": Σz² at least this much smaller, a Gaussian likelihood
# ratio exp(Δ/2) of 100 or more in favour of the winner.
CLEAR_MARGIN = 2.0 * math.log(100.0)


def mistake_config(config: Config, name: str) -> Config:
    """The render whose mean is catalogued mistake `name`'s expected image: the
    submission's config with the mistake switched on, at fixed MISTAKE_SPP × its spp (an
    adaptive config's stopping bias is added to its centre, as to the reference's) and a
    seed of its own."""
    spp = min(config.spp * MISTAKE_SPP, limits.BOUNDS["-s"].hi)
    return config.with_(mistake=name, spp=spp, seed=MISTAKE_SEED, adaptive_batch=0,
                        adaptive_tol=Config.adaptive_tol)


def candidates_for(scene: Scene, config: Config, expected_for: Callable[[Config], Centre],
                   rendered_for: Callable[[Config], Centre]) -> list[Candidate]:
    """The known mistakes worth fitting for this scene and config: every entry of the
    homework's catalogue (renderer.mistakes) that changes this config's expected image,
    and light and hemisphere sampling swapped where delta lights exist.

    expected_for(cfg) is the centre of a correct render of cfg under the grader's truth
    (its Mitsuba reference); a mistake that equals a correct render of another config (max
    depth off by one) is fitted against that.  rendered_for(cfg) is the mean of OUR render
    of cfg: the other mistakes have no Mitsuba counterpart, and their expected image is
    rendered by our renderer with the mistake switched on.  That is no breach of "ground
    truth is Mitsuba's": a candidate is a hypothesis about what went wrong, not the truth a
    verdict is judged against, and our renderer agrees with Mitsuba where it is correct
    (the gates), so its mistaken variant is the mistake's expectation."""
    out = []
    for m in CATALOGUE.values():
        if not m.applies(scene, config):
            continue
        cause = f"{m.summary[0].lower()}{m.summary[1:].rstrip('.')} (in {m.function})"
        if m.equivalent is not None:
            other = m.equivalent(config)
            out.append(Candidate(m.name, cause, lambda c=other: expected_for(c)))
        else:
            out.append(Candidate(m.name, cause,
                                 lambda n=m.name: rendered_for(mistake_config(config, n))))
    if any(scene.has_light(k) for k in DELTA_LIGHTS) and config.max_depth >= 1:
        if config.hemisphere:
            text = ("light sampling where hemisphere sampling (-H) was asked: the submission "
                    "sees the point/directional lights that hemisphere sampling cannot")
        else:
            text = ("hemisphere sampling where light sampling was asked: the submission "
                    "misses the point/directional lights, which only light sampling sees")
        out.append(Candidate("hemisphere_mixup", text,
                             lambda: expected_for(config.with_(hemisphere=not config.hemisphere))))
    return out


@dataclass
class Fit:
    """One hypothesis run through the grader's family of tests: the hypothesis' name, its
    cause in words, and the family (its Σz² and whether it rejects)."""

    name: str
    text: str
    family: Family


def choose(fits: Sequence[Fit], scale: Fit | None) -> dict | None:
    """The likely cause of a biased submission, or None.

    A known mistake is named only when it fits (the family of tests against its expected
    image rejects nothing) and is clearly better than the runner-up among those that fit
    (Σz² smaller by CLEAR_MARGIN); two that fit about equally are both named as "cannot be
    told apart" and neither is blamed.  Otherwise, a global scale that fits is reported as
    what it is, a scale, not a diagnosis."""
    ranked = sorted(fits, key=lambda f: f.family.chi2)
    ranking = [{"name": f.name, "chi2": f.family.chi2, "fits": not f.family.reject,
                "p_value": f.family.p_family} for f in ranked]
    good = [f for f in ranked if not f.family.reject]
    margin = good[1].family.chi2 - good[0].family.chi2 if len(good) > 1 else math.inf
    if good and margin >= CLEAR_MARGIN:
        best = good[0]
        return {"name": best.name, "text": best.text, "p_value": best.family.p_family,
                "margin": margin, "runner_up": good[1].name if len(good) > 1 else None,
                "also": [], "ranking": ranking}
    tied = [f.name for f in good if f.family.chi2 - good[0].family.chi2 < CLEAR_MARGIN]
    if scale is None or scale.family.reject:
        return None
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
