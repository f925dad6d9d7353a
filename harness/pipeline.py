"""Render one config in both renderers and compare: what the gates, `harness.compare` and
the report share.

A `SceneRun` holds what is computed once per scene (the loaded scene, its BVH, its plan);
`judge` renders ours, fetches or renders the Mitsuba reference, and compares them in
stages (a rejection is confirmed at more samples before it counts); `run_config` does that
for a planned config with the settings of a `harness.plan.Preset` (resolution, spp on both
sides, block size, α).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import caches
from harness.compare import Comparison, compare, luminance
from harness.mitsuba.reference import reference
from harness.plan import (
    CONFIRM_BUDGET,
    CONFIRM_FACTOR,
    CONFIRM_STAGES,
    Plan,
    Planned,
    Preset,
    confirm_config,
    plan,
    reference_config,
)
from renderer.accel import build_accel
from renderer.camera import Camera, place
from renderer.collada import load
from renderer.config import Config
from renderer.render import render
from renderer.result import RenderResult
from renderer.scene import Scene
from renderer.semantics import PHYSICAL

DEFAULT_CACHE = caches.REFERENCE


@dataclass
class SceneRun:
    """Everything computed once per scene: the scene and its BVH."""

    name: str
    path: Path
    scene: Scene
    accel: object = field(repr=False, default=None)
    load_seconds: float = 0.0
    view: tuple[int, int] | None = None  # see Preset.view

    @classmethod
    def load(cls, path: str | Path, view: tuple[int, int] | None = None) -> SceneRun:
        t0 = time.perf_counter()
        path = Path(path)
        scene = load(path)
        accel = build_accel(scene)
        return cls(path.stem, path, scene, accel, time.perf_counter() - t0, view)

    def plan(self, preset: Preset, seed: int = 0, semantics: str = PHYSICAL) -> Plan:
        return plan(self.scene, preset.base(seed).with_(semantics=semantics))

    def camera(self, config: Config) -> Camera:
        if self.view is None:
            return place(self.scene, config.width, config.height)
        return dataclasses.replace(place(self.scene, *self.view), width=config.width,
                                   height=config.height)


@dataclass
class Outcome:
    """One config of one scene, both renders and their comparison."""

    planned: Planned
    ours: RenderResult
    ref: RenderResult
    comparison: Comparison

    @property
    def passed(self) -> bool:
        return self.comparison.verdict == "consistent"


def render_ours(run: SceneRun, config: Config, cache=None) -> RenderResult:
    """Our render of `config`; through `cache` (a harness.render_cache.RenderCache) when
    given, so an unchanged renderer never renders the same thing twice."""
    camera = run.camera(config)
    if cache is not None:
        return cache.render(run.scene, config, accel=run.accel, camera=camera)
    return render(run.scene, config, accel=run.accel, camera=camera)


def render_reference(run: SceneRun, config: Config, ref_spp: int, *,
                     cache_dir: Path = DEFAULT_CACHE, refresh: bool = False) -> RenderResult:
    """The Mitsuba reference for `config` (its expected image) at ref_spp samples.

    Adaptive sampling draws the same samples as fixed sampling and only stops early, so
    its reference is the fixed-spp one; the comparison tests its sums, which the stopping
    rule leaves unbiased (harness.compare.stopped_difference)."""
    return reference(run.scene, run.camera(config), reference_config(config, ref_spp),
                     cache_dir=cache_dir, refresh=refresh)


LIT_SPP = 16  # the zero-bounce reference's samples: enough to find the pixels an emitter covers


def lit_config(config: Config) -> Config:
    """The zero-bounce config whose reference shows which pixels see a light."""
    return config.with_(max_depth=0, adaptive_batch=0)


def sees_a_light(run: SceneRun, config: Config, ref_cache: Path = DEFAULT_CACHE
                 ) -> np.ndarray:
    """(H,W): the pixels whose zero-bounce image (Mitsuba's) is not black: those a
    transport-only bias leaves alone, since no real bug scales the light."""
    seen = render_reference(run, lit_config(config), LIT_SPP, cache_dir=ref_cache)
    return luminance(seen.mean) > 0


def transport_lit(config: Config, ref_mean: np.ndarray, keep: np.ndarray) -> bool:
    """Whether a transport-only bias changes `config`'s image: some pixel that does not
    see a light (outside `keep`, `sees_a_light`) is lit.  Never at -m 0, whose only light
    is emission: there the lit pixels outside `keep` are a light's edges, which the
    zero-bounce reference's few samples happened to miss."""
    return config.max_depth > 0 and bool((luminance(ref_mean)[~keep] > 0).any())


def judge(run: SceneRun, config: Config, ref_spp: int, ours: Callable[[Config], RenderResult],
          *, block: int, alpha: float, cache_dir: Path = DEFAULT_CACHE,
          refresh: bool = False, target_bias: float | None = None
          ) -> tuple[RenderResult, RenderResult, Comparison]:
    """The staged test of `ours` (a function rendering a config) against the reference:
    our render of `config`, its reference, their comparison, whose verdict is the whole
    procedure's.

    Why stages: where our estimator is heavy-tailed (light sampling of glossy surfaces
    without MIS, hemisphere sampling near small lights), a block that has not yet drawn its
    rare bright paths has a low mean and a small sample variance, while Mitsuba's MIS
    reference is light-tailed; Welch's t is then far more often "too dark" than α says.  So
    a rejection is re-tested with CONFIRM_FACTOR × our samples under fresh seeds
    (harness.plan.confirm_config), against a fresh reference of CONFIRM_FACTOR × its spp,
    where a block mean's skewness is a quarter; a rejection there is tested again the same
    way, up to CONFIRM_STAGES times, also where only too-skewed blocks reject (more samples
    make a mean less skewed; stopping there is how a real 2–5% bias on
    CBspheres_microfacet_al_ag `-m 2` came out `cannot tell` in 2 of 8 trials).  Every
    stage's block p-values allow for our estimator's skewness
    (harness.stats.skew_corrected_pvalue): at the |t| a family-wise test needs, even that
    quarter multiplies the tail several times.

    target_bias (Preset.target_bias): a stage that does not reject but whose test cannot
    see a transport-only bias of that size with stats.POWER (Comparison.detectable_bias,
    outside the pixels that see a light: `sees_a_light`) goes on to the next stage too,
    where the config has such light (`transport_lit`); it is marked `underpowered`.

    The last stage run decides: `consistent` if it does not reject, `biased` if it rejects
    in a block whose mean is near enough to normal (harness.compare.SKEW_MAX), `cannot
    tell` if every block it rejects is too skewed, or if it rejects and the next stage
    would pass CONFIRM_BUDGET samples.  A stage that rejects always goes on while it can,
    so `biased` needs the stage after CONFIRM_STAGES confirmations to reject; each stage is
    a valid level-α test on its own and has seeds of its own, so the procedure's
    false-alarm rate is at most α, whatever the earlier stages do and whether they ran for
    a rejection or for power.  A real bias passes them all (each has more samples than the
    one before)."""
    test = ours(config)
    ref = render_reference(run, config, ref_spp, cache_dir=cache_dir, refresh=refresh)
    first = compare(test, ref, block=block, alpha=alpha, stopped=config.adaptive)
    keep = None if target_bias is None else sees_a_light(run, config, cache_dir)
    stage, cfg = first, config
    for _ in range(CONFIRM_STAGES):
        if not stage.welch.reject:
            if keep is None or not transport_lit(config, stage.ref_mean, keep):
                break   # consistent: nothing to confirm
            seen = stage.detectable_bias(keep)
            if seen is not None and seen <= target_bias:
                break   # consistent, and the test could have seen the target bias
            stage.underpowered = {"detectable_bias": seen, "target_bias": target_bias}
        cfg = confirm_config(cfg)
        spp = ref_spp * CONFIRM_FACTOR
        if cfg.width * cfg.height * (cfg.spp + spp) > CONFIRM_BUDGET:
            stage.over_budget = cfg.spp
            break
        ref_k = render_reference(run, cfg, spp, cache_dir=cache_dir, refresh=refresh)
        stage.confirmation = compare(ours(cfg), ref_k, block=block, alpha=alpha,
                                     stopped=config.adaptive)
        stage = stage.confirmation
    return test, ref, first


def run_config(run: SceneRun, planned: Planned, preset: Preset, *,
               cache_dir: Path = DEFAULT_CACHE, refresh: bool = False,
               alpha: float | None = None, ours_cache=None) -> Outcome:
    """Render ours and the reference for one planned config and judge them (`judge`)."""
    ours, ref, comparison = judge(
        run, planned.config, preset.ref_spp, lambda cfg: render_ours(run, cfg, ours_cache),
        block=preset.block, alpha=preset.alpha if alpha is None else alpha,
        cache_dir=cache_dir, refresh=refresh, target_bias=preset.target_bias)
    return Outcome(planned, ours, ref, comparison)
